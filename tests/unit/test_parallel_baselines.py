"""``pcatmd baselines`` on both cores: records × baseline families in worker processes give the
numbers of one process, in record order, with one progress event per record and no worker left."""

from __future__ import annotations

import io
import os

import numpy as np
import pytest
from helpers.procs import descendants
from pcatmd_control.config.specimen import load_specimen
from pcatmd_control.errors import PcatmdError

#: Relative difference allowed between one process and two: the same jobs through the same code on
#: one BLAS thread each, so equal to rounding at most.
SAME = 1e-12


@pytest.fixture(scope="module")
def suite(repo_root):
    from pcatmd_sim.ground_motions import PAPER_CASES
    from pcatmd_sim.plant.run_inputs import load_input

    specimen = load_specimen(repo_root / "config" / "sadek_10storey.yaml")
    # Five records (an odd count: the two workers' shares differ), cut short to keep the test cheap.
    records = [(c.key, np.asarray(load_input(specimen, c.key, c.pga_gal).accel, dtype=float)[:800])
               for c in PAPER_CASES[:5]]
    return specimen, records


def _comparison(specimen, records, workers: int, progress: io.StringIO
                ) -> tuple[list[dict], tuple, list[int], str]:
    """(passive rows, the LQR's equal-peak search result, the worker PIDs seen while it ran, the
    error message of a run of an unknown case)."""
    from pcatmd_control.design.progress import reporting
    from pcatmd_sim.plant.active_baselines import equal_effort, lqr_family, peak_motor_force
    from pcatmd_sim.plant.passive_baselines import RecordRuns, passive_baselines

    with RecordRuns(specimen, records, workers) as runs:
        assert runs.workers == workers
        pids = descendants(os.getpid())
        with reporting("pcatmd baselines", progress, first_after_s=0.0, every_s=0.0):
            rows = passive_baselines(specimen, runs)
        with pytest.raises(PcatmdError) as err:
            runs.run("no_such_case")
        # Still in step after the failure.
        target = 0.5 * peak_motor_force(runs.run("passive"))
        K, q, reached, figs = equal_effort(lambda K: runs.run("lqr", lqr_gain=K), lqr_family(specimen),
                                           peak_motor_force, target)
        search = (K, q, reached, runs.rows(figs))
    return rows, search, pids, str(err.value)


def test_baseline_rows_and_an_equal_effort_search_on_two_processes_equal_one_process(suite):
    from pcatmd_sim.plant.passive_baselines import VARIANTS

    specimen, records = suite
    one_rows, one_search, _, one_err = _comparison(specimen, records, 1, io.StringIO())
    progress = io.StringIO()
    two_rows, two_search, pids, two_err = _comparison(specimen, records, 2, progress)
    assert len(pids) >= 2  # the two workers ran beside this process ...
    assert not set(pids) & set(descendants(os.getpid()))  # ... and are gone with the block
    names = [n for n, _ in records]
    assert [r["variant"] for r in two_rows] == [r["variant"] for r in one_rows]
    for a, b in zip(one_rows, two_rows, strict=True):
        assert list(b["records"]) == names  # record order
        for n in names:
            assert b["records"][n] == pytest.approx(a["records"][n], rel=SAME, abs=0.0)
    # The records differ (else the order would not be tested).
    assert len({round(one_rows[0]["records"][n]["roof_rl2_pct"], 6) for n in names}) == len(names)
    K1, q1, e1, per1 = one_search
    K2, q2, e2, per2 = two_search
    assert q2 == q1 and e2 == pytest.approx(e1, rel=SAME) and np.array_equal(K2, K1)
    for n in names:
        assert per2[n] == pytest.approx(per1[n], rel=SAME, abs=0.0)
    # A failed record raises its own error, as one process raises it.
    assert two_err == one_err and "case: expected one of" in one_err
    # One progress event per record of each passive row, as each result arrives.
    lines = progress.getvalue().splitlines()
    for r in two_rows:
        mine = [ln for ln in lines if ln.startswith(f"pcatmd baselines: {VARIANTS[r['variant']]}: record ")]
        assert len(mine) == len(records)
        assert mine[-1].startswith(f"pcatmd baselines: {VARIANTS[r['variant']]}: record {len(records)} ")


def test_a_failed_job_raises_its_own_error_and_the_pool_serves_the_next_map():
    import operator

    from pcatmd_sim.plant.workers import ProcessPool

    with ProcessPool(2, shared=12) as pool:
        assert pool.workers == 2
        with pytest.raises(ZeroDivisionError):  # the job's own exception, not a wrapper
            pool.map(operator.truediv, [1, 0, 2, 0, 3])
        assert pool.map(operator.floordiv, [1, 2, 3, 4, 5]) == [12, 6, 4, 3, 2]  # in order, in step
        procs = list(pool.procs)
    assert all(p.poll() is not None for p in procs)  # ended and reaped with the block
