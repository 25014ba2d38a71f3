"""The loop faults: one run, each fault a function injecting it in a window of its own (NaN
sample, duplicate + out-of-order sample, a second node set, controller SIGSTOP, controller
SIGKILL + restart, filter SIGKILL), then each row measured from the run's records and its bag."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pcatmd_sim.experiment import processes
from pcatmd_sim.experiment.faults.harness import (
    DT,
    DUP_ATTEMPTS,
    DUP_WAIT_S,
    FILTER_DETECT_WAIT_S,
    FILTER_ROW_SAMPLES,
    NAN_ATTEMPTS,
    NAN_LEAD_NS,
    NAN_WAIT_S,
    RESUME_WAIT_S,
    ROWS,
    FaultRow,
    Observer,
    Settings,
    bag_stamps,
    bag_status,
    control_counts,
    graph_run,
    missing_in_windows,
    sample_index,
    uncontrolled_count,
)
from pcatmd_sim.experiment.stop_signals import StopSignals


@dataclass
class LoopRun:
    """The one run of the loop faults and what they share: the settings, the graph run, the
    observer, the stop signals, the rows measured so far and where each fault's window starts
    (``marks``: fault -> the stamp, ns, of the first sample of its window)."""

    s: Settings
    run: Any
    obs: Observer
    stop: StopSignals
    rows: dict[str, FaultRow] = field(default_factory=dict)
    marks: dict[str, int] = field(default_factory=dict)


def _window_ends_controlled(f: LoopRun, key: str) -> None:
    """End the window of a fault that must leave control alone once the plant is controlled (its
    own events): a loaded machine drops late commands and the plant resumes when they are back,
    so whether control goes on is counted (controlled samples after the fault's first sample
    without a command), not timed. A fault that ended control leaves the wait at its deadline
    and the window without a controlled sample after it. ``control_back_s``: the wait (s), None
    if control did not come back."""
    f.rows[key].details["control_back_s"] = f.obs.wait_for_control(f.stop)


def nan_sample(f: LoopRun) -> None:
    """A NaN acceleration sample on floor3/acceleration: the filter rejects it, the commands stay
    finite."""
    run, obs, stop, rows, marks = f.run, f.obs, f.stop, f.rows, f.marks
    # NaN acceleration sample: published right after a real sample, stamped a period ahead
    # of this node's clock (NAN_LEAD_NS), so it reaches the filter as a fresh sample, newer
    # than its last one, even when this process is slow to react: a NaN stamped older than
    # the filter's last sample would be dropped as old, one a period stale dropped as late,
    # and either way would never meet the non-finite check this row is about.
    from pcatmd_control.nodes.imu_cdr import ImuWriter

    writer = ImuWriter("floor3")
    tries: list[dict[str, Any]] = []

    def nan_hook(ns: int, raw: bytes) -> bool:
        if ns != obs.newest_ns:
            return False  # not a real sample (one of the harness's own, heard back)
        ns_ = max(obs.now_ns(), ns) + NAN_LEAD_NS
        obs.sensor.publish(writer.bytes(ns_ // 1_000_000_000, ns_ % 1_000_000_000, math.nan))
        tries[-1].update(t=time.monotonic(), ns=ns_, after_ns=ns)
        return True

    det = None
    for _ in range(NAN_ATTEMPTS):
        tries.append({})
        obs.hooks.append(nan_hook)
        if not obs.spin_until(lambda: "t" in tries[-1], 5, stop):
            raise RuntimeError(f"loop run: no floor sample for the NaN (logs in {run.run_dir})")
        sent = tries[-1]
        # The window starts after the real sample the first try followed, as this observer saw it:
        # not at the NaN's own stamp, which is ahead of this node's clock, and that clock is
        # seconds ahead of the samples seen when this process lags under load (seen: 8 s), which
        # put the NaN's window after the next fault's.
        marks.setdefault("nan_sample", sent["after_ns"] + 1)
        if obs.spin_until(lambda t0=sent["t"]: obs.diag_after(t0, "filter_node", 1, "non-finite")
                          is not None, NAN_WAIT_S, stop):
            det = obs.diag_after(sent["t"], "filter_node", 1, "non-finite")
            break
    status = next((m for w, _n, _l, m, _v in obs.diags if det and w == det), None)
    rows["nan_sample"] = FaultRow(
        "nan_sample", "NaN acceleration sample (floor3/acceleration)",
        None if det is None else det - sent["t"],
        "filter_node /diagnostics WARN" if det else "nothing reported", "", None, None, "",
        {"stamp_ns": sent["ns"], "after_stamp_ns": sent["after_ns"], "filter_status": status,
         "attempts": len(tries), "stamps_tried_ns": [x["ns"] for x in tries]})
    obs.spin_for(0.5, stop)
    _window_ends_controlled(f, "nan_sample")


def duplicate_out_of_order(f: LoopRun) -> None:
    """Sample k re-published, then k-5: the filter answers the duplicate from its cache and drops the
    old one."""
    run, obs, stop, rows, marks = f.run, f.obs, f.stop, f.rows, f.marks
    # A duplicate of sample k and an old sample (k - 5) re-published right after k. The filter
    # answers the duplicate from its cache (retransmissions + 1) when it took sample k; on a
    # loaded machine sample k itself may reach the filter or the controller late and be dropped
    # there (stale_samples_dropped), and its duplicate with it: nothing about duplicates is then
    # shown, so another sample is tried (``attempts``) until the filter re-answered, the
    # controller commanded sample k and the filter had taken sample k-5.
    dup: dict[str, Any] = {}

    def retrans() -> int:
        return int(obs.diag_value("filter_node", "retransmissions") or 0)

    def dup_hook(ns: int, raw: bytes) -> bool:
        # On a real sample k (the newest) with five real ones before it: k again, then k-5.
        if ns != obs.newest_ns or len(obs.recent) < 6:
            return False
        old_ns, old_raw = obs.recent[-6]
        obs.sensor.publish(raw)
        obs.sensor.publish(old_raw)
        dup.update(t=time.monotonic(), ns=ns, old_ns=old_ns)
        return True

    t_seen = None
    dup_tries: list[int] = []
    for _ in range(DUP_ATTEMPTS):
        retrans0 = retrans()
        dup.clear()
        obs.hooks.append(dup_hook)
        if not obs.spin_until(lambda: "t" in dup, 5, stop):
            raise RuntimeError(f"loop run: no floor sample to duplicate (logs in {run.run_dir})")
        marks.setdefault("duplicate_out_of_order", dup["ns"])  # the window starts at the first try
        dup_tries.append(dup["ns"])
        # Shown only when the filter took both originals: sample k (commanded) and sample k-5
        # (filtered once); under load either may have reached the filter late and been dropped.
        if obs.spin_until(lambda r0=retrans0, k=dup["ns"], k5=dup["old_ns"]: retrans() > r0
                          and k in obs.commanded and k5 in obs.filtered, DUP_WAIT_S, stop):
            t_seen = next((w for w, n, _l, _m, v in obs.diags
                           if w >= dup["t"] and n.endswith("/filter_node")
                           and int(v.get("retransmissions", 0) or 0) > retrans0), None)
            break
        obs.spin_for(0.2, stop)
    rows["duplicate_out_of_order"] = FaultRow(
        "duplicate_out_of_order", "duplicated and out-of-order samples (sample k again, then k-5)",
        None if t_seen is None else t_seen - dup["t"],
        "filter_node retransmissions counter (1 Hz /diagnostics); the old sample: not reported"
        if t_seen else "nothing reported", "", None, None, "",
        {"stamp_ns": dup["ns"], "old_stamp_ns": dup["old_ns"], "attempts": len(dup_tries),
         "stamps_tried_ns": dup_tries})
    _window_ends_controlled(f, "duplicate_out_of_order")


def second_node_set(f: LoopRun) -> None:
    """A second node set started on the run's namespace (pcatmd experiment): its graph check refuses
    it."""
    s, obs, stop, rows, marks, ns = f.s, f.obs, f.stop, f.rows, f.marks, f.run.namespace
    # A second node set on the same namespace: `pcatmd experiment --namespace <ns>`, started after
    # the sensor faults (starting a Python launcher loads this machine: the windows stay apart).
    obs.spin_for(0.5, stop)
    out2 = s.out / "second_node_set"
    cmd = [sys.executable, "-m", "pcatmd_sim.cli", "experiment", "--record", "el_centro",
           "--duration", "1", "--launch", s.mode, "--namespace", ns, "--out", str(out2)]
    env = dict(os.environ)
    t2 = time.monotonic()
    second = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                              start_new_session=True)
    k2 = marks["second_node_set"] = obs.stamps[-1]
    obs.spin_until(lambda: second.poll() is not None, 60, stop)
    if second.poll() is None:
        processes.signal_group(second.pid, signal.SIGKILL)
    _, err = second.communicate()
    t2_end, k2_end = time.monotonic(), obs.stamps[-1]
    lines = [ln for ln in err.splitlines() if "error:" in ln]
    rows["second_node_set"] = FaultRow(
        "second_node_set", "a second node set started on the same namespace (pcatmd experiment)",
        t2_end - t2 if second.returncode == 2 else None,
        "the second launcher's graph check (incl. its start-up)" if second.returncode == 2 else "nothing",
        (f"refused, exit {second.returncode}: {lines[0].split('error: ', 1)[-1]}" if lines
         else f"NOT refused (exit {second.returncode})"), None, None, "",
        {"exit_code": second.returncode, "stderr": err[-500:], "bag_created": out2.exists(),
         "window_stamps_ns": [k2, k2_end]})
    obs.spin_for(0.5, stop)
    _window_ends_controlled(f, "second_node_set")


def controller_sigstop(f: LoopRun) -> None:
    """The controller SIGSTOPped for 2 s, then SIGCONT: the plant falls back to the passive TMD and
    control resumes."""
    obs, stop, rows, marks, la = f.obs, f.stop, f.rows, f.marks, f.run.launcher
    # Controller SIGSTOP for 2 s, then SIGCONT, into a controlled loop (a plant already passive
    # would show no fallback of its own).
    waited = obs.wait_for_control(stop)
    t_stop = time.monotonic()
    marks["controller_sigstop"] = obs.stamps[-1]
    la.signal("phase_controller_node", signal.SIGSTOP)
    obs.spin_for(2.0, stop)
    la.signal("phase_controller_node", signal.SIGCONT)
    t_cont = time.monotonic()
    obs.spin_until(lambda: obs.event_after(t_cont, "control_resumed") is not None, RESUME_WAIT_S,
                   stop)
    fb = obs.event_after(t_stop, "fallback_passive")
    resumed = obs.event_after(t_cont, "control_resumed")
    rows["controller_sigstop"] = FaultRow(
        "controller_sigstop", "controller SIGSTOP for 2 s, then SIGCONT",
        None if fb is None else fb - t_stop, "plant_node fallback_passive event" if fb else "nothing",
        "", None, None, "", {"resumed_after_sigcont_s": None if resumed is None else resumed - t_cont,
                             "control_wait_s": waited})
    obs.spin_for(1.0, stop)


def controller_sigkill_restart(f: LoopRun) -> None:
    """The controller SIGKILLed and restarted 0.5 s later: passive TMD until the new one takes control."""
    run, obs, stop, rows, marks, la = f.run, f.obs, f.stop, f.rows, f.marks, f.run.launcher
    # Controller SIGKILL, restarted 0.5 s later, into a controlled loop.
    waited = obs.wait_for_control(stop)
    t_kill = time.monotonic()
    marks["controller_sigkill_restart"] = obs.stamps[-1]
    la.kill("phase_controller_node")
    obs.spin_for(0.5, stop)
    t_restart = time.monotonic()
    new_ctrl = la.start(run.specs["phase_controller_node"])
    node_started: list[float] = []  # when the node process itself started (under `ros2 run`: its child)

    def resumed_seen() -> bool:
        if not node_started:
            age = processes.node_process_age_s(new_ctrl.pid, "phase_controller_node")
            if age is not None:
                node_started.append(time.monotonic() - age)
        return obs.event_after(t_restart, "control_resumed") is not None

    # Until the new controller takes control or only the filter row's samples are left: a
    # deadline counted in the run's samples (the hang bound is the run's own).
    last_k = run.n_samples - FILTER_ROW_SAMPLES
    obs.spin_until(lambda: resumed_seen() or obs.last_k >= last_k, run.timeout_s, stop)
    fb = obs.event_after(t_kill, "fallback_passive")
    resumed = obs.event_after(t_restart, "control_resumed")
    rows["controller_sigkill_restart"] = FaultRow(
        "controller_sigkill_restart", "controller SIGKILL, restarted 0.5 s later",
        None if fb is None else fb - t_kill, "plant_node fallback_passive event" if fb else "nothing",
        "", None, None, "", {"restart_to_control_s": None if resumed is None else resumed - t_restart,
                       # the node process's own start: after the `ros2 run` wrapper's start-up
                       "node_start_to_control_s": None if resumed is None or not node_started
                       else resumed - max(node_started[0], t_restart), "control_wait_s": waited})
    obs.spin_for(0.5, stop)


def filter_sigkill(f: LoopRun) -> None:
    """The filter SIGKILLed, not restarted: passive TMD for the rest of the run."""
    obs, stop, rows, marks, la = f.obs, f.stop, f.rows, f.marks, f.run.launcher
    # Filter SIGKILL, not restarted: the rest of the run, into a controlled loop. Both signs
    # come whatever the load (the plant's command timeout, the controller's 1 Hz status); the
    # first of them detected it.
    waited = obs.wait_for_control(stop)
    t_f = time.monotonic()
    marks["filter_sigkill"] = obs.stamps[-1]
    la.kill("filter_node")
    obs.spin_until(lambda: obs.event_after(t_f, "fallback_passive") is not None
                   and obs.diag_after(t_f, "phase_controller_node") is not None, FILTER_DETECT_WAIT_S, stop)
    fb = obs.event_after(t_f, "fallback_passive")
    stale = obs.diag_after(t_f, "phase_controller_node")
    first = min((t for t in (fb, stale) if t is not None), default=None)
    by = ("phase_controller_node /diagnostics (stale input)" if first is not None and first == stale
          else "plant_node fallback_passive event" if first is not None else "nothing")
    rows["filter_sigkill"] = FaultRow(
        "filter_sigkill", "filter SIGKILL (not restarted)", None if first is None else first - t_f, by,
        "", None, None, "", {"fallback_after_s": None if fb is None else fb - t_f,
                       "controller_non_ok_after_s": None if stale is None else stale - t_f,
                       "control_wait_s": waited})


#: The loop faults in the order the loop run injects them (each in a window of its own).
LOOP_FAULTS = (nan_sample, duplicate_out_of_order, second_node_set, controller_sigstop,
               controller_sigkill_restart, filter_sigkill)


def loop_run(s: Settings, stop: StopSignals, log: Callable[[str], None]) -> list[FaultRow]:
    """One run, the loop faults one after the other, each in a window of its own (samples from its
    injection to the next one's): NaN sample, duplicate + out-of-order sample, a second node set on
    the namespace, controller SIGSTOP 2 s, controller SIGKILL + restart, filter SIGKILL."""
    # Long enough for every fault's longest wait on a loaded machine; what is left after the
    # filter kill is that row's window.
    seconds = 36.0
    run = graph_run(s, "loop", seconds)
    ns = run.namespace
    obs = Observer(ns)
    rows: dict[str, FaultRow] = {}
    marks: dict[str, int] = {}  # fault -> stamp (ns) where its window starts
    f = LoopRun(s, run, obs, stop, rows, marks)
    try:
        run.start(stop)
        if not obs.spin_until(lambda: obs.last_k >= 200, 90, stop):
            raise RuntimeError(f"loop run did not start (logs in {run.run_dir})")
        for inject in LOOP_FAULTS:
            inject(f)
        run.wait(stop)
        result = run.finish(stop)
        ok = True
    except BaseException:
        ok = False
        raise
    finally:
        obs.close()
        run.close(ok)
    meta, controlled = result["meta"], np.asarray(result["controlled"], bool)
    command = np.asarray(result["command"], float)
    bag = Path(result["bag"])
    cell, facts = bag_status(bag)
    stamps = bag_stamps(bag)
    # Stamps -> the plant's sample indices (the bag holds this run from its sample 0).
    ks = {key: sample_index(stamps, ns) for key, ns in marks.items()}
    order = sorted(ks, key=ks.get)  # type: ignore[arg-type]
    windows = {key: (ks[key], ks[order[i + 1]] if i + 1 < len(order) else None)
               for i, key in enumerate(order)}
    missing = missing_in_windows(obs.stamps, stamps, marks)
    for key, row in rows.items():
        k0, k1 = windows[key]
        row.uncontrolled_samples = uncontrolled_count(controlled, k0, k1)
        row.missing_from_bag = missing[key]
        row.bag = cell
        row.details.update(window_samples=[k0, k1], bag=facts, control=control_counts(controlled, k0, k1))
    w = rows["second_node_set"].details.pop("window_stamps_ns")
    rows["second_node_set"].details["window"] = [sample_index(stamps, w[0]), sample_index(stamps, w[1])]
    # The NaN's k: the first real sample after the one it followed (as the observer saw them).
    nan_k = rows["nan_sample"].details["k"] = ks["nan_sample"]
    n_try = rows["nan_sample"].details["attempts"]
    rows["nan_sample"].details["filter_counters"] = {
        key: obs.diag_value("filter_node", key)
        for key in ("samples", "rejected_samples", "stale_samples_dropped", "retransmissions")}
    rows["nan_sample"].action = (
        f"filter rejected it (rejected_samples {obs.diag_value('filter_node', 'rejected_samples')}"
        + (f"; {n_try} NaNs sent, the first {n_try - 1} dropped before its check" if n_try > 1
           else "") + "); "
        f"commands stayed finite ({int(np.count_nonzero(~np.isfinite(command[controlled])))} non-finite)")
    rows["nan_sample"].details["command_at_k"] = float(command[nan_k]) if nan_k < command.size else None
    from pcatmd_control.config.specimen import load_specimen

    check = filter_against_offline(bag, load_specimen(s.config).filter.sos)
    rows["nan_sample"].details["filter_vs_offline"] = check
    rows["duplicate_out_of_order"].details["filter_vs_offline"] = check
    d_det = rows["duplicate_out_of_order"].details
    d_det["k"] = sample_index(stamps, d_det["stamp_ns"])
    d_det["old_k"] = sample_index(stamps, d_det["old_stamp_ns"])
    per_stamp = _messages_per_stamp(bag, d_det["stamp_ns"], d_det["old_stamp_ns"])
    rows["duplicate_out_of_order"].details.update(per_stamp)
    answered = {2: "answered the duplicate from its cache",
                1: "dropped the duplicate (the next sample was already in)"}.get(
        per_stamp["filtered_at_k"], "never took sample k (it came late) nor its duplicate")
    if d_det["attempts"] > 1:
        answered += f" (sample {d_det['attempts']} tried; the earlier ones reached it late)"
    rows["duplicate_out_of_order"].action = (
        f"filter {answered} ({per_stamp['filtered_at_k']} filtered messages for stamp k) and dropped "
        f"the old one ({per_stamp['filtered_at_k_minus_5']} for k-5); filter output = offline filter "
        f"over the {check['compared']} samples (max diff {check['max_abs_diff']:.1e}); "
        f"controller: {per_stamp['commands_at_k']} command(s) for stamp k")
    s_det = rows["controller_sigstop"].details
    rows["controller_sigstop"].action = (
        "passive TMD (u = 0) while stopped; control resumed "
        + (f"{s_det['resumed_after_sigcont_s']:.2f} s after SIGCONT" if s_det["resumed_after_sigcont_s"]
           is not None else f"NOT within {RESUME_WAIT_S:g} s of SIGCONT"))
    r_det = rows["controller_sigkill_restart"].details
    own = r_det.get("node_start_to_control_s")
    rows["controller_sigkill_restart"].action = (
        "passive TMD (u = 0); the new controller took control "
        + (f"{r_det['restart_to_control_s']:.2f} s after it was started"
           + (f" ({own:.2f} s after its node process started)" if own is not None else "")
           if r_det["restart_to_control_s"] is not None
           else f"NOT before the run's last {FILTER_ROW_SAMPLES} samples"))
    k_f = ks["filter_sigkill"]
    rows["filter_sigkill"].action = (f"passive TMD (u = 0) for the rest of the run "
                                     f"({(controlled.size - k_f) * DT:.1f} s)")
    for row in rows.values():
        row.details["plant"] = {k: meta.get(k) for k in ("deadline_misses", "passive_fallback_samples",
                                                         "fallback_events", "samples")}
    log(f"loop run: {meta.get('samples')} samples, {meta.get('fallback_events')} fallbacks")
    return [rows[k] for k in ROWS if k in rows]


def _messages_per_stamp(bag: Path, want: int, old: int) -> dict[str, Any]:
    """Filtered messages and commands in the bag with the stamp ``want`` (ns) of the duplicated
    sample k (and ``old``, that of sample k-5), and whether the filtered values with the
    duplicate stamp are the same answer."""
    from pcatmd_sim.bags.reader import decode_imu, decode_joint_state, load_bag

    b = load_bag(bag)
    out: dict[str, Any] = {}
    for name, topic in b.topics.items():
        if name.endswith("/floor3/acceleration/filtered"):
            imu = decode_imu(topic)
            st, y = imu["stamp_ns"], imu["linear_acceleration"][:, 0]
            out["filtered_at_k"] = int(np.count_nonzero(st == want))
            out["filtered_at_k_minus_5"] = int(np.count_nonzero(st == old))
            out["duplicate_answers_equal"] = bool(np.unique(y[st == want]).size <= 1)
        elif name.endswith("/atmd/force_command"):
            st = decode_joint_state(topic)["stamp_ns"]
            out["commands_at_k"] = int(np.count_nonzero(st == want))
    return out


def filter_against_offline(bag: Path, sos: np.ndarray) -> dict[str, Any]:
    """The filter node's outputs in the bag against :class:`IirFilter` run offline over the finite
    samples of the bag's floor acceleration it answered, once each in stamp order: equal if the
    registers advanced exactly once per answered sample and no NaN, duplicate or old sample
    entered them.

    In real time the filter legitimately leaves some samples unanswered, registers untouched: one
    older than a period when it arrives, one that comes while its output has no
    reader yet, and every sample after it is killed. The samples it advanced on are exactly those
    with an output of their stamp (it publishes each step, and answers a repeated stamp from its
    cache), so the offline filter runs over those (``unanswered`` counts the others). A NaN that
    entered the registers would make every later output NaN (``max_abs_diff`` NaN) and leave an
    output without a finite input; a duplicate or old sample that advanced them would shift every
    later output."""
    from pcatmd_control.filter.iir_filter import IirFilter

    from pcatmd_sim.bags.reader import decode_imu, load_bag

    b = load_bag(bag)
    src = next(t for n, t in b.topics.items() if n.endswith("/floor3/acceleration"))
    out = next(t for n, t in b.topics.items() if n.endswith("/floor3/acceleration/filtered"))
    x_imu, y_imu = decode_imu(src), decode_imu(out)
    x_st, x = x_imu["stamp_ns"], x_imu["linear_acceleration"][:, 0]
    keep = np.isfinite(x)
    x_st, x = x_st[keep], x[keep]
    x_st, first = np.unique(x_st, return_index=True)
    x = x[first]
    y_st, y_first = np.unique(y_imu["stamp_ns"], return_index=True)
    y = y_imu["linear_acceleration"][y_first, 0]  # the first answer of each stamp
    answered = np.isin(x_st, y_st)
    f = IirFilter(sos)
    ref = np.array([f.step(float(v)) for v in x[answered]])
    xa_st = x_st[answered]
    idx = np.searchsorted(xa_st, y_st)
    ok = (idx < xa_st.size) & (xa_st[np.minimum(idx, xa_st.size - 1)] == y_st)
    diff = np.abs(y[ok] - ref[idx[ok]])
    # np.max, not nanmax: a NaN output is a failure, not a sample to skip.
    return {"compared": int(ok.sum()), "max_abs_diff": float(np.max(diff)) if diff.size else None,
            "outputs_without_input": int((~ok).sum()), "unanswered": int((~answered).sum())}
