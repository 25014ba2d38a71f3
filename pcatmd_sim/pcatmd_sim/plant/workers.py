"""Offline campaigns on every core: a ``map`` over child interpreters, each on one BLAS thread.

Used by the campaigns that run one simulation per record and/or model (``pcatmd simulate`` over a
record suite, the ``--check-robustness`` Monte Carlo, ``pcatmd baselines`` over records × baseline
families and the steps of its equal-effort searches). Processes, not threads: the simulator is
numpy matrix products, and two BLAS thread pools (or one pool of two threads beside a second
process) fighting over two cores made one run 12x slower than one thread (measured on the
Monte Carlo). So every worker is a fresh ``python -c`` with ``OPENBLAS_NUM_THREADS=1`` (read when
a process loads numpy; no multiprocessing: its spawn mode re-runs the caller's ``__main__``, which
``python -m pcatmd_sim.cli`` does not guard). Arguments and results travel pickled over the
pipes (a :class:`ProcessPool` sends its shared object once and keeps its workers for several
maps); the workers ignore SIGINT, so Ctrl-C reaches the parent alone, which kills them and ends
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


class ProcessPool:
    """``workers`` child interpreters (module docstring) kept for several :meth:`map` calls over
    one ``shared`` object, pickled to each worker once: a search that runs one batch of
    simulations per step (the equal-effort weights of ``pcatmd baselines``) pays the workers'
    start and the records' transfer once, not per step. With ``workers`` <= 1 everything runs in
    this process, through the same job functions. ``with ProcessPool(...) as pool:`` ends the
    workers on leaving (killed and reaped on an exception or Ctrl-C)."""

    def __init__(self, workers: int, shared: Any = None) -> None:
        self.shared = shared
        self.procs: list[subprocess.Popen] = []
        self._feeders: list[threading.Thread] = []
        self._feed_failed: list[BaseException] = []
        if workers <= 1:
            return
        env = {**os.environ, **ONE_THREAD}
        code = "from pcatmd_sim.plant.workers import worker_main; worker_main()"
        try:
            payload = pickle.dumps(shared)
            for _ in range(workers):
                self.procs.append(subprocess.Popen([sys.executable, "-c", code], stdin=subprocess.PIPE,
                                                   stdout=subprocess.PIPE, env=env))
        except BaseException:
            self.close()
            raise
        # The shared object goes to each worker from a thread of its own: a worker reads it only
        # once its interpreter, numpy and scipy are up (about 0.5 s of CPU each, many times that
        # on a loaded machine), and the caller's own work (the H2 tunings of the baselines) runs
        # meanwhile; the first map waits for the sending to end.
        for p in self.procs:
            t = threading.Thread(target=self._feed, args=(p, payload), daemon=True)
            t.start()
            self._feeders.append(t)

    def _feed(self, p: subprocess.Popen, payload: bytes) -> None:
        try:
            assert p.stdin is not None
            p.stdin.write(payload)
            p.stdin.flush()
        except Exception as err:  # a worker that died before reading: reported by the first map
            self._feed_failed.append(err)

    @property
    def workers(self) -> int:
        """Processes the jobs run on (1: this one)."""
        return max(1, len(self.procs))

    def __enter__(self) -> ProcessPool:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """End the workers: killed (an idle worker holds nothing worth a clean exit) and reaped."""
        procs, self.procs = self.procs, []
        for p in procs:
            if p.poll() is None:
                p.kill()
            p.wait()
        for t in self._feeders:  # a write to a killed worker ends with a broken pipe
            t.join(5.0)
        self._feeders = []
        for p in procs:
            try:
                if p.stdin is not None:
                    p.stdin.close()
            except OSError:
                pass

    def map(self, func: Callable[[Any, Any], Any], args: Sequence[Any],
            on_result: Callable[[int], None] | None = None) -> list[Any]:
        """``[func(shared, a) for a in args]``, in the order of ``args``; ``func`` must be
        importable (a module-level function). ``on_result(k)`` is called as each of the ``k``
        results so far arrives (a progress bar). A job's exception is raised here once every
        result of the call is in (the workers stay usable); the first in job order, as one
        process would raise it."""
        args = list(args)
        if not self.procs:
            out = []
            for a in args:
                out.append(func(self.shared, a))
                if on_result:
                    on_result(len(out))
            return out
        try:
            results, failed = self._map(func, args, on_result)
        except BaseException:
            # A worker that died, or Ctrl-C: the pipes are out of step; no worker is left behind.
            self.close()
            raise
        if failed:
            raise failed[min(failed)]
        return results

    def _map(self, func: Callable[[Any, Any], Any], args: list[Any],
             on_result: Callable[[int], None] | None) -> tuple[list[Any], dict[int, BaseException]]:
        """(results, each failed job's exception by index) of one :meth:`map` on the workers."""
        for t in self._feeders:
            while t.is_alive():
                t.join(0.2)  # short waits, so that Ctrl-C is taken at once
        self._feeders = []
        if self._feed_failed:
            raise PcatmdError(f"a simulation worker ended before its first job ({self._feed_failed[0]})")
        # Job k goes to worker k % workers; each worker returns its results one by one, in order.
        shares = [list(range(k, len(args), len(self.procs))) for k in range(len(self.procs))]
        results: list[Any] = [None] * len(args)
        failed: dict[int, BaseException] = {}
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
                    arrivals.put((w, i, None, None))
                    return
                arrivals.put((w, i, ok, value))

        for w, p in enumerate(self.procs):
            threading.Thread(target=drain, args=(w, p), daemon=True).start()
        for p, share in zip(self.procs, shares, strict=True):
            assert p.stdin is not None
            p.stdin.write(pickle.dumps((func, [args[i] for i in share])))
            p.stdin.flush()
        for done in range(1, len(args) + 1):
            w, i, ok, value = _get(arrivals)
            if ok is None:
                self.procs[w].wait()
                raise PcatmdError(f"a simulation worker ended early (exit code {self.procs[w].returncode})")
            if ok:
                results[i] = value
            else:
                failed[i] = value
            if on_result:
                on_result(done)
        return results, failed


def _apply(func: Callable[[Any], Any], a: Any) -> Any:
    """A job of :func:`process_map`: its function is the pool's shared object."""
    return func(a)


def process_map(func: Callable[[Any], Any], args: Sequence[Any], workers: int,
                on_result: Callable[[int], None] | None = None) -> list[Any]:
    """``[func(a) for a in args]`` over ``workers`` child interpreters (a :class:`ProcessPool` for
    one call), in the order of ``args``. ``func`` must be importable (a module-level function).
    ``on_result(k)`` is called as each of the ``k`` results so far arrives (a progress bar)."""
    args = list(args)
    n = min(workers, len(args)) if len(args) > 1 else 1
    with ProcessPool(n, shared=func) as pool:
        return pool.map(_apply, args, on_result)


def _get(q: queue.Queue) -> Any:
    """``q.get()`` in short waits, so that Ctrl-C (KeyboardInterrupt) is taken at once."""
    while True:
        try:
            return q.get(timeout=0.2)
        except queue.Empty:
            continue


def _portable(err: Exception) -> BaseException:
    """``err`` if it survives pickling (the parent raises it as one process would), else a
    :class:`PcatmdError` with its one line."""
    try:
        pickle.loads(pickle.dumps(err))
        return err
    except Exception:
        return PcatmdError(f"a simulation worker failed: {type(err).__name__}: {err}")


def worker_main() -> None:
    """Child side of :class:`ProcessPool`: read the shared object from stdin, then each
    (func, args) batch until EOF, writing each result (or its exception) to stdout as it is done.
    What a job prints goes to stderr: stdout carries the results."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C and ends us
    out = os.fdopen(os.dup(1), "wb")
    os.dup2(2, 1)
    inp = sys.stdin.buffer
    shared = pickle.load(inp)
    while True:
        try:
            func, share = pickle.load(inp)
        except EOFError:
            return
        for a in share:
            try:
                item: tuple[bool, Any] = (True, func(shared, a))
            except Exception as err:
                item = (False, _portable(err))
            pickle.dump(item, out)
            out.flush()
