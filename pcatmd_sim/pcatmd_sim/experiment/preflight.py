"""Pre-flight of a real-time run: does this computer's loop fit the sample period?

Before ``pcatmd experiment --clock realtime`` starts its runs, a short lock-step run of the same
graph shape (same launch mode, the same node processes per ATMD, the same actuator; no recorder,
a record of 1e-6 m/s² so that nothing moves) measures the per-step round trip: the wall time
from the plant publishing sample k to the command for k arriving back (plant -> filter ->
controller -> plant; with several ATMDs the slowest ATMD's command, since the plant needs every
one). Real time is refused when that round trip's 99th percentile exceeds ``fraction`` (default
:data:`DEFAULT_FRACTION`) of the sample period Δt: the rest of the period is what the plant's own
step (model, truth topics, recorder) and the scheduler's jitter have left, and a p99 above it
means roughly one deadline miss in a hundred samples or worse.

:func:`decide` is the decision as a pure function (figures in, verdict and one-line message out);
:func:`round_trips` turns the plant's per-sample latencies into those figures; :func:`measure`
runs the lock-step loop (:func:`pcatmd_sim.experiment.single_run.run_one`).
"""

from __future__ import annotations

import math
import os
from dataclasses import asdict, dataclass
from types import SimpleNamespace
from typing import Any

import numpy as np

#: Refuse real time when the round trip's p99 is above this fraction of Δt.
DEFAULT_FRACTION = 0.6
#: Samples of the pre-flight's lock-step loop (1.5 s of sim time at Δt = 5 ms; about a second of
#: wall time at the 250-1100 steps/s the loop runs on a 2-core computer).
PREFLIGHT_SAMPLES = 300
#: The first samples are not counted: the nodes' first callbacks (imports, caches, DDS matching
#: of late readers) are start-up, not the loop.
WARMUP_SAMPLES = 20
#: Ground acceleration of the pre-flight (m/s²): a record has to be played, and this one moves
#: nothing measurable.
PREFLIGHT_ACCEL = 1e-6


@dataclass(frozen=True)
class Preflight:
    """The pre-flight's figures and verdict (times in s, ``fraction`` of Δt).

    ``ok``: real time may start; ``line``: the one line said to the user (also when ok);
    ``processes``: node processes of the shape (plant, per ATMD filter + controller [+ predictor],
    recorder), 1 when composed (+ the recorder's own)."""

    p50_s: float
    p99_s: float
    dt_s: float
    fraction: float
    samples: int
    launch: str
    processes: int
    ok: bool
    line: str
    steps_per_s: float = math.nan
    loadavg_1min: float = math.nan

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready (NaN -> None): what the run metadata and ``--json`` carry as ``preflight``."""
        return {k: (None if isinstance(v, float) and not math.isfinite(v) else v)
                for k, v in asdict(self).items()}


def node_processes(launch: str, n_atmds: int, actuator: str, recorder: bool) -> int:
    """Node processes of a pca_atmd run's graph: the plant, per ATMD a filter and a controller
    (+ a velocity predictor in servo-velocity mode), and the recorder; composed: one process for
    all nodes, + the recorder's own."""
    if launch == "composed":
        return 1 + int(recorder)
    if launch == "per-atmd":
        return 1 + n_atmds + int(recorder)
    per_atmd = 2 + int(actuator.replace("-", "_") == "servo_velocity")
    return 1 + n_atmds * per_atmd + int(recorder)


def _ms(x: float) -> str:
    return f"{x * 1e3:.2f} ms" if math.isfinite(x) else "no answer"


def decide(p50_s: float, p99_s: float, dt_s: float, fraction: float = DEFAULT_FRACTION, *,
           samples: int = 0, launch: str = "installed", processes: int = 4,
           steps_per_s: float = math.nan, loadavg_1min: float = math.nan, unanswered: int = 0) -> Preflight:
    """The verdict on measured round trips (s) against the sample period ``dt_s`` (s).

    Real time is refused when ``p99_s > fraction * dt_s`` (or p99 is not finite: samples went
    unanswered). The message says what was measured (median, p99, as a share of Δt, over how many
    samples, at which load), the margin needed (``fraction`` · Δt) and what would fit: the
    composed launch (every node in one process, no inter-process hop) when not already composed,
    a sample time of at least p99 / ``fraction``, fewer node processes."""
    if not (math.isfinite(dt_s) and dt_s > 0):
        raise ValueError(f"dt_s: must be a finite period > 0 s, got {dt_s}")
    if not (0 < fraction <= 1):
        raise ValueError(f"fraction: must be in (0, 1], got {fraction}")
    budget = fraction * dt_s
    ok = math.isfinite(p99_s) and p99_s <= budget
    load = f", load average {loadavg_1min:.1f}" if math.isfinite(loadavg_1min) else ""
    share = f" = {100 * p99_s / dt_s:.0f} % of Δt {dt_s * 1e3:g} ms" if math.isfinite(p99_s) else ""
    if unanswered:
        share += (f" ({unanswered} of {samples} samples never answered: dropped by a node as older than "
                  "a period, or lost)")
    measured = (f"lock-step round trip plant -> filter -> controller -> plant over {samples} samples, "
                f"{launch} launch, {processes} node process{'es' if processes != 1 else ''}{load}: "
                f"median {_ms(p50_s)}, p99 {_ms(p99_s)}{share}")
    need = f"real time needs p99 <= {100 * fraction:.0f} % of Δt ({budget * 1e3:.2f} ms)"
    if ok:
        return Preflight(p50_s, p99_s, dt_s, fraction, samples, launch, processes, True,
                         f"pre-flight passed: {measured}; {need}", steps_per_s, loadavg_1min)
    fits = []
    if launch == "hand-started":
        fits.append("the nodes composed in one process (as pcatmd experiment --launch composed runs them)")
    elif launch != "composed":
        fits.append("--launch composed (every node in one process; the shape for real time on a 2-core "
                    "computer)")
        if launch != "per-atmd":
            fits.append("--launch per-atmd (each ATMD's filter and controller in one process)")
    if math.isfinite(p99_s):
        fits.append(f"a sample time of at least {p99_s / fraction * 1e3:.1f} ms (specimen.dt; the "
                    "filter and gains are designed for it)")
    fits.append("fewer other programs on this computer" if launch == "composed"
                else "fewer node processes or other programs on this computer")
    return Preflight(p50_s, p99_s, dt_s, fraction, samples, launch, processes, False,
                     f"pre-flight refused real time: {measured}; {need}; what would fit: "
                     f"{', or '.join(fits)} (--no-preflight runs anyway)", steps_per_s, loadavg_1min)


def unanswered(latency_s: Any, warmup: int = WARMUP_SAMPLES) -> int:
    """Samples after the warm-up without an answer (NaN or infinite latency) in :func:`round_trips`'
    sense (several ATMDs: a sample any ATMD left unanswered)."""
    lat = np.asarray(latency_s, dtype=float)
    if lat.ndim == 2:
        lat = np.where(np.isfinite(lat).all(axis=1), 0.0, np.nan)
    lat = lat[warmup:] if lat.size > warmup + 10 else lat
    return int(np.sum(~np.isfinite(lat)))


def round_trips(latency_s: Any, warmup: int = WARMUP_SAMPLES) -> tuple[float, float, int]:
    """(median, p99, samples counted) of the per-step round trip (s) from the plant's per-sample
    latencies ``latency_s`` (``(n,)``, or ``(n, m)`` with several ATMDs: the step waits for every
    ATMD, so the slowest counts). The first ``warmup`` samples are start-up and left out; an
    unanswered sample (NaN) makes the p99 infinite."""
    lat = np.asarray(latency_s, dtype=float)
    if lat.ndim == 2:
        lat = np.where(np.isnan(lat).any(axis=1), np.nan, lat.max(axis=1, initial=-np.inf))
    lat = lat[warmup:] if lat.size > warmup + 10 else lat
    if lat.size == 0:
        return math.nan, math.inf, 0
    finite = lat[np.isfinite(lat)]
    p50 = float(np.median(finite)) if finite.size else math.nan
    p99 = float(np.percentile(finite, 99)) if finite.size == lat.size else math.inf
    return p50, p99, int(lat.size)


def measure(spec: dict[str, Any], dt_s: float, n_atmds: int, fraction: float = DEFAULT_FRACTION,
            samples: int = PREFLIGHT_SAMPLES, run_one: Any = None) -> Preflight:
    """Run the pre-flight's lock-step loop for the real-time run ``spec`` (run_one keys: its
    config, gains, actuator, launch, force limit) and decide. Its own fresh namespace, no bag,
    no noise, friction and quantisation as the run; the plant's per-sample latencies give the
    figures. ``run_one``: the runner (default :func:`pcatmd_sim.experiment.single_run.run_one`)."""
    if run_one is None:
        from pcatmd_sim.experiment.single_run import run_one

    xg = PREFLIGHT_ACCEL * np.sin(np.arange(samples) * 2 * math.pi * dt_s)
    gm = SimpleNamespace(name="preflight", accel=xg, pga_gal=PREFLIGHT_ACCEL * 100, substitute_for=None,
                         provenance=None)
    keep = ("gains", "gains_source", "actuator", "friction", "quantize", "force_limit_n", "config",
            "launch", "ros2")
    run = {k: spec[k] for k in keep if k in spec}
    run.update(ground_motion=gm, record="preflight", case="pca_atmd", clock="lockstep", bag=None,
               noise_seed=None, duration_s=0.0, namespace=None, run_id="preflight")
    res = run_one(run)
    p50, p99, n = round_trips(res["latency_s"])
    launch = str(spec.get("launch", "installed"))
    try:
        load = os.getloadavg()[0]
    except OSError:
        load = math.nan
    procs = node_processes(launch, n_atmds, str(spec.get("actuator", "force")), recorder=False)
    return decide(p50, p99, dt_s, fraction, samples=n, launch=launch, processes=procs,
                  steps_per_s=float(res["meta"].get("steps_per_s", math.nan)), loadavg_1min=load,
                  unanswered=unanswered(res["latency_s"]))
