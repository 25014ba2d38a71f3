"""The seven-record table of docs/simulate.md ("The paper's seven cases, ours beside Table 5"): what
`./pcatmd simulate --record all --gains paper` prints, read from its ``--json`` output, beside
the paper's Table 5; a record whose PCA-ATMD run failed (an interlock tripped, the slider hit its
end stop, a limit was exceeded) is marked with what failed and when.
tests/unit/test_seven_records_table.py runs the command and compares.

Regenerate the table after a change of the paper-gain runs (records, model, interlocks):

    .venv/bin/python scripts/seven_records_table.py            # runs the command, rewrites docs/simulate.md
    .venv/bin/python scripts/seven_records_table.py --check    # exit 1 if docs/simulate.md differs
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path
from typing import Any

from pcatmd_sim.marked_block import MarkedBlock

REPO = Path(__file__).resolve().parents[1]
PAGE = REPO / "docs" / "simulate.md"
#: ``--allow-limit-violations``: the command exits 4 when a record's run failed; the figures are
#: the same, the failure lines are in the JSON (``failures``).
COMMAND = ["simulate", "--record", "all", "--gains", "paper", "--json", "--allow-limit-violations"]
BLOCK = MarkedBlock("<!-- seven-records: begin (scripts/seven_records_table.py writes it) -->",
                    "<!-- seven-records: end -->")
#: Row labels: the paper's record (Table 4 PGA, gal) and, for a substitute, the record that ran.
LABELS = {
    "el_centro": "El Centro (65 gal)",
    "kobe": "Kobe* (55) — Nishi-Akashi",
    "tap100": "TAP100* (60) — Chi-Chi CHY101",
    "kumamoto": "Kumamoto* (60) — Chi-Chi TCU065",
    "tcu109": "TCU109* (150) — Chi-Chi TCU045",
    "hwa048": "HWA048* (100) — Northridge Rinaldi",
    "tap020": "TAP020* (35) — Kobe Shin-Osaka",
}
HEAD = ("| record (Table 4 PGA) | w/o control: ours | paper | PCA-ATMD peak: ours | paper | "
        "stroke cm: ours | paper | RL1 %: ours | paper | RL2 %: ours | paper | run |")


def run_command() -> list[dict[str, Any]]:
    """The records of ``pcatmd simulate --record all --gains paper --json`` (from the sources)."""
    env = dict(os.environ)
    src = [str(REPO / s) for s in ("pcatmd_msgs_json", "pcatmd_control", "pcatmd_sim")]
    env["PYTHONPATH"] = os.pathsep.join([*src, *filter(None, [env.get("PYTHONPATH")])])
    p = subprocess.run([sys.executable, "-m", "pcatmd_sim.cli", *COMMAND], cwd=REPO, env=env,
                       capture_output=True, text=True, timeout=1800)
    if p.returncode != 0:
        raise RuntimeError(f"pcatmd {' '.join(COMMAND)}: exit {p.returncode}\n{p.stderr[-3000:]}")
    return json.loads(p.stdout)


def run_cell(rec: dict[str, Any]) -> str:
    """'ok', or what failed in the PCA-ATMD run and when (s): the interlock's trip and the end
    stop's impacts, as the command's ``run failed:`` lines say them."""
    lock = rec.get("interlock") or {}
    parts = []
    if lock.get("interlock") == "tripped":
        reason = str(lock.get("interlock_reason") or "")
        kind = reason.split(":", 1)[0] or "interlock"
        parts.append(f"**tripped**: {kind} at t = {float(lock['interlock_trip_t_s']):.2f} s")
    stop = rec.get("end_stop") or {}
    impacts = sum(int(n) for n in stop.get("end_stop_impacts") or [])
    if impacts:
        parts.append(f"end stop hit {impacts}×")
    others = [f for f in rec.get("failures") or []
              if "pca_atmd" in f and "interlock tripped" not in f and "end stop" not in f]
    parts += [f.split(": ", 1)[-1] for f in others]
    return "; ".join(parts) or "ok"


def markdown_table(records: list[dict[str, Any]]) -> str:
    """The table: one row per record, then the averages of RL1 and RL2 (all seven, as
    the command prints them)."""
    lines = [HEAD, "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    rl1, rl2, p1, p2 = [], [], [], []
    for rec in records:
        ours, unc, paper = rec["pca_atmd"], rec["uncontrolled"], rec["paper_table5"]
        rl1.append(ours["RL1_pct"])
        rl2.append(ours["RL2_pct"])
        p1.append(paper["RL1_pct"])
        p2.append(paper["RL2_pct"])
        figures = [unc["peak_abs_accel"], paper["uncontrolled_peak_abs_accel"], ours["peak_abs_accel"],
                   paper["pca_atmd_peak_abs_accel"]]
        cells = [f"{x:.3f}" for x in figures]
        cells += [f"{ours['peak_stroke_m'] * 100:.2f}", f"{paper['peak_stroke_m'] * 100:.2f}"]
        cells += [f"{x:.1f}" for x in (ours["RL1_pct"], paper["RL1_pct"], ours["RL2_pct"], paper["RL2_pct"])]
        lines.append(
            f"| {LABELS[rec['record']]} | {' | '.join(cells)} "
            f"| {run_cell(rec)} |")

    def mean(xs: list[float]) -> float:
        return sum(xs) / len(xs)

    means = " | ".join(f"**{mean(x):.1f}**" for x in (rl1, p1, rl2, p2))
    lines.append(f"| **average** | | | | | | | {means} | |")
    return "\n".join(lines) + "\n"


def page_block(page: str) -> str:
    """The table as the page shows it."""
    return BLOCK.read(page)


def cells(table: str) -> list[list[str]]:
    """The body rows of a markdown table, cell by cell (bold marks dropped)."""
    rows = [ln for ln in table.strip().splitlines() if ln.startswith("| ") and "---" not in ln]
    return [[re.sub(r"\*\*(.*?)\*\*", r"\1", c.strip()) for c in row.strip().strip("|").split("|")]
            for row in rows[1:]]


def main(argv: list[str]) -> int:
    return BLOCK.check_or_write(PAGE, markdown_table(run_command()), argv)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
