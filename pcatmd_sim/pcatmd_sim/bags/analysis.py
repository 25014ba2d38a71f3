"""Experiment bags -> the paper's evaluation (Table 5: peaks, stroke, RL1 Eq. 19, RL2 Eq. 20).

Only the bag is used, so a bag recorded on a real shaking table with the same topics
(docs/topics.md) is analysed the same way: the run metadata (pcatmd_msgs_json ``run_metadata``,
in metadata.yaml custom_data or as a message on ``*/experiment/events``) says which record, PGA
and case a bag is; ``*/structure/response`` gives the ground truth of every floor (position =
displacement rel. base (m), velocity (m/s), effort = absolute acceleration (m/s²)); the roof is the
highest ``floorN``. Each run becomes an :class:`pcatmd_sim.plant.offline.Response`, and the metrics are
those of :mod:`pcatmd_sim.plant.metrics` -- the same code ``pcatmd simulate`` uses, so a lock-step bag
and the offline simulation of the same record agree to print precision.

Pairing: a controlled run is compared with the uncontrolled run of the *same experiment*
(``experiment_id`` in the run metadata, v2), record and PGA. Bags without an experiment id
(older bags, hand-written ``ros2 run`` scripts) pair by record and PGA with a warning;
``pair_by_record=True`` (``analyze --pair-by-record``) pairs across experiments on purpose. Two
candidates for one place (two uncontrolled runs of one record and PGA) are refused, never guessed.

Two runs are compared sample by sample on the sample index k (stamp / Δt): samples one run lacks
(lost, or in a damaged part of its file) are left out of both, and the lines say so -- with the
damaged file and the time from which its data are missing.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace

import numpy as np
from pcatmd_control.errors import PcatmdError
from pcatmd_control.graph.stamps import periods_without_a_sample
from pcatmd_control.graph.topic_names import atmd_namespace_of, atmd_topic, is_applied_gains_topic, run_topic

from pcatmd_msgs_json import SchemaError, decode
from pcatmd_sim.bags.reader import (
    Bag,
    BagError,
    Topic,
    decode_imu,
    decode_joint_state,
    decode_strings,
    find_bags,
    load_bag,
    run_metadata_text,
)
from pcatmd_sim.bags.repair import REPAIRED_KEY
from pcatmd_sim.plant.offline import Response

CONTROLLED = ("passive", "pca_atmd")


@dataclass
class RunData:
    """One run read from one bag (SI units; time in s from the first structure sample)."""

    path: Path
    complete: bool
    metadata: dict
    response: Response
    dt: float
    t0_ns: int
    velocity_reference: tuple[np.ndarray, np.ndarray] | None = None  # (t s, v_ref[k+1] m/s)
    events: list[dict] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    k: np.ndarray | None = None  # sample index of each row (stamp / Δt from the first stamp)
    damage: str | None = None  # one line: which file is damaged, from which time on
    #: The gain sets the controller(s) ran (``*/atmd/applied_gains``), in order: dicts with Ga (N·s/m),
    #: ga (s), force_limit_n (N or None), from_t_s (s from the first structure sample), from_k,
    #: reason, topic. Empty: the bag has no such topic (older bags, no controller).
    applied_gains: list[dict] = field(default_factory=list)

    @property
    def experiment_id(self) -> str | None:
        return self.metadata.get("experiment_id")

    @property
    def case(self) -> str:
        return self.metadata["case"]

    @property
    def record(self) -> str:
        return self.metadata["record"]["key"]

    @property
    def pga_gal(self) -> float:
        return float(self.metadata["pga_gal"])

    @property
    def key(self) -> tuple[str, float]:
        return (self.record, round(self.pga_gal, 6))


def _find_topic(bag: Bag, suffix: str, msgtype: str) -> str | None:
    names = sorted(n for n, t in bag.topics.items() if n.endswith("/" + suffix) and t.msgtype == msgtype)
    return names[0] if names else None


def _find_atmd_topic(bag: Bag, ns: str, key: str, floor: int, msgtype: str) -> str | None:
    """ATMD topic ``key`` (:mod:`pcatmd_control.graph.topic_names`) of the ATMD in namespace ``ns`` on
    floor ``floor`` (``ns`` '': the one ATMD of the run's namespace, one-ATMD names); a bag that
    names it with the one-ATMD name inside that namespace (``atmd_floor8/atmd/force_command``) is
    read too."""
    if not ns:
        return _find_topic(bag, run_topic(key, floor), msgtype)
    return (_find_topic(bag, run_topic(key, floor, f"{ns}/"), msgtype)
            or _find_topic(bag, f"{ns}/{atmd_topic(key, floor)}", msgtype))


def _align(stamps: np.ndarray, src_stamps: np.ndarray, values: np.ndarray, fill: float = 0.0
           ) -> tuple[np.ndarray, int]:
    """``values`` (sampled at ``src_stamps``, ns) at ``stamps``; missing samples -> ``fill``."""
    out = np.full(len(stamps), fill, dtype=float)
    if len(src_stamps) == 0:
        return out, len(stamps)
    idx = np.clip(np.searchsorted(src_stamps, stamps), 0, len(src_stamps) - 1)
    hit = src_stamps[idx] == stamps
    out[hit] = values[idx[hit]]
    return out, int(np.count_nonzero(~hit))


def load_run(path: str | Path) -> RunData:
    """Read one experiment bag; raises :class:`BagError` (one line) when it cannot be analysed."""
    bag = load_bag(path)
    path = bag.path
    resp_topic = _response_topic(bag)
    metadata = _run_metadata(bag)
    warnings: list[str] = []
    js, stamps = _structure_samples(bag, resp_topic, warnings)
    floors = sorted((int(m.group(1)), i) for i, n in enumerate(js["names"])
                    if (m := re.fullmatch(r"floor(\d+)", n)))
    if not floors:
        raise BagError(f"{path}: {resp_topic}: no floorN joints (names {js['names']})")
    cols = [i for _, i in floors]
    disp, vel, acc = js["position"][:, cols], js["velocity"][:, cols], js["effort"][:, cols]
    if not np.all(np.isfinite(acc)) or not np.all(np.isfinite(disp)):
        raise BagError(f"{path}: {resp_topic}: missing or non-finite position/effort values")
    n = len(stamps)
    if n < 2:
        raise BagError(f"{path}: {resp_topic}: only {n} sample(s); nothing to evaluate")
    dt = float(metadata.get("dt_s") or np.median(np.diff(stamps)) * 1e-9)
    gaps = [periods_without_a_sample(int(g), dt) for g in np.diff(stamps)]
    realtime = metadata.get("clock") == "realtime"
    if not realtime and sum(gaps) > 0:
        warnings.append(f"{resp_topic}: {sum(gaps)} samples missing (gaps in the k·Δt stamps)")
    t0 = int(stamps[0])
    t = (stamps - t0) * 1e-9
    k_index = np.round((stamps - t0) * 1e-9 / dt).astype(np.int64)
    damaged = _damage_line(bag, resp_topic, k_index, dt, warnings)
    ground = _aligned(bag, path, "ground/acceleration", stamps, warnings)
    atmds = _atmds_of(metadata, js["names"], floors)
    per = _atmd_signals(bag, path, js, stamps, metadata, atmds, dict(floors), k_index, warnings)
    vref = _velocity_reference(bag, path, atmds, t0, dt, warnings)
    _short_topic_lines(bag, resp_topic, n, warnings)
    events = _events(bag, path, warnings)
    _run_lines(bag, events, metadata, n, k_index, dt, gaps, resp_topic, t, realtime, warnings)
    applied_gains = _applied_gains(bag, path, t0, dt, warnings)
    warnings.extend(gains_lines(applied_gains, metadata))
    response = Response(
        case=metadata["case"], dt=dt, t=t, ground_accel=ground, floors=tuple(j for j, _ in atmds),
        roof_abs_accel=acc[:, -1].copy(), floor_disp=disp, floor_vel=vel, floor_abs_accel=acc,
        drift=np.diff(np.hstack([np.zeros((n, 1)), disp]), axis=1), **per)
    return RunData(path, bag.complete, metadata, response, dt, t0, vref, events, warnings, k_index, damaged,
                   applied_gains)


def _response_topic(bag: Bag) -> str:
    """The bag's ``*/structure/response`` topic (the ground truth), refused with one line when
    the bag holds no sample of it."""
    path = bag.path
    damaged = f"{path}: {bag.damage}" if bag.damage else None
    if bag.message_count == 0:
        if not bag.complete:
            why = f" ({bag.problem})" if bag.problem else ""
            raise BagError(f"{path}: bag was not closed cleanly and holds no complete message{why}")
        raise BagError(f"{path}: bag is empty (no messages)")
    resp_topic = _find_topic(bag, "structure/response", "sensor_msgs/msg/JointState")
    if resp_topic is None or not len(bag.topics[resp_topic]):
        if damaged or (bag.problem and not bag.complete and _has_pcatmd_topics(bag)):
            raise BagError(f"{damaged or f'{path}: {bag.problem}'}; no */structure/response sample is left "
                           "to analyse")
        if resp_topic is not None:
            # The topic is there but empty: the run was stopped (or never started) before the
            # plant's first sample -- the bag is one of ours, only without data.
            raise BagError(f"{path}: {resp_topic} holds no sample: the run recorded nothing to analyse "
                           "(stopped before the plant's first sample?)")
        found = ", ".join(sorted(bag.topics)) or "none"
        raise BagError(f"{path}: not a pcatmd experiment bag (no */structure/response topic; "
                       f"topics: {found})")
    return resp_topic


def _run_metadata(bag: Bag) -> dict:
    """The run metadata (pcatmd_msgs_json ``run_metadata``) of the bag."""
    md_text = run_metadata_text(bag)
    if md_text is None:
        raise BagError(f"{bag.path}: no run metadata in the bag "
                       "(custom_data pcatmd.run_metadata or an event)")
    try:
        return decode(md_text, "run_metadata")
    except SchemaError as err:
        raise BagError(f"{bag.path}: run metadata: {err}") from None


def _structure_samples(bag: Bag, resp_topic: str, warnings: list[str]) -> tuple[dict, np.ndarray]:
    """The decoded ``structure/response`` samples and their stamps (ns), duplicates dropped."""
    js = _decode(decode_joint_state, bag, resp_topic, bag.path, warnings)
    stamps = js["stamp_ns"]
    keep = np.concatenate([[True], np.diff(stamps) != 0]) if len(stamps) else np.zeros(0, bool)
    if not np.all(keep):
        warnings.append(f"{resp_topic}: {int(np.count_nonzero(~keep))} duplicate samples dropped")
        stamps = stamps[keep]
        js = {k: (v[keep] if isinstance(v, np.ndarray) else v) for k, v in js.items()}
    return js, stamps


def _damage_line(bag: Bag, resp_topic: str, k_index: np.ndarray, dt: float,
                 warnings: list[str]) -> str | None:
    """One line naming the damaged file and from which time on its data are missing (the first
    samples missing from the k·Δt sequence, else the tail); None for an undamaged bag."""
    if not bag.damage:
        return None
    gap = np.flatnonzero(np.diff(k_index) > 1)
    if gap.size:
        k0, k1 = int(k_index[gap[0]]) + 1, int(k_index[gap[0] + 1]) - 1
        since = (f"; {resp_topic} samples from t = {k0 * dt:.3f} s to {k1 * dt:.3f} s are missing "
                 f"({k1 - k0 + 1} samples" + (f", and {gap.size - 1} more gaps)" if gap.size > 1 else ")"))
    else:
        since = f"; {resp_topic} data after t = {k_index[-1] * dt:.3f} s are missing"
    warnings.append(bag.damage + since)
    return f"{bag.path}: {bag.damage}{since}"


def _aligned(bag: Bag, path: Path, suffix: str, stamps: np.ndarray, warnings: list[str]) -> np.ndarray:
    """The x component of the Imu topic ``*/suffix`` at ``stamps`` (0 where missing or absent)."""
    name = _find_topic(bag, suffix, "sensor_msgs/msg/Imu")
    if not name or not len(bag.topics[name]):
        return np.zeros(len(stamps))
    d = _decode(decode_imu, bag, name, path, warnings)
    return _align(stamps, d["stamp_ns"], d["linear_acceleration"][:, 0])[0]


def _atmds_of(metadata: dict, joint_names: list[str], floors: list[tuple[int, int]]) -> list[tuple[int, str]]:
    """``(floor, namespace)`` of every ATMD of the run: the run metadata's ``atmds`` (a config
    with several ATMDs, each in its own namespace), else the one ATMD of the run's namespace
    (namespace ''), on the floor of the ``atmd<j>`` joint of ``structure/response`` (the roof
    when there is none)."""
    if metadata.get("atmds"):
        return [(int(a["floor"]), str(a["namespace"]).strip("/")) for a in metadata["atmds"]]
    joint = next((int(m.group(1)) for nm in joint_names if (m := re.fullmatch(r"atmd(\d+)", nm))), None)
    return [(joint if joint is not None else floors[-1][0], "")]


def _atmd_signals(bag: Bag, path: Path, js: dict, stamps: np.ndarray, metadata: dict,
                  atmds: list[tuple[int, str]], floor_cols: dict[int, int], k_index: np.ndarray,
                  warnings: list[str]) -> dict[str, np.ndarray | None]:
    """The per-ATMD columns of the run's :class:`~pcatmd_sim.plant.offline.Response`: each
    ATMD's stroke and relative velocity from its ``atmd<j>`` joint of ``structure/response``, its
    command u_i from its ``force_command``, its accelerometer from its ``acceleration`` (and
    ``acceleration/filtered``), the force the plant applied from its ``joint_states`` (effort
    stamped k+1 = force over [t_k, t_k+1); NaN where k+1 is not there), and from that the force
    its motor delivered (:func:`pcatmd_sim.plant.metrics.motor_force`; None without the topic:
    a bag's motor force is what the plant applied, never inferred). Topic names:
    :mod:`pcatmd_control.graph.topic_names`."""
    n, m = len(stamps), len(atmds)
    case = metadata["case"]
    cols = {nm: i for i, nm in enumerate(js["names"])}
    stroke, rel_vel, force = np.zeros((n, m)), np.zeros((n, m)), np.zeros((n, m))
    measured, filtered = np.full((n, m), np.nan), np.full((n, m), np.nan)
    applied = np.full((n, m), np.nan)
    found = {"measured": False, "filtered": False, "applied": False}
    follows = np.flatnonzero(np.diff(np.asarray(k_index)) == 1)
    names = [a["name"] for a in metadata.get("atmds") or []]
    for i, (j, ns) in enumerate(atmds):
        col, fcol = cols.get(f"atmd{j}"), floor_cols.get(j)
        if col is not None and fcol is not None:
            s_i = js["position"][:, col] - js["position"][:, fcol]
            v_i = js["velocity"][:, col] - js["velocity"][:, fcol]
            stroke[:, i] = np.where(np.isfinite(s_i), s_i, 0.0)
            rel_vel[:, i] = np.where(np.isfinite(v_i), v_i, 0.0)
        elif names and case != "uncontrolled":
            warnings.append(f"structure/response: no joint atmd{j} ({names[i]}): its stroke is taken as 0")
        fc = _find_atmd_topic(bag, ns, "force_command", j, "sensor_msgs/msg/JointState")
        if fc and len(bag.topics[fc]):
            f = _decode(decode_joint_state, bag, fc, path, warnings)
            force[:, i], miss = _align(stamps, f["stamp_ns"], np.nan_to_num(f["effort"][:, 0]))
            if miss and case == "pca_atmd":
                warnings.append(f"{fc}: no command for {miss} of {n} samples (taken as 0 N)")
        aj = _find_atmd_topic(bag, ns, "joint_states", j, "sensor_msgs/msg/JointState")
        if case == "uncontrolled":
            applied[:, i] = 0.0  # the slider is locked: no force acts
            found["applied"] = True
        elif aj and len(bag.topics[aj]):
            d = _decode(decode_joint_state, bag, aj, path, warnings)
            eff, _ = _align(stamps, d["stamp_ns"], d["effort"][:, 0], math.nan)
            applied[follows, i] = eff[follows + 1]
            found["applied"] = True
        for key, out in (("acceleration", measured), ("filtered", filtered)):
            name = _find_atmd_topic(bag, ns, key, j, "sensor_msgs/msg/Imu")
            if name and len(bag.topics[name]):
                d = _decode(decode_imu, bag, name, path, warnings)
                out[:, i], _ = _align(stamps, d["stamp_ns"], d["linear_acceleration"][:, 0], math.nan)
                found["measured" if key == "acceleration" else "filtered"] = True
    return {"stroke": stroke, "rel_velocity": rel_vel, "force": force,
            "measured_accel": measured if found["measured"] else None,
            "filtered_accel": filtered if found["filtered"] else None,
            "applied_force": applied if found["applied"] else None,
            "motor_force": _motor_force(metadata, stroke, rel_vel, applied) if found["applied"] else None}


def _velocity_reference(bag: Bag, path: Path, atmds: list[tuple[int, str]], t0: int, dt: float,
                        warnings: list[str]) -> tuple[np.ndarray, np.ndarray] | None:
    """The first ATMD's servo velocity reference ``(t s, v_ref[k+1] m/s)``; None without one."""
    j, ns = atmds[0]
    vr = _find_atmd_topic(bag, ns, "velocity_reference", j, "sensor_msgs/msg/JointState")
    if not vr or not len(bag.topics[vr]):
        return None
    v = _decode(decode_joint_state, bag, vr, path, warnings)
    # v_ref[k+1] is stamped with sample k: it is the velocity wanted one step later.
    return (v["stamp_ns"] - t0) * 1e-9 + dt, np.nan_to_num(v["velocity"][:, 0])


def _short_topic_lines(bag: Bag, resp_topic: str, n: int, warnings: list[str]) -> None:
    """A sampled topic (one message per k·Δt) with fewer messages than the ground truth lost some."""
    for name, topic in sorted(bag.topics.items()):
        if name != resp_topic and topic.msgtype in ("sensor_msgs/msg/Imu", "sensor_msgs/msg/JointState") \
                and 0 < len(topic) < n and not name.endswith("/velocity_reference"):
            warnings.append(f"{name}: {len(topic)} of {n} samples recorded")


def _events(bag: Bag, path: Path, warnings: list[str]) -> list[dict]:
    """The pcatmd payloads on every ``*/experiment/events`` topic."""
    events = []
    for name, topic in bag.topics.items():
        if topic.msgtype == "std_msgs/msg/String" and name.endswith("/experiment/events"):
            for text in _decode(decode_strings, bag, name, path, warnings):
                try:
                    events.append(decode(text))
                except SchemaError:
                    warnings.append(f"{name}: a message is not a pcatmd payload (ignored)")
    return events


def _run_lines(bag: Bag, events: list[dict], metadata: dict, n: int, k_index: np.ndarray, dt: float,
               gaps: list[int], resp_topic: str, t: np.ndarray, realtime: bool, warnings: list[str]) -> None:
    """What the run's events and the bag's state say about its figures, one line each: a short
    bag, real-time skipped periods, passive fallback and deadline misses, an aborted run, lost
    messages, and how the bag was closed."""
    kinds = {e.get("event") for e in events}
    short = _shortfall(events, metadata, n, k_index, dt, resp_topic)
    if realtime:
        line = _skipped_periods(gaps, events, resp_topic, bool(short))
        if line:
            warnings.append(line)
    if short:
        warnings.append(short)
    # What the plant counted over the run (run_finished details): samples it ran as the passive
    # TMD because no command came, and real-time deadline misses (a command held one more step).
    # Without these a PCA-ATMD row could be mostly a passive run and say nothing.
    done = next((e.get("details") or {} for e in events if e.get("event") == "run_finished"), {})
    n_passive = done.get("passive_fallback_samples") or 0
    if n_passive:
        warnings.append(f"the plant ran {n_passive} of {done.get('samples', n)} samples as the passive TMD "
                        f"(no command within command_timeout_s; {done.get('fallback_events', '?')} "
                        "fallback events): these figures include them")
    elif "fallback_passive" in kinds:
        warnings.append("the plant fell back to the passive TMD during the run (fallback_passive events): "
                        "these figures include those samples")
    if done.get("deadline_misses"):
        warnings.append(f"{done['deadline_misses']} real-time deadline misses (the previous command was "
                        "held for those samples)")
    for e in events:
        if e.get("event") == "run_aborted":
            warnings.append(f"run was aborted: {e.get('reason')}")
        if e.get("event") == "message_loss":
            warnings.append(f"recorder reported lost messages: {e.get('details', {}).get('lost')}")
    warnings.extend(_closing_lines(bag, kinds, t))


def _closing_lines(bag: Bag, kinds: set, t: np.ndarray) -> list[str]:
    """How the bag was closed, when that bears on its data (damaged storage or metadata, not
    closed, repaired, no end event)."""
    path = bag.path
    if not bag.complete and bag.expected_counts:
        # metadata.yaml reads (it counts the messages), so the storage file is what is damaged.
        store = next(iter(sorted(Path(path).glob("*.mcap")) + sorted(Path(path).glob("*.db3"))), Path(path))
        return [f"the storage file {store} is damaged ({bag.problem}); it holds data up to "
                f"t={t[-1]:.3f} s of the {sum(bag.expected_counts.values())} messages metadata.yaml counts"]
    if not bag.complete and (Path(path) / "metadata.yaml").is_file():
        # The recorder closed it (it wrote metadata.yaml last), but that file does not read now:
        # not "not closed cleanly" -- what is damaged is the metadata, and the data come from the
        # storage file alone (its message counts cannot be checked against metadata.yaml).
        return [f"the bag's metadata.yaml does not read ({bag.problem}); the storage file "
                f"holds data up to t={t[-1]:.3f} s, not checked against metadata.yaml's counts"]
    if not bag.complete:
        return [f"bag was not closed cleanly; data after t={t[-1]:.3f} s may be missing"
                + (f" ({bag.problem})" if bag.problem else "")]
    if REPAIRED_KEY in bag.custom_data:  # finished by `pcatmd bag repair`, not by its recorder
        return [f"bag repaired after its recorder stopped without closing it; data after "
                f"t={t[-1]:.3f} s may be missing"]
    if "run_finished" not in kinds and "run_aborted" not in kinds and "recorder_stopped" not in kinds:
        return ["no run_finished event in the bag; the run may have been cut short"]
    return []


def _applied_gains(bag: Bag, path: Path, t0: int, dt: float, warnings: list[str]) -> list[dict]:
    """The gain sets on every ``*/atmd/applied_gains`` topic of ``bag`` (pcatmd_msgs_json
    ``applied_gains``), per topic in the order they took effect, consecutive repeats dropped; each
    with ``from_t_s`` (s from the first structure sample, stamp ``t0`` ns) and ``from_k``."""
    out = []
    for name in sorted(n for n, tp in bag.topics.items()
                       if is_applied_gains_topic(n) and tp.msgtype == "std_msgs/msg/String"):
        sets = []
        for text in _decode(decode_strings, bag, name, path, warnings):
            try:
                sets.append(decode(text, "applied_gains"))
            except SchemaError as err:
                warnings.append(f"{name}: a message is not an applied_gains payload ({err}; ignored)")
        sets.sort(key=lambda g: g["from_stamp_ns"])
        last = None
        for g in sets:
            key = (g["Ga"], g["ga"], g["force_limit_n"])
            if key == last:
                continue
            last = key
            out.append({"Ga": float(g["Ga"]), "ga": float(g["ga"]), "force_limit_n": g["force_limit_n"],
                        "from_t_s": (int(g["from_stamp_ns"]) - t0) * 1e-9,
                        "from_k": round((int(g["from_stamp_ns"]) - t0) * 1e-9 / dt), "reason": g["reason"],
                        "topic": name})
    return out


def _gains_text(g: dict) -> str:
    limit = g.get("force_limit_n")
    bound = f", |u| <= {limit:.6g} N" if limit is not None else ""
    return f"Ga={g['Ga']:.6g} N·s/m, ga={g['ga']:.6g} s" + bound


def gains_lines(applied: list[dict], metadata: dict) -> list[str]:
    """What a bag's applied gains say against its run metadata, one line each: the gains changed
    during the run (with the times they took effect), or the controller ran other gains than the
    run metadata's from the start. Nothing when they agree or the bag has none."""
    lines = []
    for topic in dict.fromkeys(g["topic"] for g in applied):
        sets = [g for g in applied if g["topic"] == topic]
        if len(sets) > 1:
            steps = "; ".join(f"{_gains_text(g)} from t = {max(g['from_t_s'], 0.0):.3f} s"
                              + (" (parameter set)" if g["reason"] == "parameter_set" else "") for g in sets)
            lines.append(f"the controller's gains changed during the run ({topic}): {steps}: these figures "
                         "are of those gains in turn, not of one gain set")
            continue
        ns = atmd_namespace_of(topic)
        given = next((a.get("gains") for a in metadata.get("atmds") or [] if a.get("namespace") == ns),
                     None) if metadata.get("atmds") else metadata.get("gains")
        g = sets[0]
        if given is not None and not (math.isclose(g["Ga"], float(given["Ga"]), rel_tol=1e-9)
                                      and math.isclose(g["ga"], float(given["ga"]), rel_tol=1e-9)):
            lines.append(f"the controller ran {_gains_text(g)} ({topic}), not the run metadata's "
                         f"{_gains_text(given)}: these figures are of the gains that ran")
    return lines


def played_samples(events: list[dict], metadata: dict) -> tuple[int | None, str]:
    """How many samples the run played, and who says so: the plant's ``run_finished`` event
    (``details.samples``), else the run metadata's ``played_duration_s`` / ``dt_s`` (what the
    run was to play: the plant may have stopped early); (None, "") when neither is there."""
    for e in events:
        n = (e.get("details") or {}).get("samples") if e.get("event") == "run_finished" else None
        if isinstance(n, int) and not isinstance(n, bool) and n >= 0:
            return n, "the plant played"
    played_s, dt = metadata.get("played_duration_s"), metadata.get("dt_s")
    if (isinstance(played_s, int | float) and isinstance(dt, int | float) and dt > 0
            and math.isfinite(played_s)):
        return round(played_s / dt), "the run was to play"
    return None, ""


def _skipped_periods(gaps: list[int], events: list[dict], resp_topic: str, short: bool) -> str | None:
    """A real-time bag's gaps, named: its samples are stamped by the plant's clock at its Δt tick,
    so a Δt slot without a sample is a tick that came late (the sample was played late, not lost)
    or a sample missing from the bag (``short``: the bag holds fewer than were played; that has its
    own line). Counted from sample 1 on, as the plant counts its ``skipped_periods`` (the gap after
    sample 0 is the start handshake), whose own count is quoted when the bag has it."""
    late = sum(gaps[1:])
    if late <= 0:
        return None
    done = next((e.get("details") or {} for e in events if e.get("event") == "run_finished"), {})
    plant = done.get("skipped_periods")
    said = "" if plant is None else f"; the plant counted {plant}"
    rest = ("; the others are samples missing from the bag (below)" if short
            else "; every sample played is in the bag" if plant is not None else "")
    n_gaps = sum(g > 0 for g in gaps[1:])
    return (f"{resp_topic}: {late} skipped periods in the real-time stamps (Δt slots without a sample, "
            f"in {n_gaps} gap{'s' if n_gaps != 1 else ''}: where the plant's tick came late, it played "
            f"the sample late, not lost{said}{rest})")


def _shortfall(events: list[dict], metadata: dict, n: int, k_index: np.ndarray, dt: float,
               resp_topic: str) -> str | None:
    """One line when the bag holds fewer ``resp_topic`` samples (``n``, unique stamps) than the run
    played: a bag is never silently short (a recorder stopped before it had drained its backlog
    lost the end of a run without a word)."""
    played, who = played_samples(events, metadata)
    if played is None or n >= played:
        return None
    tail = played - 1 - int(k_index[-1]) if len(k_index) else played
    where = f"; none after t = {k_index[-1] * dt:.3f} s" if tail > 0 and len(k_index) else ""
    return (f"{resp_topic}: the bag holds {n} of the {played} samples {who} ({played - n} missing{where})")


def _decode(fn, bag: Bag, name: str, path: Path, warnings: list[str] | None = None):
    """``fn(topic)``. In a damaged bag (``bag.damage``) a message the decoder cannot read is
    dropped, one message at a time, and ``warnings`` says how many (the damage line already says
    which file and from when); with nothing decodable left, or in a bag not known to be damaged,
    it is one BagError line naming the bag and the topic, whatever the CDR decoder raised."""
    try:
        return fn(bag.topics[name])
    except BagError:
        raise
    except Exception as err:  # foreign decoder on damaged bytes: any error means "unreadable"
        first = err
    topic = bag.topics[name]
    if bag.damage and len(topic) > 1:
        keep = []
        for i in range(len(topic)):
            try:
                fn(Topic(topic.name, topic.msgtype, topic.times_ns[i:i + 1], topic.data[i:i + 1]))
            except Exception:
                continue
            keep.append(i)
        if keep:
            kept = Topic(topic.name, topic.msgtype, [topic.times_ns[i] for i in keep],
                         [topic.data[i] for i in keep])
            try:
                out = fn(kept)
            except Exception:
                pass
            else:
                bag.topics[name] = kept
                if warnings is not None:
                    warnings.append(f"{name}: {len(topic) - len(keep)} undecodable (damaged) "
                                    "messages dropped")
                return out
    hint = f"; {bag.damage}" if bag.damage else ""
    raise BagError(f"{path}: {name}: undecodable messages ({type(first).__name__}: {first}){hint}"
                   .replace("\n", " ")) from None


def _has_pcatmd_topics(bag: Bag) -> bool:
    return any(name.endswith(("/experiment/events", "/atmd/joint_states", "/ground/acceleration"))
               for name in bag.topics)


def _motor_force(metadata: dict, stroke: np.ndarray, rel_vel: np.ndarray, applied: np.ndarray
                 ) -> np.ndarray | None:
    """What each ATMD's motor delivered at each sample (N, ``(n, m)``,
    :func:`pcatmd_sim.plant.metrics.motor_force`) from ``applied``, the force the plant applied
    over [t_k, t_k+1) (NaN where not known); None when the run metadata's specimen is unknown."""
    from pcatmd_sim.plant.metrics import motor_force

    if metadata.get("case") == "uncontrolled":
        return np.zeros_like(stroke)  # the sliders are locked
    specimen = run_specimen(metadata)
    if specimen is None or specimen.n_atmds != stroke.shape[1]:
        return None
    actuator = str(metadata.get("actuator", "force"))
    return np.column_stack([motor_force(stroke[:, i], rel_vel[:, i], applied[:, i], a, actuator)
                            for i, a in enumerate(specimen.system.atmds)])


@dataclass
class Evaluation:
    """One record/PGA: the runs by case and their metrics (pcatmd_sim.plant.metrics.CaseMetrics)."""

    record: str
    pga_gal: float
    substitute_for: str | None
    runs: dict[str, RunData]
    metrics: dict
    warnings: list[str]
    assessment: object | None = None  # pcatmd_sim.plant.table5.Assessment
    plots: list[str] = field(default_factory=list)
    #: One line per failure of a controlled run (pcatmd_sim.plant.failures): an interlock trip,
    #: an end-stop impact, a limit exceeded, a non-finite response; [] = the runs stayed within.
    failures: list[str] = field(default_factory=list)

    @property
    def experiment_id(self) -> str | None:
        return self.runs["uncontrolled"].experiment_id

    @property
    def per_floor(self) -> bool:
        """Runs of a list-form config (run metadata ``atmds``, one namespace per ATMD): shown in the
        per-floor view (every floor and every ATMD, as ``pcatmd simulate`` shows them), the others
        in the paper's Table 5 view."""
        return bool(self.runs["uncontrolled"].metadata.get("atmds"))

    @property
    def paper_specimen(self) -> bool:
        """Were the runs made on the paper's specimen (the one Table 5 was measured on)?"""
        from pcatmd_control.config.specimen import is_paper_specimen

        md = self.runs["uncontrolled"].metadata
        return not md.get("specimen", {}).get("parameters") or is_paper_specimen(run_specimen(md))

    def as_json(self) -> dict:
        """The object of ``pcatmd simulate --json`` for this record, plus bag paths and warnings."""
        from pcatmd_sim.plant.metrics import CRITERIA_DOC
        from pcatmd_sim.plant.table5 import record_json

        if self.per_floor:
            return dict(self._per_floor_json(), failures=list(self.failures))

        gm = SimpleNamespace(name=self.record, pga_gal=self.pga_gal, substitute_for=self.substitute_for)
        ctrl = self.runs.get("pca_atmd") or self.runs.get("passive") or self.runs["uncontrolled"]
        md = ctrl.metadata
        obj = record_json(gm, self.metrics, {
            "source": "bags",
            "experiment_id": self.experiment_id,
            "gains": _json_gains(ctrl, md),
            "gains_applied": _json_applied(ctrl),
            "noise": md.get("noise"),
            "clock": md.get("clock"),
            "preflight": md.get("preflight"),
            "actuator": md.get("actuator"),
            "friction": md.get("friction"),
            "quantize": md.get("quantize"),
            "lqr_design": None,  # bags hold no LQR run
            "criteria_definitions": CRITERIA_DOC,
            "bags": {case: str(r.path) for case, r in self.runs.items()},
            "plots": list(self.plots),
        }, self.assessment, self.paper_specimen)  # type: ignore[arg-type]
        obj["warnings"] = list(obj.get("warnings") or []) + list(self.warnings)
        obj["failures"] = list(self.failures)
        return obj

    def _per_floor_json(self) -> dict:
        """The object of ``pcatmd simulate --config <list form> --json`` for this record, from the
        bags."""
        from pcatmd_sim.plant.metrics import CRITERIA_DOC

        ctrl = self.runs.get("pca_atmd") or self.runs.get("passive") or self.runs["uncontrolled"]
        md = ctrl.metadata
        obj: dict = {"record": self.record, "pga_gal": float(self.pga_gal),
                     "substitute_for": self.substitute_for}
        obj.update({case: None if self.metrics.get(case) is None else self.metrics[case].per_floor()
                    for case in ("uncontrolled", "passive", "pca_atmd", "lqr")})
        obj.update({
            "atmd_gains": [{"name": a["name"], "floor": int(a["floor"]), "namespace": a["namespace"],
                            **(a.get("gains") or {"Ga": None, "ga": None})} for a in md["atmds"]],
            "gains_source": md.get("gains_source"), "gains_applied": _json_applied(ctrl),
            "lqr_design": None,  # bags hold no LQR run
            "source": "bags", "experiment_id": self.experiment_id, "noise": md.get("noise"),
            "clock": md.get("clock"), "preflight": md.get("preflight"), "actuator": md.get("actuator"),
            "criteria_definitions": CRITERIA_DOC,
            "bags": {case: str(r.path) for case, r in self.runs.items()},
            "plots": list(self.plots), "warnings": list(self.warnings),
        })
        from pcatmd_sim.plant.table5 import per_atmd_limit_check

        # Each ATMD against its own limits: the per-floor table marks the rows beyond them.
        limits = _atmd_limits(md)
        if limits is not None and len(limits) == len(md["atmds"]):
            obj["limit_violations"], _ = per_atmd_limit_check(obj, limits, True)
        return obj


def _json_gains(run: RunData, md: dict) -> dict | None:
    """The gains of a run for ``--json``: the first set the controller ran (``atmd/applied_gains``)
    when the bag has it, else the run metadata's (what the run was started with)."""
    if run.applied_gains:
        g = run.applied_gains[0]
        return {"Ga": g["Ga"], "ga": g["ga"], "source": f"{g['topic']} (what the controller ran"
                + (", changed during the run: see gains_applied)" if len(run.applied_gains) > 1 else ")")}
    return None if md.get("gains") is None else dict(md["gains"], source=md.get("gains_source"))


def _json_applied(run: RunData) -> list[dict] | None:
    """Every gain set the controller(s) ran, in order (None: the bag does not say)."""
    return [dict(g) for g in run.applied_gains] or None


def run_specimen(md: dict):
    """The specimen the run metadata carries (``specimen.parameters``), else the default config's."""
    from pcatmd_control.config.specimen import default_config_path, load_specimen, specimen_from_parameters

    params = md.get("specimen", {}).get("parameters") or {}
    for candidate in (params, {f"specimen.{k}": v for k, v in params.items()}):
        try:
            from pcatmd_control.config.specimen import is_list_form, specimen_from_parameters

            if is_list_form(candidate):
                return specimen_from_parameters(candidate)
            return specimen_from_parameters(candidate)
        except Exception:  # try the next spelling, then the default specimen
            continue
    try:
        return load_specimen(default_config_path())
    except Exception:
        return None


def _weight(md: dict) -> float:
    from pcatmd_control.config.specimen import default_config_path, load_specimen

    from pcatmd_sim.plant.metrics import building_weight

    specimen = run_specimen(md)
    return building_weight(specimen if specimen is not None else load_specimen(default_config_path()))


def _limits(md: dict):
    from pcatmd_control.config.specimen import LIMIT_KEYS, SpecimenLimits

    given = md.get("specimen_limits")
    if isinstance(given, dict):
        return SpecimenLimits(**{k: given.get(k) for k, _ in LIMIT_KEYS})
    specimen = run_specimen(md)
    return None if specimen is None else specimen.limits


def _atmd_limits(md: dict):
    """Each ATMD's limits (``specimen.atmds.<name>.limits``) of a run with several ATMDs, from
    its specimen file; None when the file is not at hand."""
    specimen = run_specimen(md)
    return None if specimen is None else specimen.atmd_limits


def _common(by_case: dict[str, RunData]) -> tuple[dict[str, np.ndarray], list[str]]:
    """Rows of each run at the sample indices every run holds, and what that leaves out."""
    ks = [r.k if r.k is not None else np.arange(len(r.response.t)) for r in by_case.values()]
    notes = []
    # Real time stamps samples with the node clock: under load two samples can round to one k.
    # The first of them is kept (with unique k, as lock-step has, this changes nothing).
    firsts = [np.unique(k, return_index=True) for k in ks]
    for c, k, (uk, _) in zip(by_case, ks, firsts, strict=True):
        if len(uk) != len(k):
            notes.append(f"{c}: {len(k) - len(uk)} samples share a sample index k = stamp/Δt with another "
                         "(real-time stamps); the first of each is compared")
    common = firsts[0][0]
    for uk, _ in firsts[1:]:
        common = np.intersect1d(common, uk, assume_unique=True)
    total = max(len(k) for k in ks)
    if any(len(k) != len(common) for k in ks):
        lengths = ", ".join(f"{c} {len(k)}" for c, k in zip(by_case, ks, strict=True))
        dt = next(iter(by_case.values())).dt
        span = f"k = {common[0]}..{common[-1]}, {common[-1] * dt:.3f} s" if len(common) else "none"
        notes.append(f"runs hold different samples ({lengths}); compared over the {len(common)} of {total} "
                     f"samples both hold ({span})")
    rows = {c: np.sort(first[np.isin(uk, common)]) for c, (uk, first) in zip(by_case, firsts, strict=True)}
    return rows, notes


def _last_k(run: RunData, rows: np.ndarray) -> int:
    """1 + the sample index k of the last of ``rows`` (the samples of ``run`` compared)."""
    k = run.k if run.k is not None else np.arange(len(run.response.t))
    return int(np.asarray(k)[rows].max()) + 1 if len(rows) else 0


def _select(resp, rows: np.ndarray):
    """``resp`` (a :class:`~pcatmd_sim.plant.offline.Response`) at ``rows`` only."""
    kw = {}
    for name, value in vars(resp).items():
        kw[name] = value[rows] if isinstance(value, np.ndarray) else value
    return type(resp)(**kw)


def evaluate(runs: list[RunData], pair_by_record: bool = False,
             unreadable: tuple[Path, ...] = ()) -> tuple[list[Evaluation], list[str]]:
    """Pair each controlled run with the uncontrolled run of the same experiment, record and PGA
    (module docstring), and evaluate each pair. ``unreadable``: bags given that could not be read
    (damaged); a run left without a partner names them, since its partner may be among them.

    Returns the evaluations (in Table 4's order, then by record name) and one-line problems (no
    partner, an ambiguous pair)."""
    from pcatmd_sim.plant.metrics import reference_floor
    from pcatmd_sim.plant.table5 import assess

    groups: dict[tuple, dict[str, list[RunData]]] = {}
    for run in sorted(runs, key=lambda r: r.metadata.get("started_at", "")):
        exp = None if pair_by_record else run.experiment_id
        groups.setdefault((exp, *run.key), {}).setdefault(run.case, []).append(run)
    unc_by_place: dict[tuple, list[RunData]] = {}
    for (_, *place), by_case in groups.items():
        unc_by_place.setdefault(tuple(place), []).extend(by_case.get("uncontrolled", []))
    evaluations, problems = [], []
    for (exp, record, pga), lists in sorted(groups.items(), key=lambda kv: (_table4_index(kv[0][1]),
                                                                              kv[0][1:], str(kv[0][0]))):
        of = f" of experiment {exp}" if exp else ""
        ambiguous = {c: rs for c, rs in lists.items() if len(rs) > 1}
        if ambiguous:
            c, rs = next(iter(ambiguous.items()))
            why = "give the bags of one experiment" if exp or pair_by_record else \
                "their bags carry no experiment id; give one bag of each case"
            problems.append(f"{rs[0].path}: ambiguous: {len(rs)} {c} runs of {record} at {pga:g} gal{of} "
                            f"({', '.join(str(r.path) for r in rs)}); {why}")
            continue
        by_case = {c: rs[0] for c, rs in lists.items()}
        controlled = [c for c in CONTROLLED if c in by_case]
        if "uncontrolled" not in by_case:
            others = [r for r in unc_by_place.get((record, pga), []) if r.experiment_id != exp]
            hint = (f"; an uncontrolled run of another experiment is there ({others[0].path}, experiment "
                    f"{others[0].experiment_id}): --pair-by-record compares across experiments"
                    if others else "")
            if not others and unreadable:
                hint = (f"; {'it may be' if len(unreadable) == 1 else 'it may be one of'} the unreadable "
                        f"{', '.join(str(u) for u in unreadable)} (see above)")
            for c in controlled:
                problems.append(f"{by_case[c].path}: {c} run of {record} at {pga:g} gal{of} has no "
                                "uncontrolled partner (same experiment, record and PGA) among the bags "
                                f"given{hint}")
            continue
        if not controlled:
            problems.append(f"{by_case['uncontrolled'].path}: uncontrolled run of {record} at "
                            f"{pga:g} gal{of} has no controlled partner among the bags given")
            continue
        warnings = [f"{r.case}: {w}" for r in by_case.values() for w in r.warnings]
        if pair_by_record:
            ids = {r.experiment_id for r in by_case.values()}
            if len(ids) > 1:
                warnings.append(f"paired across experiments ({', '.join(sorted(map(str, ids)))}) by "
                                "record and PGA (--pair-by-record): make sure the runs are comparable")
        elif exp is None:
            warnings.append("the run metadata carry no experiment id: paired by record and PGA")
        rows, notes = _common(by_case)
        warnings += notes
        if any(len(r) < 2 for r in rows.values()):
            problems.append(f"{by_case['uncontrolled'].path}: cannot evaluate {record}: the runs share fewer "
                            "than 2 samples")
            continue
        responses = {c: _select(r.response, rows[c]) for c, r in by_case.items()}
        unc_md = by_case["uncontrolled"].metadata
        noise = (by_case.get("pca_atmd") or by_case["uncontrolled"]).metadata.get("noise") or {}
        floor = reference_floor(noise.get("std") if noise else None)
        try:
            metrics = _metrics(responses, unc_md, floor)
        except (ValueError, PcatmdError) as err:
            problems.append(f"{by_case['uncontrolled'].path}: cannot evaluate {record}: {err}")
            continue
        if unc_md.get("atmds"):
            # The list form: each ATMD against its own limits; no Table 5 assessment.
            sub = unc_md["record"].get("substitute_for")
            from pcatmd_sim.plant.metrics import NO_LIMITS_MULTI, limits_missing

            per_atmd = _atmd_limits(unc_md)
            none = per_atmd is None or all(limits_missing(x) for x in per_atmd)
            evaluations.append(Evaluation(record, float(pga), sub, by_case, metrics,
                                          [*warnings, NO_LIMITS_MULTI] if none else list(warnings), None,
                                          failures=run_data_failures(by_case, per_atmd)))
            continue
        dt = by_case["uncontrolled"].dt
        # How far into the record the compared samples reach (k of the last one + 1), not how
        # many there are: a bag with gaps (a recorder behind) covers the whole record, and the
        # gaps have their own warning -- counting samples said "played 52.980 s of the record's
        # 53.72 s" of a run that played all 10744 samples.
        played = min(_last_k(by_case[c], rows[c]) for c in rows) * dt
        record_s = unc_md["record"].get("duration_s")
        md_played = min((r.metadata.get("played_duration_s") or math.inf) for r in by_case.values())
        played = min(played, md_played) if math.isfinite(md_played) else played
        assessment = assess(metrics, _limits(unc_md), played, record_s, floor,
                            _clamp_lines(by_case, _limits(unc_md)))
        if any(not r.complete or r.damage for r in by_case.values()) and math.isfinite(md_played) \
                and played < md_played - 1e-9:
            # A damaged bag is not a short run: the run played md_played s, the bag lost the rest.
            assessment.warnings = [w if not w.startswith("played ") else
                                   f"the bags hold {played:.3f} s of the {md_played:.3f} s the run played "
                                   "(a damaged storage file, see above): peaks and RL cover only that part"
                                   for w in assessment.warnings]
        sub = unc_md["record"].get("substitute_for")
        evaluations.append(Evaluation(record, float(pga), sub, by_case, metrics, warnings, assessment,
                                      failures=run_data_failures(by_case, _limits(unc_md))))
    return evaluations, problems


def _clamp_lines(by_case: dict[str, RunData], limits) -> list[str]:
    """Samples of the PCA-ATMD run at the motor force limit (the controller's clamp, or the plant's
    motor), counted from the bag's motor force."""
    run = by_case.get("pca_atmd")
    F = getattr(limits, "motor_force_n", None)
    motor = None if run is None else getattr(run.response, "motor_force", None)
    if F is None or motor is None:
        return []
    n = int(np.sum(np.abs(np.nan_to_num(np.asarray(motor, dtype=float))) >= float(F) * (1 - 1e-9)))
    return [f"pca_atmd: {n} samples at the motor force limit {float(F):g} N (clamped)"] if n else []


def run_data_failures(by_case: dict[str, RunData], limits) -> list[str]:
    """:func:`pcatmd_sim.plant.failures.run_failures` of each controlled run read from its bag:
    the controllers' ``interlock_tripped`` events (their sample stamp turned into the run's time),
    the plant's end-stop impacts (``run_finished`` details; the first sample at the stop), the
    stroke and motor force against the specimen's limits, and a non-finite response."""
    from pcatmd_sim.plant.failures import run_failures

    out: list[str] = []
    for case, run in by_case.items():
        if case == "uncontrolled":
            continue
        r = run.response
        label = f"{run.record} {case}"
        trips = []
        for e in run.events:
            if e.get("event") == "interlock_tripped":
                d = e.get("details") or {}
                ns = d.get("stamp_ns")
                t = (int(ns) - run.t0_ns) * 1e-9 if isinstance(ns, int) else None
                src = str(e.get("source") or "")
                atmd = src.split("/atmd_")[1].split("/")[0] if "/atmd_" in src else None
                trips.append({"reason": e.get("reason"), "t_s": t, "atmd": atmd})
        done = next((e.get("details") or {} for e in run.events if e.get("event") == "run_finished"), {})
        impacts = []
        n_imp = done.get("end_stop_impacts") or 0
        stop = done.get("end_stop_m")
        if n_imp and isinstance(stop, int | float):
            a = np.abs(np.asarray(r.stroke, dtype=float))
            at = a.max(axis=1) if a.ndim > 1 else a
            idx = np.flatnonzero(at >= float(stop) * (1 - 1e-9))
            impacts.append({"impacts": int(n_imp), "t_s": float(r.t[idx[0]]) if idx.size else None,
                            "speed_m_per_s": 0.0})
        motor = getattr(r, "motor_force", None)
        out += run_failures(label, r.t, r.stroke, motor, limits, trips, impacts,
                            signals=(r.roof_abs_accel,), rel_velocity=getattr(r, "rel_velocity", None))
    return out


def _metrics(responses: dict, md: dict, floor: float) -> dict:
    """:func:`pcatmd_sim.plant.metrics.record_metrics` of the runs of one record (any number of
    ATMDs), with the specimen the run metadata carries (its weight; the ATMDs' names of a
    list-form config, which must be its ATMDs). The motor force is what the bag says the plant
    applied (``Response.motor_force``), never inferred."""
    from pcatmd_sim.plant.metrics import record_metrics

    names = [a["name"] for a in md.get("atmds") or []]
    if names:
        specimen = run_specimen(md)
        if specimen is None or getattr(specimen, "names", None) != tuple(names):
            raise PcatmdError("the run metadata's specimen parameters do not describe its ATMDs "
                              f"({', '.join(names)})")
    return record_metrics(responses, _weight(md), floor, names or None)


def _table4_index(record: str) -> int:
    """Position of a record in the paper's Table 4 (others after, alphabetically)."""
    try:
        from pcatmd_sim.ground_motions import PAPER_CASES
    except ImportError:
        return 99
    keys = [c.key for c in PAPER_CASES]
    return keys.index(record) if record in keys else len(keys)


def analyze_paths(paths: list[str | Path],
                  pair_by_record: bool = False) -> tuple[list[Evaluation], list[str]]:
    """Find every bag under ``paths``, read them, pair and evaluate; bad bags become problems."""
    runs, problems, unreadable = [], [], []
    for bag_path in find_bags(paths):
        try:
            runs.append(load_run(bag_path))
        except BagError as err:
            problems.append(str(err))
            unreadable.append(Path(bag_path))
    evaluations, pair_problems = evaluate(runs, pair_by_record, tuple(unreadable))
    return evaluations, problems + pair_problems


def format_table(evaluations: list[Evaluation]) -> str:
    """The paper's Table 5 layout (ours from the bags | the paper's experiment); a passive-only
    pair shows no PCA numbers (``—``): only runs that happened have rows. Runs with several ATMDs
    get the table of ``pcatmd simulate --config <it>`` (roof, worst floor, every ATMD)."""
    from pcatmd_sim.plant.table5 import format_table as sim_table

    per_floor = [ev for ev in evaluations if ev.per_floor]
    if per_floor:
        from pcatmd_sim.plant.table5 import format_per_floor_table

        text = format_per_floor_table([ev.as_json() for ev in per_floor],
                                      ("uncontrolled", "passive", "pca_atmd"))
        table5 = [ev for ev in evaluations if not ev.per_floor]
        return text if not table5 else format_table(table5) + "\n\n" + text
    rows = []
    for ev in evaluations:
        gm = SimpleNamespace(name=ev.record, pga_gal=ev.pga_gal, substitute_for=ev.substitute_for)
        rows.append((gm, dict(ev.metrics)))
    return sim_table(rows, [ev.assessment for ev in evaluations], source="from experiment bags",  # type: ignore[misc]
                     paper=all(ev.paper_specimen for ev in evaluations))


def format_csv(evaluations: list[Evaluation]) -> str:
    """One line per record and case: record, pga_gal, substitute_for, case, the metric fields
    (empty = not computed, e.g. RL against an essentially zero uncontrolled response)."""
    from pcatmd_sim.plant.table5 import CASE_KEYS

    lines = ["record,pga_gal,substitute_for,case," + ",".join(CASE_KEYS) + ",bag"]
    for ev in evaluations:
        for case, m in ev.metrics.items():
            vals = ",".join("" if getattr(m, k) is None else f"{float(getattr(m, k)):.6g}" for k in CASE_KEYS)
            lines.append(f"{ev.record},{ev.pga_gal:g},{ev.substitute_for or ''},{case},{vals},"
                         f"{ev.runs[case].path}")
    return "\n".join(lines) + "\n"
