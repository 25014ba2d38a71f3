"""``pcatmd benchmark design``: how the gain design's cost grows with the building.

Figures, each beside a same-run baseline (:mod:`pcatmd_sim.bench.stats`):

* scaling: one evaluation of J and its gradient (Eqs. A9-A11: the Schur factorisation of the
  closed loop, H, L, the gradient; :meth:`OutputFeedbackProblem.evaluate`) on uniform frames
  (``pcatmd_control.config.generated_configs``) of n = 16 ... 150 states, against one
  ``scipy.linalg.solve_discrete_lyapunov(method="bilinear")`` of the same closed loop; a table,
  the exponent of ``time ∝ n^p`` fitted to both by least squares on log-log, and a log-log PNG;
* designs: the nominal design of the 30- and 60-storey uniform frames (one ATMD on the roof),
  the robust (default) design of the 30-storey one, and the nominal decentralised design of 10
  ATMDs on the Sadek 10-storey building (``config/sadek_10storey_10atmd.yaml``), each against
  one bilinear Lyapunov solve of its closed loop at the designed gains (so the ratio reads
  "the design costs this many Lyapunov solves");
* campaign: ``simulate`` of the paper's seven records × three noise seeds on the 30-storey frame
  in one process against :func:`pcatmd_sim.plant.workers.process_map` on every CPU (higher
  ratio = speed-up).

Every figure runs ``repeats`` times (``quick``: the 30-storey nominal design only, the table to
64 states, four records). Wall times (s) in this process, BLAS on one thread; the designs' CPU
times beside them (on a loaded machine wall time is CPU time times the load's share).
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from pcatmd_control.config.generated_configs import uniform_frame_parameters
from pcatmd_control.config.specimen import flatten, load_specimen, specimen_from_parameters
from pcatmd_control.design.gain_design import NEUTRAL_GAINS, design_phase_gains, design_problem
from pcatmd_control.model.blas import one_blas_thread
from scipy.linalg import solve_discrete_lyapunov

from pcatmd_sim.bench import stats

#: Target state counts of the scaling table (the nearest uniform frame is used).
SCALING_STATES = (16, 24, 32, 48, 64, 96, 128, 150)
#: Smallest state count of the second exponent fit (the n³ work dominates from about here).
LARGE_STATES = 48


def _frame(n_storeys: int) -> Any:
    return specimen_from_parameters(flatten(uniform_frame_parameters(n_storeys)))


def _states(specimen: Any) -> int:
    return int(specimen.complete_model().A.shape[0])


def _bilinear(Acl: np.ndarray, Q: np.ndarray) -> Callable[[], object]:
    return lambda: solve_discrete_lyapunov(Acl, Q, method="bilinear")


def fitted_exponent(n: list[int], t: list[float]) -> float:
    """p of ``t ≈ c·n^p``, least squares on ``log t = log c + p·log n``."""
    x, y = np.log(np.asarray(n, float)), np.log(np.asarray(t, float))
    return float(np.polyfit(x, y, 1)[0])


def _scaling(print_fn: Callable[..., None], repeats: int, quick: bool) -> dict[str, Any]:
    rows = []
    targets = SCALING_STATES[:5] if quick else SCALING_STATES
    probe = _states(_frame(2)) - 2  # a frame's states: 2 per storey + 2 (the ATMD) + the filter's
    print_fn(f"J + gradient evaluation (Schur, Eqs. A9-A11) vs one scipy bilinear Lyapunov solve, "
             f"{repeats} repeats")
    print_fn(f"  {'states':>6} {'storeys':>7} {'evaluation':>12} {'bilinear':>12} {'ratio':>7}")
    for target in targets:
        storeys = max(2, math.ceil((target - probe) / 2) + 1)  # the first frame of >= target states
        spec = _frame(storeys)
        problem = design_problem(spec)
        G = spec.complete_model().phase_gain_matrix(NEUTRAL_GAINS)
        Acl = problem.closed_loop(G)

        def evaluate(problem: Any = problem, G: np.ndarray = G) -> None:
            problem.forget_loops()  # a new closed loop every time, as in a line search
            problem.evaluate(G)

        ev = stats.repeat(stats.timed(evaluate), repeats)
        bl = stats.repeat(stats.timed(_bilinear(Acl, problem.Z0)), repeats)
        c = stats.compare(ev, bl, "s", False, f"J + gradient at {Acl.shape[0]} states",
                          "one scipy solve_discrete_lyapunov(method='bilinear') of the same loop")
        rows.append({"states": int(Acl.shape[0]), "storeys": storeys, **c})
        print_fn(f"  {Acl.shape[0]:>6} {storeys:>7} {c['figure']['median'] * 1e3:>9.2f} ms "
                 f"{c['baseline']['median'] * 1e3:>9.2f} ms {c['ratio']:>7.2f}")
    n = [r["states"] for r in rows]
    p_ours = fitted_exponent(n, [r["figure"]["median"] for r in rows])
    p_base = fitted_exponent(n, [r["baseline"]["median"] for r in rows])
    print_fn(f"  fitted exponent (time ∝ n^p): evaluation p = {p_ours:.2f}, bilinear p = {p_base:.2f} "
             f"(n = {n[0]} ... {n[-1]})")
    # Below about 48 states a call's fixed cost (Python, LAPACK set-up) hides the n³ work.
    large = [k for k, r in enumerate(rows) if r["states"] >= LARGE_STATES]
    p_large = math.nan
    if len(large) >= 2:
        p_large = fitted_exponent([n[k] for k in large], [rows[k]["figure"]["median"] for k in large])
        print_fn(f"  fitted exponent on n >= {LARGE_STATES}: evaluation p = {p_large:.2f}")
    return {"rows": rows, "exponent": p_ours, "baseline_exponent": p_base, "exponent_large_n": p_large}


def _plot(scaling: dict[str, Any], out: Path) -> Path | None:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ModuleNotFoundError:
        return None
    rows = scaling["rows"]
    n = np.array([r["states"] for r in rows], float)
    ours = np.array([r["figure"]["median"] for r in rows])
    base = np.array([r["baseline"]["median"] for r in rows])
    fig, ax = plt.subplots(figsize=(6, 4.5))
    ax.loglog(n, ours, "o-", label=f"J + gradient (Schur), p = {scaling['exponent']:.2f}")
    ax.loglog(n, base, "s--", label=f"scipy bilinear Lyapunov, p = {scaling['baseline_exponent']:.2f}")
    ax.loglog(n, ours[0] * (n / n[0]) ** 3, ":", color="grey", label="n³")
    ax.set_xlabel("closed-loop states n")
    ax.set_ylabel("time (s)")
    ax.set_title("design kernel cost against model size")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    out.mkdir(parents=True, exist_ok=True)
    path = out / "design_scaling.png"
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)
    return path


def _design_figure(print_fn: Callable[..., None], what: str, run: Callable[[], Any],
                   loop_of: Callable[[Any], tuple[np.ndarray, np.ndarray]], target_s: float,
                   repeats: int) -> dict[str, Any]:
    walls, cpus = [], []
    result = None
    for _ in range(max(stats.MIN_REPEATS, repeats)):
        t0, cpu0 = time.perf_counter(), time.process_time()
        result = run()
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - cpu0)
    Acl, Q = loop_of(result)
    base = stats.repeat(stats.timed(_bilinear(Acl, Q)), repeats)
    c = stats.compare(walls, base, "s", False, what, "one scipy solve_discrete_lyapunov(method='bilinear') "
                      f"of its {Acl.shape[0]}-state loop")
    wall = c["figure"]["median"]
    c.update(states=int(Acl.shape[0]), cpu_s=stats.summary(cpus, "s"), target_s=target_s,
             within_target=bool(wall <= target_s), cost_J=float(getattr(result, "cost_J", math.nan)))
    met = "met" if wall <= target_s else "NOT met"
    print_fn(f"{what} ({Acl.shape[0]} states): {stats.triple(c['figure'])} wall, median "
             f"{c['cpu_s']['median']:.2f} s CPU (target <= {target_s:g} s: {met}); "
             f"baseline {stats.triple(c['baseline'])}, ratio {c['ratio']:.0f}")
    return c


def _one_atmd_loop(specimen: Any) -> Callable[[Any], tuple[np.ndarray, np.ndarray]]:
    def loop(design: Any) -> tuple[np.ndarray, np.ndarray]:
        problem = design_problem(specimen)
        return problem.closed_loop(design.G), problem.Z0

    return loop


def _designs(print_fn: Callable[..., None], quick: bool, root: Path, repeats: int) -> dict[str, Any]:
    out: dict[str, Any] = {}
    f30 = load_specimen(root / "config" / "uniform_30storey.yaml")
    out["nominal_30_storey"] = _design_figure(
        print_fn, "nominal design, 30-storey frame, 1 ATMD", lambda: design_phase_gains(f30, robust=False),
        _one_atmd_loop(f30), 10.0, repeats)
    if quick:
        return out
    f60 = load_specimen(root / "config" / "uniform_60storey.yaml")
    out["nominal_60_storey"] = _design_figure(
        print_fn, "nominal design, 60-storey frame, 1 ATMD", lambda: design_phase_gains(f60, robust=False),
        _one_atmd_loop(f60), 60.0, repeats)
    out["robust_30_storey"] = _design_figure(
        print_fn, "robust design, 30-storey frame, 1 ATMD", lambda: design_phase_gains(f30),
        _one_atmd_loop(f30), 60.0, repeats)
    from pcatmd_control.design.decentralised_design import design_decentralised_gains

    s10 = load_specimen(root / "config" / "sadek_10storey_10atmd.yaml")

    def atmds_loop(design: Any) -> tuple[np.ndarray, np.ndarray]:
        model = s10.complete_model()
        return model.closed_loop(design.gains), model.E @ model.E.T

    out["nominal_10_atmds"] = _design_figure(
        print_fn, "nominal design, 10 ATMDs on the 10-storey building",
        lambda: design_decentralised_gains(s10, robust=False), atmds_loop, 60.0, repeats)
    return out


#: Accelerometer-noise seeds per record of the campaign figure (a record suite × noise draws).
CAMPAIGN_SEEDS = 3


def _campaign(print_fn: Callable[..., None], quick: bool, repeats: int, root: Path) -> dict[str, Any]:
    """``simulate``'s record-suite loop on one process against every CPU (same jobs).

    The jobs: the paper's seven records × :data:`CAMPAIGN_SEEDS` noise draws on the 30-storey
    frame (about 7 s of one core: a campaign where a second process pays; each worker costs about
    half a second of interpreter, numpy and scipy start). The one process runs as ``simulate``
    runs it there (every BLAS thread for a loop of more than 64 states,
    :func:`pcatmd_sim.plant.offline.blas_threads_for`); each worker keeps one BLAS thread."""
    from pcatmd_sim.ground_motions import PAPER_CASES
    from pcatmd_sim.plant.run_inputs import load_input, plain_lqr
    from pcatmd_sim.plant.table5 import simulate_record_job
    from pcatmd_sim.plant.workers import process_map

    spec = load_specimen(root / "config" / "uniform_30storey.yaml")
    with one_blas_thread():
        gains = design_phase_gains(spec, robust=False).gains
    K = plain_lqr(spec)
    cases = PAPER_CASES[:4] if quick else PAPER_CASES
    seeds = range(1 if quick else CAMPAIGN_SEEDS)
    jobs = [(spec, load_input(spec, c.key, c.pga_gal), gains, K, seed, 0.1 / 3, math.inf)
            for c in cases for seed in seeds]
    workers = max(2, os.cpu_count() or 1)

    one = stats.repeat(stats.timed(lambda: process_map(simulate_record_job, jobs, 1)), repeats)
    many = stats.repeat(stats.timed(lambda: process_map(simulate_record_job, jobs, workers)), repeats)
    c = stats.compare([1.0 / t for t in many], [1.0 / t for t in one], "campaigns/s", True,
                      f"simulate of {len(cases)} records x {len(seeds)} noise seeds on the 30-storey frame, "
                      f"{workers} processes", "the same jobs in one process")
    c["workers"] = workers
    c["jobs"] = len(jobs)
    print_fn(stats.line(c) + f" (speed-up {c['ratio']:.2f}x)")
    return c


def run_benchmark(print_fn: Callable[..., None] = print, quick: bool = False, repeats: int = 3,
                  out: Path | None = None) -> dict[str, Any]:
    """Every figure of the module docstring (JSON-ready); the PNG goes to ``out``."""
    from pcatmd_control.config.specimen import default_config_path

    root = default_config_path().parent.parent
    state = stats.machine_state()
    repeats = max(stats.MIN_REPEATS, repeats)
    print_fn(f"design cost against model size; {stats.load_text(state)}")
    with one_blas_thread():
        scaling = _scaling(print_fn, repeats, quick)
        png = _plot(scaling, out or Path("out") / "benchmark")
        if png is not None:
            print_fn(f"  log-log plot: {png}")
        designs = _designs(print_fn, quick, root, repeats)
    campaign = _campaign(print_fn, quick, repeats, root)
    after = stats.machine_state()
    print_fn(f"  ({stats.load_text(after)} at the end)")
    return {"scaling": scaling, "plot": None if png is None else str(png), "designs": designs,
            "campaign": campaign, "machine_before": state, "machine_after": after}
