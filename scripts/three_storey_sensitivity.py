"""How much the 3-storey El Centro figures depend on what the model cannot pin down: the gains
(designed vs the paper's), the uncontrolled reference (slider locked on the roof vs the bare frame),
and the first frequency (f1 ± 2 %, gains held). Prints the markdown table of docs/simulate.md
("How firm the 3-storey numbers are"). Every row is ``pcatmd simulate --record el_centro --json``
on the bundled config or a variant of it written to a temporary directory.

    python scripts/three_storey_sensitivity.py
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
CONFIG = REPO / "config" / "paper_specimen.yaml"


def simulate(config: Path, *extra: str) -> dict:
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    out = subprocess.run([str(REPO / "pcatmd"), "simulate", "--config", str(config), "--record", "el_centro",
                          "--json", "--allow-limit-violations", *extra],
                         capture_output=True, text=True, env=env, check=False)
    if out.returncode != 0:
        sys.exit(f"three_storey_sensitivity: pcatmd simulate failed ({out.returncode}): {out.stderr.strip()}")
    return json.loads(out.stdout)[0]


def variant(text: str, tmp: Path, name: str, stiffness_scale: float = 1.0, slider_mass: float | None = None
            ) -> Path:
    """The bundled config with every storey stiffness scaled, or the slider mass replaced."""
    def scale(m: re.Match) -> str:
        vals = [float(v) * stiffness_scale for v in m.group(2).split(",")]
        return m.group(1) + ", ".join(f"{v:.6f}" for v in vals) + m.group(3)

    text = re.sub(r"(storey_stiffness_n_per_m: \[)([^\]]*)(\])", scale, text)
    if slider_mass is not None:
        text = re.sub(r"slider_mass_kg: [0-9.]+", f"slider_mass_kg: {slider_mass!r}", text)
    path = tmp / f"{name}.yaml"
    path.write_text(text)
    return path


def f1_hz(config: Path) -> float:
    from pcatmd_control.config.specimen import load_specimen

    return float(load_specimen(config).system.with_atmds_locked().natural_frequencies_hz()[0])


def main() -> int:
    text = CONFIG.read_text()
    rows = []
    with tempfile.TemporaryDirectory() as tmp_s:
        tmp = Path(tmp_s)
        base = simulate(CONFIG)
        g = base["gains"]
        gains = tmp / "gains.yaml"
        gains.write_text(f"gains: {{Ga: {g['Ga']!r}, ga: {g['ga']!r}}}\n")
        paper = simulate(CONFIG, "--gains", "paper")
        t5 = base["paper_table5"]
        rows.append(("paper, Table 5 (measured)", None, t5["uncontrolled_peak_abs_accel"], t5["RL1_pct"],
                     t5["RL2_pct"], t5["peak_stroke_m"]))
        for label, r, cfg in (("designed gains, slider locked (default)", base, CONFIG),
                              ("paper gains, slider locked", paper, CONFIG)):
            rows.append((label, f1_hz(cfg), r["uncontrolled"]["peak_abs_accel"], r["pca_atmd"]["RL1_pct"],
                         r["pca_atmd"]["RL2_pct"], r["pca_atmd"]["peak_stroke_m"]))
        bare_cfg = variant(text, tmp, "bare", slider_mass=1e-4)
        bare = simulate(bare_cfg, "--gains", str(gains))["uncontrolled"]
        pca = base["pca_atmd"]
        rows.append(("designed gains, reference = bare frame (slider removed)", f1_hz(bare_cfg),
                     bare["peak_abs_accel"], 100 * (1 - pca["peak_abs_accel"] / bare["peak_abs_accel"]),
                     100 * (1 - pca["rms_abs_accel"] / bare["rms_abs_accel"]), pca["peak_stroke_m"]))
        for pct in (+2.0, -2.0):
            cfg = variant(text, tmp, f"f1{pct:+g}", stiffness_scale=(1 + pct / 100) ** 2)
            r = simulate(cfg, "--gains", str(gains))
            rows.append((f"designed gains held, f1 {pct:+g} % (all storeys k x {(1 + pct / 100) ** 2:.4f})",
                         f1_hz(cfg), r["uncontrolled"]["peak_abs_accel"], r["pca_atmd"]["RL1_pct"],
                         r["pca_atmd"]["RL2_pct"], r["pca_atmd"]["peak_stroke_m"]))
    print("| El Centro, 65 gal | f1 Hz (reference) | uncontrolled roof peak m/s² | RL1 % | RL2 % | "
          "PCA-ATMD stroke cm |")
    print("|---|---|---|---|---|---|")
    for label, f1, unc, rl1, rl2, st in rows:
        f1s = "—" if f1 is None else f"{f1:.4f}"
        print(f"| {label} | {f1s} | {unc:.3f} | {rl1:.1f} | {rl2:.1f} | {100 * st:.2f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
