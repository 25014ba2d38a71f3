"""The whole fault table: every row measured (:func:`run_fault_table`) and printed
(:func:`format_table`)."""

from __future__ import annotations

import signal
from collections.abc import Callable
from pathlib import Path

from pcatmd_sim.experiment.faults.harness import (
    ROWS,
    FaultRow,
    Settings,
)
from pcatmd_sim.experiment.faults.kills import (
    atmd_kill_run,
    launcher_kill_run,
    node_kill_run,
)
from pcatmd_sim.experiment.faults.loop import (
    loop_run,
)
from pcatmd_sim.experiment.interlock_faults import ROWS as INTERLOCK_ROWS
from pcatmd_sim.experiment.stop_signals import StopSignals


def check_one_atmd_config(config: str | Path | None) -> str:
    """The config path the fault runs use (default: the repo's paper specimen), checked before any
    run: it reads as a specimen, and with one ATMD -- the fault runs start one node set without
    ``atmd:=<name>``, so a list-form config (``specimen.atmds``) waited 90 s for a loop that never
    started and ended in a traceback. Raises PcatmdError (one line)."""
    from pcatmd_control.config.specimen import (
        default_config_path,
        is_list_form,
        load_specimen,
        read_parameter_file,
    )
    from pcatmd_control.errors import PcatmdError

    path = str(config or default_config_path())
    if is_list_form(read_parameter_file(path)):
        raise PcatmdError(f"--config: {path} lists its ATMDs (specimen.atmds); the fault runs take a "
                          "one-ATMD config (specimen.atmd, e.g. config/paper_specimen.yaml)")
    load_specimen(path)
    return path


def run_fault_table(out: str | Path, *, config: str | Path | None = None, mode: str = "installed",
                    ros2: str | bool | None = None, gains: tuple[float, float] | None = None,
                    only: list[str] | None = None, log: Callable[[str], None] | None = None
                    ) -> list[FaultRow]:
    """Every row of the fault table (or the runs holding ``only`` rows), measured under ``out``."""
    from pcatmd_control.errors import PcatmdError

    bad = sorted(set(only or []) - set(ROWS))
    if bad:
        raise PcatmdError(f"--only: unknown fault {', '.join(bad)} (one of {', '.join(ROWS)})")
    config = check_one_atmd_config(config)
    out = Path(out)
    if out.exists() and any(out.iterdir()):
        raise PcatmdError(f"--out: {out} exists and is not empty")
    out.mkdir(parents=True, exist_ok=True)
    s = Settings(config, out, mode, ros2, gains)
    log = log or (lambda _m: None)
    want = set(only or ROWS)
    rows: list[FaultRow] = []
    loop_keys = {"controller_sigkill_restart", "controller_sigstop", "filter_sigkill", "nan_sample",
                 "duplicate_out_of_order", "second_node_set"}
    with StopSignals() as stop:
        if want & loop_keys:
            rows += [r for r in loop_run(s, stop, log) if r.key in want]
        if "plant_sigkill" in want:
            rows.append(node_kill_run(s, "plant_node", stop, log))
        if "recorder_sigkill" in want:
            rows.append(node_kill_run(s, "bag_recorder_node", stop, log))
        if "launcher_sigterm" in want:
            rows.append(launcher_kill_run(s, signal.SIGTERM, stop, log))
        if "launcher_sigkill" in want:
            rows.append(launcher_kill_run(s, signal.SIGKILL, stop, log))
        if "atmd_controller_sigkill" in want:
            rows.append(atmd_kill_run(s, stop, log))
        if want & set(INTERLOCK_ROWS):
            from pcatmd_sim.experiment.interlock_faults import interlock_rows

            rows += interlock_rows(s, want, log)
    return sorted(rows, key=lambda r: ROWS.index(r.key))


#: The two sample counts' column heads: what each counts (a cell of ``—``: not counted for the row).
UNCONTROLLED_HEAD = "samples without a command"
MISSING_HEAD = "samples missing from the bag"


def format_table(rows: list[FaultRow]) -> str:
    """Markdown table: fault | time to detect | detected by | what the system did | samples
    without a command | samples missing from the bag | bag readable."""
    head = (f"| fault | time to detect | detected by | what the system did | {UNCONTROLLED_HEAD} | "
            f"{MISSING_HEAD} | bag readable |\n|---|---|---|---|---|---|---|")
    lines = [head]
    for r in rows:
        det = ("not detected" if r.detected_s is None
               else f"{r.detected_s * 1e3:.1f} ms" if r.detected_s < 0.1 else f"{r.detected_s:.2f} s")
        unc = "—" if r.uncontrolled_samples is None else str(r.uncontrolled_samples)
        gone = "—" if r.missing_from_bag is None else str(r.missing_from_bag)
        # A '|' inside a cell (|stroke| in an interlock's reason) would split it: escaped.
        cells = [str(c).replace("|", "\\|")
                 for c in (r.fault, det, r.detected_by, r.action, unc, gone, r.bag)]
        lines.append(f"| {' | '.join(cells)} |")
    return "\n".join(lines)
