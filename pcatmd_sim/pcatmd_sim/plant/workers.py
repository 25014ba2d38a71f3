"""Offline campaigns on every core: a ``map`` over child interpreters, each on one BLAS thread.

Used by the campaigns that run one simulation per record and/or model (``pcatmd simulate`` over a
record suite, the ``--check-robustness`` Monte Carlo). Processes, not threads: the simulator is
numpy matrix products, and two BLAS thread pools (or one pool of two threads beside a second
process) fighting over two cores made one run 12x slower than one thread (measured on the
Monte Carlo). So every worker is a fresh ``python -c`` with ``OPENBLAS_NUM_THREADS=1`` (read when
a process loads numpy; no multiprocessing: its spawn mode re-runs the caller's ``__main__``, which
``python -m pcatmd_sim.cli`` does not guard). Arguments and results travel pickled over the
pipes; the workers ignore SIGINT, so Ctrl-C reaches the parent alone, which kills them and ends
with its one line. Pure (no rclpy).
"""

from __future__ import annotations

import os
import pickle
import queue
import signal
import subprocess
import sys
import threading
from collections.abc import Callable, Sequence
from typing import Any

from pcatmd_control.errors import PcatmdError

#: A worker's environment: one BLAS thread from the start, and ``PCATMD_BLAS_THREADS=1`` so that
#: :func:`pcatmd_sim.plant.offline.blas_threads_for` keeps it there for a large building too (two
#: workers of two threads each on two cores ran a campaign 0.66x as fast as one process, measured).
ONE_THREAD = {k: "1" for k in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS",
                                "PCATMD_BLAS_THREADS")}
#: Estimated seconds of one-process work below which a campaign stays in this process (a worker
#: costs about half a second of interpreter and numpy start).
MIN_PARALLEL_WORK_S = 2.0
#: Samples × states² that one process propagates per second, roughly (the offline simulator on a
#: quiet core): used only to decide whether a campaign is worth a second process.
SAMPLE_STATES2_PER_S = 2.0e8


def default_workers(n_jobs: int, est_work_s: float = float("inf")) -> int:
    """Processes for ``n_jobs`` independent jobs of ``est_work_s`` seconds in all on one core:
    every CPU (at most the jobs), or 1 when the work is too short to pay for a process
    (:data:`MIN_PARALLEL_WORK_S`) or ``PCATMD_WORKERS`` says so (an integer >= 1)."""
    env = os.environ.get("PCATMD_WORKERS", "").strip()
    if env:
        if not env.isdigit() or int(env) < 1:
            raise PcatmdError(f"PCATMD_WORKERS: expected an integer >= 1, got {env!r}")
        return max(1, min(int(env), n_jobs))
    if est_work_s < MIN_PARALLEL_WORK_S:
        return 1
    return max(1, min(os.cpu_count() or 1, n_jobs))


def simulation_work_s(n_samples: int, n_states: int, n_runs: int) -> float:
    """Rough one-core seconds of ``n_runs`` simulations of ``n_samples`` samples of ``n_states``
    states (for :func:`default_workers`)."""
    return n_runs * n_samples * n_states**2 / SAMPLE_STATES2_PER_S


def process_map(func: Callable[[Any], Any], args: Sequence[Any], workers: int,
                on_result: Callable[[int], None] | None = None) -> list[Any]:
    """``[func(a) for a in args]`` over ``workers`` child interpreters (module docstring), in the
    order of ``args``. ``func`` must be importable (a module-level function). ``on_result(k)``
    is called as each of the ``k`` results so far arrives (a progress bar)."""
    args = list(args)
    if workers <= 1 or len(args) <= 1:
        out = []
        for a in args:
            out.append(func(a))
            if on_result:
                on_result(len(out))
        return out
    workers = min(workers, len(args))
    env = {**os.environ, **ONE_THREAD}
    code = "from pcatmd_sim.plant.workers import worker_main; worker_main()"
    # Job k goes to worker k % workers; each worker returns its results one by one, in order.
    shares = [list(range(k, len(args), workers)) for k in range(workers)]
    procs = [subprocess.Popen([sys.executable, "-c", code], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                              env=env) for _ in shares]
    results: list[Any] = [None] * len(args)
    # One reader thread per worker drains its pipe as results come (a worker blocked on a full
    # pipe would otherwise idle while the parent waits on another); the parent takes them in
    # arrival order from the queue.
    arrivals: queue.Queue = queue.Queue()

    def drain(w: int, p: subprocess.Popen) -> None:
        assert p.stdout is not None
        for i in shares[w]:
            try:
                ok, value = pickle.load(p.stdout)
            except Exception:
                arrivals.put((w, i, False, None))
                return
            arrivals.put((w, i, ok, value))

    try:
        for p, share in zip(procs, shares, strict=True):
            assert p.stdin is not None
            p.stdin.write(pickle.dumps((func, [args[i] for i in share])))
            p.stdin.close()
        for w, p in enumerate(procs):
            threading.Thread(target=drain, args=(w, p), daemon=True).start()
        for done in range(1, len(args) + 1):
            w, i, ok, value = _get(arrivals)
            if not ok:
                if value is None:
                    procs[w].wait()
                    raise PcatmdError(f"a simulation worker ended early (exit code {procs[w].returncode})")
                raise PcatmdError(f"a simulation worker failed: {value}")
            results[i] = value
            if on_result:
                on_result(done)
        for p in procs:
            p.wait()
        return results
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait()


def _get(q: queue.Queue) -> Any:
    """``q.get()`` in short waits, so that Ctrl-C (KeyboardInterrupt) is taken at once."""
    while True:
        try:
            return q.get(timeout=0.2)
        except queue.Empty:
            continue


def worker_main() -> None:
    """Child side of :func:`process_map`: read (func, args) from stdin, write each result (or the
    error's one line) to stdout as it is done."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C and ends us
    func, share = pickle.loads(sys.stdin.buffer.read())
    out = sys.stdout.buffer
    for a in share:
        try:
            item = (True, func(a))
        except Exception as err:
            item = (False, f"{type(err).__name__}: {err}")
        pickle.dump(item, out)
        out.flush()
