"""``pcatmd benchmark offline``: the offline simulator against three same-run baselines.

A 60 s record at 200 Hz (12,000 samples; ``quick``: 2,000) of seeded band-limited noise scaled
to 65 gal, through all four cases (uncontrolled, passive, PCA-ATMD with noise, LQR). Every side
runs the identical closed loops ``x[k+1] = A x + B w``, ``y = C x + D w`` of
:func:`pcatmd_sim.plant.offline.closed_loops`:

* ours: :func:`~pcatmd_sim.plant.offline.propagate` (block-wise matrix powers) + the output
  products; and the whole :func:`~pcatmd_sim.plant.offline.simulate_all` including the model
  assembly (expm, filter, closed loops) and the :class:`Response` objects;
* a plain numpy loop, one ``A @ x + B @ w`` per sample (what one would write first);
* a compiled lower bound: the loop in modal form (``A = V Λ V⁻¹``), each mode a first-order
  ``scipy.signal.lfilter`` over the whole record (C code), then ``y = Re(C V z) + D w``;
* ``scipy.signal.dlsim`` on the same ``(A, B, C, D)``.

Each figure is min / median / max of ``repeats`` wall times (s) in this process; the largest
output difference of each baseline against ours is printed as a check. Also measured: one BLAS
thread against all of them in :func:`propagate` for random stable systems of growing size (the
crossover behind :data:`~pcatmd_sim.plant.offline.BLAS_ONE_THREAD_MAX_STATES`), and ``pcatmd
simulate --record all`` end to end (a fresh interpreter, its default output), with the design
cache warm and cold, against the bare interpreter importing numpy and scipy.linalg.
"""

from __future__ import annotations

import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from pcatmd_control.config.specimen import default_config_path, load_specimen
from pcatmd_control.model.complete_model import PAPER_GAINS
from scipy import signal

from pcatmd_sim.bench import stats
from pcatmd_sim.plant import offline
from pcatmd_sim.plant.offline import CASES, LinearLoop, closed_loops, propagate, simulate_all
from pcatmd_sim.plant.sensor_noise import accelerometer_noise


def _record(n: int, dt: float) -> np.ndarray:
    rng = np.random.default_rng(1940)
    b, a = signal.butter(2, [0.3, 15.0], btype="band", fs=1.0 / dt)
    x = signal.lfilter(b, a, rng.normal(0.0, 1.0, n))
    return 0.65 * x / np.max(np.abs(x))


def numpy_loop(lp: LinearLoop, W: np.ndarray) -> np.ndarray:
    """Outputs of one loop, one sample per Python iteration (the plain baseline)."""
    A, B, C, D = lp.A, lp.B, lp.C, lp.D
    x = np.zeros(A.shape[0])
    Y = np.empty((W.shape[0], C.shape[0]))
    for k, w in enumerate(W):
        Y[k] = C @ x + D @ w
        x = A @ x + B @ w
    return Y


def modal_lfilter(lp: LinearLoop, W: np.ndarray) -> np.ndarray:
    """Outputs of one loop in modal form, each mode one compiled first-order ``lfilter``.

    ``z = V⁻¹ x`` obeys ``z_i[k+1] = λ_i z_i[k] + (V⁻¹ B w[k])_i``: the filter ``q⁻¹ / (1 - λ_i q⁻¹)``
    on the modal input. Accurate to the eigenvector matrix's condition number (printed)."""
    lam, V = np.linalg.eig(lp.A)
    # A conjugate pair of modes has conjugate trajectories (A, B, w real): filter one of each pair
    # and count it twice in the real part.
    keep = np.flatnonzero(lam.imag >= 0)
    weight = np.where(lam[keep].imag > 0, 2.0, 1.0)
    U = W @ np.linalg.solve(V, lp.B.astype(complex))[keep].T  # (n, modes kept) modal inputs
    Z = np.empty_like(U)
    for j, li in enumerate(lam[keep]):
        Z[:, j] = signal.lfilter([0.0, 1.0], [1.0, -li], U[:, j])
    return (Z @ ((lp.C @ V[:, keep]) * weight).T).real + W @ lp.D.T


def _dlsim(lp: LinearLoop, W: np.ndarray, dt: float) -> np.ndarray:
    return signal.dlsim((lp.A, lp.B, lp.C, lp.D, dt), W)[1]


def _ours(lp: LinearLoop, W: np.ndarray) -> np.ndarray:
    X = propagate(lp.A, lp.B, W)
    with offline.blas_threads_for(lp.A.shape[0]):
        return X @ lp.C.T + W @ lp.D.T


def _rel_diff(Y: np.ndarray, ref: np.ndarray) -> float:
    scale = np.maximum(np.max(np.abs(ref), axis=0), 1e-300)
    return float(np.max(np.max(np.abs(Y - ref), axis=0) / scale))


def _stable_system(nx: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    A = rng.normal(size=(nx, nx))
    A *= 0.95 / np.max(np.abs(np.linalg.eigvals(A)))
    return A, rng.normal(size=(nx, 2))


def _blas_table(
    sizes: tuple[int, ...], n: int, repeats: int, print_fn: Callable[..., None]
) -> dict[str, Any]:
    """propagate() on one BLAS thread vs every thread, random stable systems of ``sizes`` states."""
    ctl = offline.blas_controller()
    if ctl is None:
        print_fn("  BLAS threads: threadpoolctl not installed, nothing to compare")
        return {"available": False}
    threads = max((lib.num_threads for lib in ctl.select(user_api="blas").lib_controllers), default=1)
    rng = np.random.default_rng(0)
    W = rng.normal(size=(n, 2))
    rows: dict[str, Any] = {}
    for nx in sizes:
        A, B = _stable_system(nx, rng)
        one: list[float] = []
        many: list[float] = []
        for _ in range(max(stats.MIN_REPEATS, repeats)):  # interleaved, so load hits both alike
            for limit, acc in ((1, one), (threads, many)):
                with ctl.limit(limits=limit, user_api="blas"):
                    t0 = time.perf_counter()
                    offline.propagate_on_this_thread(A, B, W, None)
                    acc.append(time.perf_counter() - t0)
        c = stats.compare(one, many, "s", False, f"  {nx:4d} states, 1 BLAS thread", f"{threads} threads")
        rows[str(nx)] = c
        print_fn(stats.line(c))
    faster = [int(k) for k, c in rows.items() if c["ratio"] < 1.0]
    slower = [int(k) for k, c in rows.items() if c["ratio"] >= 1.0]
    return {
        "available": True,
        "threads_available": threads,
        "samples": n,
        "sizes": rows,
        "one_thread_faster_up_to_states": max(faster) if faster else 0,
        "threads_faster_from_states": min((s for s in slower if s > max(faster, default=0)), default=None),
        "setting_BLAS_ONE_THREAD_MAX_STATES": offline.BLAS_ONE_THREAD_MAX_STATES,
    }


def _end_to_end(repeats: int, quick: bool, print_fn: Callable[..., None]) -> dict[str, Any]:
    """``pcatmd simulate --record all`` (default output) in a fresh interpreter, vs the bare
    interpreter importing what any numpy/scipy CLI imports; with the design cache
    (:mod:`pcatmd_control.design.design_cache`) warm -- every run after the first for a specimen and
    code version -- and cold (an empty cache directory each time: the gains and the LQR designed
    in the run, as on first use or after any change to the specimen or the design code)."""
    import os
    import shutil
    import tempfile

    def run(args: list[str], cache: str | None = None) -> float:
        env = dict(os.environ)
        if cache is not None:
            env["PCATMD_CACHE_DIR"] = cache
        t0 = time.perf_counter()
        subprocess.run(
            [sys.executable, *args], check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
            env=env,
        )
        return time.perf_counter() - t0

    record = "el_centro" if quick else "all"  # quick: one record (a smoke check, not the figure)
    cmd = ["-m", "pcatmd_sim.cli", "simulate", "--record", record]
    # The imports any numpy/scipy command of this kind pays (simulate needs no scipy.signal).
    floor = ["-c", "import numpy, scipy.linalg"]
    ours: list[float] = []
    cold: list[float] = []
    base: list[float] = []
    tmp = Path(tempfile.mkdtemp(prefix="pcatmd_bench_cache_"))
    try:
        warm_dir = str(tmp / "warm")
        run(cmd, warm_dir)  # fills it: the runs below read the design from it
        for i in range(max(stats.MIN_REPEATS, repeats)):  # interleaved, so load hits all alike
            ours.append(run(cmd, warm_dir))
            cold.append(run(cmd, str(tmp / f"cold{i}")))
            base.append(run(floor))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    what = f"  pcatmd simulate --record {record}, end to end"
    floor_what = "python -c 'import numpy, scipy.linalg'"
    c = stats.compare(ours, base, "s", False, what + " (design cache warm)", floor_what)
    c["command"] = f"pcatmd simulate --record {record}"
    c_cold = stats.compare(cold, base, "s", False, what + " (design cache cold: designed in the run)",
                           floor_what)
    c_cold["command"] = f"PCATMD_CACHE_DIR=<empty> pcatmd simulate --record {record}"
    print_fn(stats.line(c))
    print_fn(stats.line(c_cold))
    return {"warm": c, "cold": c_cold}


def run_benchmark(print_fn: Callable[..., None] = print, quick: bool = False, repeats: int = 3) -> dict:
    """Time ours and the baselines; returns every figure (JSON-ready)."""
    from pcatmd_sim.plant.run_inputs import plain_lqr

    state = stats.machine_state()
    specimen = load_specimen(default_config_path())
    duration = 10.0 if quick else 60.0
    n = round(duration / specimen.dt)
    repeats = max(stats.MIN_REPEATS, repeats)
    xg = _record(n, specimen.dt)
    noise = accelerometer_noise(n, seed=0)
    K = plain_lqr(specimen)
    loops = closed_loops(specimen, PAPER_GAINS, K)
    W = np.column_stack([xg, noise])
    print_fn(
        f"offline simulator, {duration:.0f} s record at {1 / specimen.dt:.0f} Hz ({n} samples), "
        f"4 cases, {repeats} repeats; {stats.load_text(state)}"
    )

    def ours_full() -> None:  # model assembly (expm) + simulation + Response objects, as simulate does
        simulate_all(specimen, xg, PAPER_GAINS, K, noise)

    def each(fn: Callable[[LinearLoop], object]) -> Callable[[], None]:
        return lambda: [fn(lp) for lp in loops.values()]

    sides = {
        "ours_simulation": each(lambda lp: _ours(lp, W)),
        "numpy_loop": each(lambda lp: numpy_loop(lp, W)),
        "modal_lfilter": each(lambda lp: modal_lfilter(lp, W)),
        "dlsim": each(lambda lp: _dlsim(lp, W, specimen.dt)),
        "ours_full": ours_full,
    }
    times: dict[str, list[float]] = {k: [] for k in sides}
    for _ in range(repeats):  # interleaved, so load that drifts hits every side alike
        for k, fn in sides.items():
            times[k].append(stats.timed(fn)())
    diffs = {"numpy_loop": 0.0, "modal_lfilter": 0.0, "dlsim": 0.0}
    for lp in loops.values():
        Y = _ours(lp, W)
        diffs["numpy_loop"] = max(diffs["numpy_loop"], _rel_diff(numpy_loop(lp, W), Y))
        diffs["modal_lfilter"] = max(diffs["modal_lfilter"], _rel_diff(modal_lfilter(lp, W), Y))
        diffs["dlsim"] = max(diffs["dlsim"], _rel_diff(_dlsim(lp, W, specimen.dt), Y))
    cond = max(float(np.linalg.cond(np.linalg.eig(lp.A)[1])) for lp in loops.values())
    names = {
        "numpy_loop": "plain numpy loop",
        "modal_lfilter": "modal scipy.signal.lfilter (compiled)",
        "dlsim": "scipy.signal.dlsim",
    }
    out: dict[str, Any] = {
        "about": "wall time (s) of all four cases; ratio = ours / baseline (lower is better)",
        "machine_before": state,
        "repeats": repeats,
        "quick": quick,
        "samples": n,
        "duration_s": duration,
        "cases": list(CASES),
        "states": {c: int(lp.A.shape[0]) for c, lp in loops.items()},
        "simulation": {},
    }
    for k, title in names.items():
        c = stats.compare(
            times["ours_simulation"], times[k], "s", False, f"  ours (simulation) vs {title}", title
        )
        c["max_rel_output_diff"] = diffs[k]
        out["simulation"][k] = c
        print_fn(stats.line(c) + f"; outputs agree to {diffs[k]:.1e} of the peak")
    print_fn(f"  (modal form: eigenvector condition number up to {cond:.1e})")
    out["modal_eigenvector_condition"] = cond
    c = stats.compare(
        times["ours_full"],
        times["dlsim"],
        "s",
        False,
        "  ours incl. model assembly vs scipy.signal.dlsim",
        "scipy.signal.dlsim",
    )
    out["full_vs_dlsim"] = c
    print_fn(stats.line(c))
    print_fn("BLAS threads in propagate() (random stable systems, same samples):")
    out["blas_threads"] = _blas_table(
        (16, 64) if quick else (16, 32, 48, 64, 96, 128, 192, 256), n, repeats, print_fn
    )
    print_fn("end to end (fresh interpreter):")
    e2e = _end_to_end(repeats, quick, print_fn)
    out["simulate_record_all"], out["simulate_record_all_cold_cache"] = e2e["warm"], e2e["cold"]
    out["machine_after"] = stats.machine_state()
    print_fn(f"machine after: {stats.load_text(out['machine_after'])}")
    return out
