"""The offline simulator (pcatmd_sim.plant.offline) against the sampled-data contract and physics."""

from __future__ import annotations

import math
import os

import numpy as np
import pytest
from pcatmd_control.errors import PcatmdError
from pcatmd_control.model.complete_model import PAPER_GAINS, PhaseGains
from pcatmd_sim.plant.offline import CASES, closed_loop, propagate, simulate, simulate_all, simulate_stepwise
from pcatmd_sim.plant.sensor_noise import accelerometer_noise
from scipy import signal
from scipy.linalg import solve_discrete_are

FIELDS = ("roof_abs_accel", "floor_disp", "floor_vel", "floor_abs_accel", "drift", "stroke",
          "rel_velocity", "force")


def _ground(n: int = 3000, seed: int = 7) -> np.ndarray:
    """Band-limited random ground acceleration (m/s², ~1 m/s² peak) sampled at 200 Hz."""
    rng = np.random.default_rng(seed)
    b, a = signal.butter(2, [0.5, 12.0], btype="band", fs=200.0)
    x = signal.lfilter(b, a, rng.normal(0.0, 1.0, n))
    return x / np.max(np.abs(x))


def _lqr_gain(specimen) -> np.ndarray:
    """A plain discrete LQR on the structure (stand-in for pcatmd_control.design.lqr in these tests)."""
    d = specimen.structure_model().discrete
    Q = np.eye(d.Ad.shape[0])
    R = np.array([[1e-4]])
    P = solve_discrete_are(d.Ad, d.Bd, Q, R)
    return np.linalg.solve(R + d.Bd.T @ P @ d.Bd, d.Bd.T @ P @ d.Ad)


def _rel_err(a: np.ndarray, b: np.ndarray) -> float:
    scale = max(float(np.max(np.abs(b))), 1e-300)
    return float(np.max(np.abs(a - b))) / scale


def test_fast_simulator_equals_stepwise_state_update_to_1e12(specimen) -> None:
    xg = _ground()
    noise = accelerometer_noise(xg.size, seed=3)
    K = _lqr_gain(specimen)
    for case in CASES:
        fast = simulate(specimen, xg, case, PAPER_GAINS, K, noise)
        slow = simulate_stepwise(specimen, xg, case, PAPER_GAINS, K, noise)
        for name in FIELDS:
            if np.any(getattr(slow, name)):
                assert _rel_err(getattr(fast, name), getattr(slow, name)) < 1e-12, (case, name)
        if case == "pca_atmd":
            for name in ("measured_accel", "filtered_accel"):
                assert _rel_err(getattr(fast, name), getattr(slow, name)) < 1e-12, name


def test_pca_loop_is_complete_model_sampled_closed_loop(specimen) -> None:
    # Same state order [z_s; z_f; u[k-1]]: the simulator runs exactly the foundation's loop.
    loop = closed_loop(specimen, "pca_atmd", PAPER_GAINS)
    ref = specimen.complete_model().sampled_closed_loop(PAPER_GAINS)
    np.testing.assert_allclose(loop.A, ref, rtol=0, atol=1e-12 * np.max(np.abs(ref)))


def test_measured_sample_sees_the_held_force_plus_noise(specimen) -> None:
    # The ATMD is on the roof: a[k] - noise[k] is the true roof acceleration C_sa z + D_sa u[k-1].
    xg = _ground(1500)
    noise = accelerometer_noise(xg.size, seed=11)
    r = simulate(specimen, xg, "pca_atmd", PAPER_GAINS, noise=noise)
    np.testing.assert_allclose(r.measured_accel[:, 0] - noise, r.roof_abs_accel, atol=1e-12)
    # and u[k] follows Eq. 12 from this sample's v_rel and y_f.
    np.testing.assert_allclose(
        r.force, PAPER_GAINS.Ga * (r.rel_velocity + PAPER_GAINS.ga * r.filtered_accel), atol=1e-9
    )


def test_seeded_noise_run_repeats_bit_for_bit(specimen) -> None:
    xg = _ground(2000)
    a = simulate(specimen, xg, "pca_atmd", PAPER_GAINS, noise=accelerometer_noise(xg.size, seed=5))
    b = simulate(specimen, xg, "pca_atmd", PAPER_GAINS, noise=accelerometer_noise(xg.size, seed=5))
    c = simulate(specimen, xg, "pca_atmd", PAPER_GAINS, noise=accelerometer_noise(xg.size, seed=6))
    assert np.array_equal(a.roof_abs_accel, b.roof_abs_accel)
    assert np.array_equal(a.force, b.force)
    assert not np.array_equal(a.force, c.force)


def test_pca_with_zero_gains_equals_passive(specimen) -> None:
    xg = _ground(2000)
    zero = simulate(specimen, xg, "pca_atmd", PhaseGains(0.0, 0.0), noise=accelerometer_noise(xg.size))
    passive = simulate(specimen, xg, "passive")
    for name in FIELDS:
        if np.any(getattr(passive, name)):
            assert _rel_err(getattr(zero, name), getattr(passive, name)) < 1e-12, name
    assert np.all(zero.force == 0)


def test_uncontrolled_equals_direct_expm_integration_of_locked_frame(specimen) -> None:
    # Built here from scratch, bottom-up, with md added to the roof; integrated by lsim (ZOH).
    b = specimen.system.building
    m = np.array(b.floor_masses)
    m[-1] += specimen.atmd.slider_mass
    k = np.array(b.storey_stiffnesses)
    n = m.size
    K = np.zeros((n, n))
    for i in range(n):
        K[i, i] += k[i]
        if i + 1 < n:
            K[i, i] += k[i + 1]
            K[i, i + 1] = K[i + 1, i] = -k[i + 1]
    M = np.diag(m)
    w2, phi = np.linalg.eig(np.linalg.solve(M, K))
    order = np.argsort(w2)
    w, phi = np.sqrt(w2[order]), phi[:, order]
    phi = phi / np.sqrt(np.diag(phi.T @ M @ phi))
    C = M @ phi @ np.diag(2 * 0.003 * w) @ phi.T @ M
    Minv = np.linalg.inv(M)
    A = np.block([[np.zeros((n, n)), np.eye(n)], [-Minv @ K, -Minv @ C]])
    E = np.concatenate([np.zeros(n), -np.ones(n)])[:, None]
    Cout = A[n:]  # absolute acceleration = relative + ẍg, the ẍg terms cancel
    xg = _ground(2500)
    t = np.arange(xg.size) * specimen.dt
    _, y, _ = signal.lsim((A, E, Cout, np.zeros((n, 1))), xg, t, interp=False)
    r = simulate(specimen, xg, "uncontrolled")
    assert _rel_err(r.floor_abs_accel, y) < 1e-9
    assert np.all(r.stroke == 0) and np.all(r.force == 0)


def test_pca_reduces_el_centro_rms_roof_acceleration(specimen) -> None:
    from pcatmd_sim.ground_motions import load_record

    rec = load_record("el_centro", pga_gal=65.0, dt=specimen.dt)
    res = simulate_all(specimen, rec, PAPER_GAINS, None, accelerometer_noise(rec.accel.size, seed=0))
    rms = {c: float(np.sqrt(np.mean(r.roof_abs_accel**2))) for c, r in res.items()}
    assert rms["pca_atmd"] < 0.6 * rms["uncontrolled"]
    assert rms["pca_atmd"] < rms["passive"] < rms["uncontrolled"]


def test_force_limit_saturates_through_the_stepwise_path(specimen) -> None:
    xg = 3.0 * _ground(2000)
    free = simulate(specimen, xg, "pca_atmd", PAPER_GAINS)
    limit = 0.3 * float(np.max(np.abs(free.force)))
    r = simulate(specimen, xg, "pca_atmd", PAPER_GAINS, force_limit=limit)
    assert np.max(np.abs(r.force)) <= limit
    assert r.saturated_samples[0] > 0
    # A limit never reached leaves the linear result untouched.
    loose = simulate(specimen, xg, "pca_atmd", PAPER_GAINS, force_limit=10 * limit / 0.3)
    assert loose.saturated_samples == (0,) and np.array_equal(loose.force, free.force)


def test_propagate_equals_plain_recurrence_for_ragged_length() -> None:
    rng = np.random.default_rng(0)
    A = rng.normal(size=(5, 5))
    A *= 0.97 / np.max(np.abs(np.linalg.eigvals(A)))
    B = rng.normal(size=(5, 2))
    W = rng.normal(size=(1003, 2))
    x = np.zeros(5)
    ref = np.empty((1003, 5))
    for k in range(1003):
        ref[k] = x
        x = A @ x + B @ W[k]
    for block in (None, 1, 7, 64):
        assert _rel_err(propagate(A, B, W, block), ref) < 1e-12


def test_bad_inputs_are_refused_with_one_line(specimen) -> None:
    xg = _ground(100)
    bad = xg.copy()
    bad[5] = np.nan
    with pytest.raises(PcatmdError, match="ground_accel"):
        simulate(specimen, bad, "passive")
    with pytest.raises(PcatmdError, match="noise"):
        simulate(specimen, xg, "pca_atmd", PAPER_GAINS, noise=np.zeros(10))
    with pytest.raises(PcatmdError, match="case"):
        simulate(specimen, xg, "semi_active")
    with pytest.raises(PcatmdError, match="lqr_gain"):
        simulate(specimen, xg, "lqr")
    with pytest.raises(PcatmdError, match="gains"):
        simulate(specimen, xg, "pca_atmd")

    class Rec:
        accel = xg
        dt = 0.01

    with pytest.raises(PcatmdError, match="dt"):
        simulate(specimen, Rec(), "passive")


def _blas_threads() -> int:
    from threadpoolctl import ThreadpoolController

    libs = ThreadpoolController().select(user_api="blas").lib_controllers
    return max(lib.num_threads for lib in libs)


def test_blas_threads_follow_the_system_size() -> None:
    # Small loops run on one BLAS thread, large ones on every CPU (even if the process started on
    # one, as `pcatmd simulate` does); the setting is restored afterwards.
    pytest.importorskip("threadpoolctl")
    from pcatmd_sim.plant.offline import BLAS_ONE_THREAD_MAX_STATES, blas_threads_for

    before = _blas_threads()
    with blas_threads_for(16):
        assert _blas_threads() == 1
    assert _blas_threads() == before
    with blas_threads_for(BLAS_ONE_THREAD_MAX_STATES + 1), blas_threads_for(16):
        assert _blas_threads() == 1
    with blas_threads_for(16), blas_threads_for(BLAS_ONE_THREAD_MAX_STATES + 1):
        assert _blas_threads() == max(1, os.cpu_count() or 1)
    assert _blas_threads() == before


def test_simulate_command_starts_blas_on_one_thread() -> None:
    # `pcatmd simulate` sets OPENBLAS_NUM_THREADS=1 before numpy loads (a second thread only spins
    # on the specimen's 16-state matrices); other commands and a caller's own setting are left alone.
    import subprocess
    import sys

    code = (
        "import os, sys; from pcatmd_sim.cli import main; "
        "rc = main(sys.argv[1:]); print('OPENBLAS', os.environ.get('OPENBLAS_NUM_THREADS'))"
    )
    env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_NUM_THREADS"}
    run = subprocess.run(
        [sys.executable, "-c", code, "simulate", "--record", "el_centro", "--no-noise"],
        capture_output=True, text=True, env=env, check=True,
    )
    assert "OPENBLAS 1" in run.stdout
    run = subprocess.run(
        [sys.executable, "-c", code, "simulate", "--record", "el_centro", "--no-noise"],
        capture_output=True, text=True, env={**env, "OPENBLAS_NUM_THREADS": "2"}, check=True,
    )
    assert "OPENBLAS 2" in run.stdout
    run = subprocess.run(
        [sys.executable, "-c", code, "records"], capture_output=True, text=True, env=env, check=True
    )
    assert "OPENBLAS None" in run.stdout


#: Peak and RMS of floor_abs_accel (m/s²), floor_disp (m), stroke (m), rel_velocity (m/s) and
#: force (N) of the one-ATMD per-sample loop (simulate_stepwise) on the paper specimen, the first
#: 5 s of El Centro at 65 gal, noise seed 4 (σ 0.0333 m/s²), PAPER_GAINS and K = linspace(-2, 3),
#: with the count of force-limited samples (20 N: the limit is reached in 206 samples). The values
#: are the one-ATMD loop's from before it became multi_offline's loop with m = 1. BLAS kernels
#: (OPENBLAS_CORETYPE, thread count) change the last bits of such a run by about 1e-13 relative,
#: so they are compared to STEPWISE_RTOL; a change of the loop moves them by far more.
STEPWISE_PEAK_RMS = {  # (case, limit N): (saturated, peak/RMS pairs in field order)
    ("uncontrolled", math.inf): (0, (
        2.792538871450e+00, 7.012409412969e-01, 1.866798495239e-02, 4.945768613121e-03,
        0.000000000000e+00, 0.000000000000e+00, 0.000000000000e+00, 0.000000000000e+00,
        0.000000000000e+00, 0.000000000000e+00,
    )),
    ("uncontrolled", 20.0): (0, (
        2.792538871450e+00, 7.012409412969e-01, 1.866798495239e-02, 4.945768613121e-03,
        0.000000000000e+00, 0.000000000000e+00, 0.000000000000e+00, 0.000000000000e+00,
        0.000000000000e+00, 0.000000000000e+00,
    )),
    ("passive", math.inf): (0, (
        2.751022445778e+00, 6.836172405324e-01, 1.812380707838e-02, 4.569561272610e-03,
        9.724369230274e-03, 3.687392589578e-03, 8.061366751942e-02, 3.182197261939e-02,
        0.000000000000e+00, 0.000000000000e+00,
    )),
    ("passive", 20.0): (0, (
        2.751022445778e+00, 6.836172405324e-01, 1.812380707838e-02, 4.569561272610e-03,
        9.724369230274e-03, 3.687392589578e-03, 8.061366751942e-02, 3.182197261939e-02,
        0.000000000000e+00, 0.000000000000e+00,
    )),
    ("pca_atmd", math.inf): (0, (
        2.536437418937e+00, 5.449792120704e-01, 1.487565200343e-02, 3.885286376373e-03,
        1.157557879435e-01, 3.895152603581e-02, 1.178108887088e+00, 3.449023512049e-01,
        4.006535468311e+01, 1.174430559049e+01,
    )),
    ("pca_atmd", 20.0): (206, (
        2.527719307243e+00, 5.644836851114e-01, 1.488181534662e-02, 3.905484650101e-03,
        9.712201056566e-02, 3.782143869951e-02, 9.728808664256e-01, 3.320162547714e-01,
        2.000000000000e+01, 1.101656240829e+01,
    )),
    ("lqr", math.inf): (0, (
        2.753920550140e+00, 6.850166134136e-01, 1.808543699595e-02, 4.565330874035e-03,
        1.019072182887e-02, 3.971278693058e-03, 8.793460232621e-02, 3.414416674224e-02,
        6.959984271666e-01, 2.789486445636e-01,
    )),
    ("lqr", 20.0): (0, (
        2.753920550140e+00, 6.850166134136e-01, 1.808543699595e-02, 4.565330874035e-03,
        1.019072182887e-02, 3.971278693058e-03, 8.793460232621e-02, 3.414416674224e-02,
        6.959984271666e-01, 2.789486445636e-01,
    )),
}
STEPWISE_RTOL = 1e-9


def test_one_atmd_stepwise_loop_keeps_its_numbers_and_saturation_count() -> None:
    from pcatmd_control.config.specimen import default_config_path, load_specimen
    from pcatmd_sim.plant.run_inputs import load_input

    sp = load_specimen(default_config_path())
    xg = load_input(sp, "el_centro", 65.0).accel[:1000]
    noise = accelerometer_noise(xg.size, 0.0333, 4)
    K = np.linspace(-2.0, 3.0, sp.structure_model().n_states)
    for (case, limit), (saturated, want) in STEPWISE_PEAK_RMS.items():
        r = simulate_stepwise(sp, xg, case, PAPER_GAINS, K, noise, limit)
        got = [v for a in (np.asarray(getattr(r, name)) for name in
                         ("floor_abs_accel", "floor_disp", "stroke", "rel_velocity", "force"))
               for v in (float(np.max(np.abs(a))), float(np.sqrt(np.mean(a**2))))]
        np.testing.assert_allclose(got, want, rtol=STEPWISE_RTOL, atol=0, err_msg=f"{case} {limit}")
        assert r.saturated_samples == (saturated,), (case, limit)


def test_output_rows_name_the_blocks_of_every_loops_output_matrix(specimen):
    """OutputRows: three blocks of N floor rows, then five of m ATMD rows, in the layout every
    loop's C and D are built in (the pca_atmd loop's stroke row is the structure's stroke row)."""
    from pcatmd_sim.plant.offline import OutputRows

    rows = OutputRows(3, 2)
    assert [rows.disp, rows.vel, rows.acc] == [slice(0, 3), slice(3, 6), slice(6, 9)]
    assert [rows.stroke, rows.rel_velocity, rows.force, rows.measured, rows.filtered] == [
        slice(9, 11), slice(11, 13), slice(13, 15), slice(15, 17), slice(17, 19)]
    assert rows.size == 19 and rows.acc_row(3) == 8 and rows.force_row(1) == 14
    sm = specimen.structure_model()
    one = OutputRows(3, 1)
    for case in ("uncontrolled", "pca_atmd"):
        loop = closed_loop(specimen, case, (PAPER_GAINS,))
        assert loop.C.shape[0] == one.size
    loop = closed_loop(specimen, "pca_atmd", (PAPER_GAINS,))
    ns = sm.n_states
    assert np.array_equal(loop.C[one.stroke_row(0), :ns], sm.stroke_row(0))
    assert np.array_equal(loop.C[one.disp.start + 2, :ns], sm.displacement_row(3))
    assert np.any(loop.D[one.measured_row(0)] != 0) and np.all(loop.D[one.stroke] == 0)
