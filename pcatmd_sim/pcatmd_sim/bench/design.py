"""``pcatmd benchmark design``: how the gain design's cost grows with the building.

Figures, each beside a same-run baseline (:mod:`pcatmd_sim.bench.stats`):

* scaling: one evaluation of J and its gradient (Eqs. A9-A11: the Schur factorisation of the
  closed loop, H, L, the gradient; :meth:`OutputFeedbackProblem.evaluate`) on uniform frames
  (``pcatmd_control.config.generated_configs``) of n = 16 ... 300 states, against one
  ``scipy.linalg.solve_discrete_lyapunov(method="bilinear")`` of the same closed loop, and beside
  it its O(n³) kernels alone (the factorisation of the loop and the two Lyapunov solves of
  Eqs. A9/A10, :class:`pcatmd_control.design.output_feedback.SchurLoop`); a table, the exponent
  of ``time ∝ n^p`` fitted to each by least squares on log-log (all n, and n >= 96 where the n³
  work dominates), and a log-log PNG. Why the evaluation's exponent is below 3 over small n:
  :data:`WHY_SUB_CUBIC`;
* design scaling: the nominal design of uniform frames of 17 ... 129 states, whole, and the
  time its SchurLoop kernels take inside it (:func:`kernel_clock`), each with its fitted exponent;
* designs: the nominal design of the 30- and 60-storey uniform frames (one ATMD on the roof),
  the robust (default) design of the 30-storey one, and the nominal decentralised design of 10
  ATMDs on the Sadek 10-storey building (``config/sadek_10storey_10atmd.yaml``), each against
  one bilinear Lyapunov solve of its closed loop at the designed gains (so the ratio reads
  "the design costs this many Lyapunov solves");
* campaign: ``simulate`` of the paper's seven records × three noise seeds on the 30-storey frame
  in one process against :func:`pcatmd_sim.plant.workers.process_map` on every CPU (higher
  ratio = speed-up);
* baselines: ``pcatmd baselines --suite farfield``'s record × family work (the 44 far-field
  components at Sa(T1) = 0.3 g on the Sadek 10-storey building: the uncontrolled references,
  every passive row and one equal-effort LQR search) on one process against a
  :class:`pcatmd_sim.plant.passive_baselines.RecordRuns` on every CPU (higher ratio = speed-up).

Every figure runs ``repeats`` times (``quick``: the 30-storey nominal design only, the table to
64 states, the design scaling to 33 states, four records; four suite components, passive rows
only). Wall times (s) in this process, BLAS on one thread; the designs' CPU times beside them (on
a loaded machine wall time is CPU time times the load's share).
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
SCALING_STATES = (16, 24, 32, 48, 64, 96, 128, 150, 200, 300)
#: Smallest state count of the second exponent fit (the n³ work dominates from about here).
LARGE_STATES = 96
#: Target state counts of the nominal designs of the design-scaling fit (the 30- and 60-storey
#: frames of the design figures are 69 and 129 states).
DESIGN_STATES = (16, 32, 64, 128)
#: What the benchmark says about the exponent (docs/design.md has the measured figures).
WHY_SUB_CUBIC = (
    "the flops are n³ (no Kronecker path: that would read 6), and the O(n³) kernels are 70-96 % "
    "of an evaluation at every n (the Python-level rest, about 0.5 ms at n = 17, grows as n^2); "
    "but LAPACK's eig/Schur/SVD on one thread do not run at a fixed flop rate at these sizes: "
    "their rate still grows with n (per-call set-up and BLAS-2 work dominate small n, blocking pays "
    "more as n grows), so even the bare kernels fit n^2.4-2.8 over 17-300, as scipy's bilinear "
    "solve does; from about 97 states the L solve's eigenvector residual misses its 1e-9 check and "
    "L takes the Schur recursion (a second factorisation and a column loop), a step up that a fit "
    "spanning it reads as a steeper slope")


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


def kernel_clock() -> Any:
    """A context manager that yields ``{"s": seconds, "factorisations": count}`` accumulating
    the time spent in :class:`pcatmd_control.design.output_feedback.SchurLoop`'s factorisation and
    Lyapunov solves (``__init__``, ``solve``, ``solve_adjoint`` and the Schur form; a nested call
    counts once), the O(n³) kernels of a design, and the loops factorised, while inside: the
    methods are wrapped with a clock for the block, restored after."""
    import contextlib

    from pcatmd_control.design.output_feedback import SchurLoop

    @contextlib.contextmanager
    def clock() -> Any:
        spent = {"s": 0.0, "factorisations": 0}
        depth = [0]
        names = ("__init__", "solve", "solve_adjoint", "_schur_form")
        originals = {name: getattr(SchurLoop, name) for name in names}

        def wrap(name: str, fn: Callable[..., Any]) -> Callable[..., Any]:
            def timed_call(*args: Any, **kwargs: Any) -> Any:
                if name == "__init__":
                    spent["factorisations"] += 1
                depth[0] += 1
                t0 = time.perf_counter()
                try:
                    return fn(*args, **kwargs)
                finally:
                    depth[0] -= 1
                    if depth[0] == 0:
                        spent["s"] += time.perf_counter() - t0
            return timed_call

        for name, fn in originals.items():
            setattr(SchurLoop, name, wrap(name, fn))
        try:
            yield spent
        finally:
            for name, fn in originals.items():
                setattr(SchurLoop, name, fn)

    return clock()


def _frame_of_states(target: int) -> tuple[Any, int]:
    """(the first uniform frame of >= ``target`` states, its storeys)."""
    probe = _states(_frame(2)) - 2  # a frame's states: 2 per storey + 2 (the ATMD) + the filter's
    storeys = max(2, math.ceil((target - probe) / 2) + 1)
    return _frame(storeys), storeys


def _fits(n: list[int], rows: list[dict[str, Any]], keys: tuple[str, ...], large: int) -> dict[str, Any]:
    """Fitted exponents of each ``rows[k][key]`` (seconds) over all n and over n >= ``large``."""
    out: dict[str, Any] = {}
    big = [k for k, x in enumerate(n) if x >= large]
    for key in keys:
        t = [r[key] for r in rows]
        out[key] = fitted_exponent(n, t)
        out[f"{key}_large_n"] = (fitted_exponent([n[k] for k in big], [t[k] for k in big])
                                 if len(big) >= 2 else math.nan)
    return out


def _scaling(print_fn: Callable[..., None], repeats: int, quick: bool) -> dict[str, Any]:
    rows = []
    targets = SCALING_STATES[:5] if quick else SCALING_STATES
    print_fn(f"J + gradient evaluation (Schur, Eqs. A9-A11) vs one scipy bilinear Lyapunov solve, "
             f"{repeats} repeats; inside each evaluation the time of its O(n³) kernels (the loop's "
             f"factorisation and the Lyapunov pair of Eqs. A9/A10, SchurLoop) and of the rest")
    print_fn(f"  {'states':>6} {'storeys':>7} {'evaluation':>12} {'kernels':>12} {'rest':>12} "
             f"{'bilinear':>12} {'ratio':>7}")
    for target in targets:
        spec, storeys = _frame_of_states(target)
        problem = design_problem(spec)
        G = spec.complete_model().phase_gain_matrix(NEUTRAL_GAINS)
        Acl = problem.closed_loop(G)
        ev, kn = [], []
        for _ in range(repeats):
            problem.forget_loops()  # a new closed loop every time, as in a line search
            with kernel_clock() as spent:
                t0 = time.perf_counter()
                problem.evaluate(G)
                ev.append(time.perf_counter() - t0)
            kn.append(spent["s"])
        bl = stats.repeat(stats.timed(_bilinear(Acl, problem.Z0)), repeats)
        c = stats.compare(ev, bl, "s", False, f"J + gradient at {Acl.shape[0]} states",
                          "one scipy solve_discrete_lyapunov(method='bilinear') of the same loop")
        ker = stats.summary(kn, "s")
        rest = stats.summary([e - k for e, k in zip(ev, kn, strict=True)], "s")
        rows.append({"states": int(Acl.shape[0]), "storeys": storeys, **c, "kernels": ker, "rest": rest})
        print_fn(f"  {Acl.shape[0]:>6} {storeys:>7} {c['figure']['median'] * 1e3:>9.2f} ms "
                 f"{ker['median'] * 1e3:>9.2f} ms {rest['median'] * 1e3:>9.2f} ms "
                 f"{c['baseline']['median'] * 1e3:>9.2f} ms {c['ratio']:>7.2f}")
    n = [r["states"] for r in rows]
    times = [{"evaluation": r["figure"]["median"], "kernels": r["kernels"]["median"],
              "rest": r["rest"]["median"], "bilinear": r["baseline"]["median"]} for r in rows]
    fits = _fits(n, times, ("evaluation", "kernels", "rest", "bilinear"), LARGE_STATES)
    share = [t["kernels"] / t["evaluation"] for t in times]
    print_fn(f"  fitted exponent (time ∝ n^p), n = {n[0]} ... {n[-1]}: "
             f"evaluation p = {fits['evaluation']:.2f}, its O(n³) kernels p = {fits['kernels']:.2f}, "
             f"the rest p = {fits['rest']:.2f}, bilinear p = {fits['bilinear']:.2f}; the kernels' "
             f"share of an evaluation {share[0]:.0%} at n = {n[0]}, {share[-1]:.0%} at n = {n[-1]}")
    if math.isfinite(fits["evaluation_large_n"]):
        print_fn(f"  fitted exponent on n >= {LARGE_STATES}: "
                 f"evaluation p = {fits['evaluation_large_n']:.2f}, "
                 f"kernels p = {fits['kernels_large_n']:.2f}, bilinear p = {fits['bilinear_large_n']:.2f}")
    print_fn(f"  why the fit reads below 3: {WHY_SUB_CUBIC}")
    return {"rows": rows, "exponent": fits["evaluation"], "baseline_exponent": fits["bilinear"],
            "exponent_large_n": fits["evaluation_large_n"], "kernel_exponent": fits["kernels"],
            "kernel_exponent_large_n": fits["kernels_large_n"], "rest_exponent": fits["rest"],
            "baseline_exponent_large_n": fits["bilinear_large_n"], "kernel_share": share,
            "why": WHY_SUB_CUBIC}


def _design_scaling(print_fn: Callable[..., None], quick: bool) -> dict[str, Any]:
    """The nominal design of uniform frames of :data:`DESIGN_STATES` (once each): wall time, the
    time in its SchurLoop kernels (:func:`kernel_clock`) and the loops it factorised; exponents
    of the whole design, of its kernels and of the time per factorisation (a design's iteration
    count differs from frame to frame, so only the last is one kernel's cost against n)."""
    rows = []
    targets = DESIGN_STATES[:2] if quick else DESIGN_STATES
    print_fn("nominal design against states: whole design, its O(n³) kernels (SchurLoop) inside it, "
             "the loops it factorised")
    print_fn(f"  {'states':>6} {'storeys':>7} {'design':>10} {'kernels':>10} {'share':>6} {'loops':>6} "
             f"{'per loop':>10}")
    for target in targets:
        spec, storeys = _frame_of_states(target)
        with kernel_clock() as spent:
            t0 = time.perf_counter()
            result = design_phase_gains(spec, robust=False)
            wall = time.perf_counter() - t0
        n = _states(spec)
        loops = max(int(spent["factorisations"]), 1)
        rows.append({"states": n, "storeys": storeys, "design_s": wall, "kernels_s": spent["s"],
                     "factorisations": int(spent["factorisations"]), "per_factorisation_s": wall / loops,
                     "cost_J": float(getattr(result, "cost_J", math.nan))})
        print_fn(f"  {n:>6} {storeys:>7} {wall:>8.2f} s {spent['s']:>8.2f} s {spent['s'] / wall:>6.0%} "
                 f"{loops:>6} {wall / loops * 1e3:>7.2f} ms")
    n = [r["states"] for r in rows]
    times = [{"design": r["design_s"], "kernels": r["kernels_s"], "per_loop": r["per_factorisation_s"]}
             for r in rows]
    fits = _fits(n, times, ("design", "kernels", "per_loop"), LARGE_STATES)
    print_fn(f"  fitted exponent, n = {n[0]} ... {n[-1]}: whole design p = {fits['design']:.2f}, its kernels "
             f"p = {fits['kernels']:.2f}, design time per factorised loop p = {fits['per_loop']:.2f}")
    return {"rows": rows, "exponent": fits["design"], "kernel_exponent": fits["kernels"],
            "per_factorisation_exponent": fits["per_loop"]}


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
    kern = np.array([r["kernels"]["median"] for r in rows])
    ax.loglog(n, kern, "^-", label=f"its O(n³) kernels alone, p = {scaling['kernel_exponent']:.2f}")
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


#: Design level of the baselines figure (g, 5 %-damped Sa at the building's first period).
BASELINES_SA_G = 0.3


def _baselines(print_fn: Callable[..., None], quick: bool, repeats: int, root: Path) -> dict[str, Any]:
    """``baselines --suite farfield``'s record × family work on one process against every CPU.

    The work (module docstring): :class:`pcatmd_sim.plant.passive_baselines.RecordRuns` over the
    suite (its workers' start and the uncontrolled references included), every passive row
    (:func:`pcatmd_sim.plant.passive_baselines.passive_baselines`, the H2 tunings in this process)
    and one LQR search for the configured device's peak force
    (:func:`pcatmd_sim.plant.active_baselines.equal_effort`). Same jobs either way; the figures
    of the two runs are checked equal (to 1e-12 relative) before the times count."""
    from pcatmd_sim.ground_motions.suite import design_level_suite
    from pcatmd_sim.plant.active_baselines import equal_effort, lqr_family, peak_motor_force
    from pcatmd_sim.plant.passive_baselines import VARIANTS, RecordRuns, passive_baselines

    spec = load_specimen(root / "config" / "sadek_10storey.yaml")
    t1 = 1.0 / float(spec.system.with_atmds_locked().natural_frequencies_hz()[0])
    records = [(gm.name, gm) for gm in design_level_suite(t1, BASELINES_SA_G, spec.dt, "farfield")]
    if quick:
        records = records[:4]
    workers = max(2, os.cpu_count() or 1)
    found: dict[int, list[Any]] = {}

    cpu: dict[int, list[tuple[float, float]]] = {}

    def work(n_workers: int) -> Callable[[], None]:
        def go() -> None:
            import resource

            c0, r0 = time.process_time(), resource.getrusage(resource.RUSAGE_CHILDREN)
            with RecordRuns(spec, records, n_workers) as runs:
                rows = passive_baselines(spec, runs)
                found[n_workers] = [r["records"] for r in rows]
                if not quick:
                    target = max(p["peak_device_force_n"] for p in rows[0]["records"].values())
                    figs = equal_effort(lambda K: runs.run("lqr", lqr_gain=K), lqr_family(spec),
                                        peak_motor_force, target)[3]
                    found[n_workers].append(runs.rows(figs))
            r1 = resource.getrusage(resource.RUSAGE_CHILDREN)  # the workers, reaped with the block
            cpu.setdefault(n_workers, []).append(
                (time.process_time() - c0, r1.ru_utime + r1.ru_stime - r0.ru_utime - r0.ru_stime))
        return go

    one = stats.repeat(stats.timed(work(1)), repeats)
    many = stats.repeat(stats.timed(work(workers)), repeats)
    same = all(_same_figures(a, b) for a, b in zip(found[1], found[workers], strict=True))
    c = stats.compare([1.0 / t for t in many], [1.0 / t for t in one], "runs/s", True,
                      f"baselines --suite farfield work ({len(records)} records: references, "
                      f"{len(VARIANTS)} passive rows{'' if quick else ', one equal-effort LQR search'}) "
                      f"on {workers} processes",
                      "the same jobs in one process")
    # CPU seconds (median over the repeats): this process's and the workers'. On a loaded machine
    # the wall ratio says how the run shared the cores; the CPU split says what the parallel
    # run costs and how much of it is serial (this process's part).
    parent = stats.summary([a for a, _ in cpu[workers]], "s")["median"]
    kids = stats.summary([b for _, b in cpu[workers]], "s")["median"]
    alone = stats.summary([a + b for a, b in cpu[1]], "s")["median"]
    c.update(workers=workers, records=len(records), same_figures=same,
             cpu_one_process_s=alone, cpu_parent_s=parent, cpu_workers_s=kids)
    print_fn(stats.line(c) + f" (speed-up {c['ratio']:.2f}x; figures equal to one process's: {same}); "
             f"CPU {alone:.1f} s in one process, {parent:.1f} s in this process + {kids:.1f} s in the "
             f"{workers} workers")
    return c


def _same_figures(a: dict[str, dict[str, float]], b: dict[str, dict[str, float]]) -> bool:
    """Every record's figures of ``a`` within 1e-12 relative of ``b``'s (same records, same keys)."""
    return a.keys() == b.keys() and all(
        a[n].keys() == b[n].keys() and all(math.isclose(a[n][k], b[n][k], rel_tol=1e-12, abs_tol=0.0)
                                           for k in a[n]) for n in a)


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
        design_scaling = _design_scaling(print_fn, quick)
        designs = _designs(print_fn, quick, root, repeats)
    campaign = _campaign(print_fn, quick, repeats, root)
    with one_blas_thread():  # as the command's process runs (cli.main), its workers likewise
        baselines = _baselines(print_fn, quick, repeats, root)
    after = stats.machine_state()
    print_fn(f"  ({stats.load_text(after)} at the end)")
    return {"scaling": scaling, "plot": None if png is None else str(png), "design_scaling": design_scaling,
            "designs": designs, "campaign": campaign, "baselines": baselines, "machine_before": state,
            "machine_after": after}
