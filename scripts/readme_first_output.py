"""The README's "What the first command prints" block: what `./pcatmd experiment --record el_centro
--pga-gal 65` prints (stderr, then stdout), with only what changes from run to run replaced:
wall times and loop rates by `…`, the experiment id and the bag directory's date-time by
placeholders. tests/ros/test_nodes_experiment.py runs the command and compares.

Regenerate the block after a change of the default gains or of what the command prints:

    .venv/bin/python scripts/readme_first_output.py            # runs the command, rewrites README.md
    .venv/bin/python scripts/readme_first_output.py --check    # exit 1 if README.md differs
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path

from pcatmd_sim.marked_block import MarkedBlock

REPO = Path(__file__).resolve().parents[1]
README = REPO / "README.md"
COMMAND = ["experiment", "--record", "el_centro", "--pga-gal", "65"]
BLOCK = MarkedBlock("<!-- first-command-output: begin (scripts/readme_first_output.py writes it) -->",
                    "<!-- first-command-output: end -->", fence=True)

_RULES = [
    (re.compile(r"samples in [0-9.]+ s \([0-9]+ steps/s in the loop\)"),
     "samples in … s (… steps/s in the loop)"),
    (re.compile(r"experiment-\d{8}T\d{6}-[0-9a-f]+"), "experiment-<date-time>-<id>"),
    (re.compile(r"bags/\d{8}-\d{6}_"), "bags/<date-time>_"),
    # Designed gains read back from the design cache name the cache file (per machine); a first
    # run designs them and says only where they come from.
    (re.compile(r", read from the design cache [^)\s]+"), ""),
]


def normalise(text: str) -> str:
    """``text`` with the run-to-run parts replaced (module docstring)."""
    for pattern, repl in _RULES:
        text = pattern.sub(repl, text)
    return text.rstrip("\n") + "\n"


def run_first_command(cwd: Path) -> str:
    """stderr + stdout of the first command run in ``cwd`` as from the repo root: ``cwd/config``
    links to the repo's config (found there, printed as ``config/...``), the bags land under
    ``cwd/bags``."""
    env = dict(os.environ, PCATMD_ROOT=str(cwd))
    (cwd / "config").symlink_to(REPO / "config")
    p = subprocess.run([sys.executable, "-m", "pcatmd_sim.cli", *COMMAND], cwd=cwd, env=env,
                       capture_output=True, text=True, timeout=1800)
    if p.returncode != 0:
        raise RuntimeError(f"pcatmd {' '.join(COMMAND)}: exit {p.returncode}\n{p.stderr[-3000:]}")
    return normalise(p.stderr + p.stdout)


def readme_block(readme: str) -> str:
    """The block as the README shows it (without the code fence)."""
    return BLOCK.read(readme)


def main(argv: list[str]) -> int:
    with tempfile.TemporaryDirectory(prefix="pcatmd_readme_") as tmp:
        block = run_first_command(Path(tmp))
    return BLOCK.check_or_write(README, block, argv)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
