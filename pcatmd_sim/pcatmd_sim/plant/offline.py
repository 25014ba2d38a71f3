"""Offline time-history simulator of the complete discrete model (building + ATMD + filter).

Four cases, all on the ZOH-discretised model of Eq. 4 at the specimen's Δt:

``uncontrolled``
    The slider locked to its floor (``BuildingWithAtmds.with_atmds_locked``): the bare frame of
    :func:`pcatmd_control.state_space.bare_frame_model` with md added to the roof; no ATMD state.
``passive``
    A TMD: the motor's virtual spring kd and damper cd only, ``u = 0``.
``pca_atmd``
    Eq. 12 with the IIR filter in the loop, optional seeded accelerometer noise and an optional
    force limit (saturation).
``lqr``
    Full-state feedback ``u[k] = -K z_s[k]`` (no filter, no noise).

Sampled-data contract (docs/topics.md, :meth:`CompleteModel.sampled_closed_loop`) -- the ROS graph
is checked against this to 1e-9, so it is kept exact. With ``u[-1] = 0``, the filter at rest and
``z_s[0] = 0``, at every sample k::

    a[k]     = C_sa z_s[k] + D_sa u[k-1] + noise[k]   # accelerometer: sees the HELD force u[k-1]
    y_f[k]   = filter step on a[k]                    # IirFilter DF2T; registers = CompleteModel z_f
    v_rel[k] = relative_velocity_row · z_s[k]
    u[k]     = PhaseControlLaw.force(v_rel[k], y_f[k])  # Ga·(v_rel + ga·y_f), Eq. 12, clipped
    z_s[k+1] = Ad z_s[k] + Bd u[k] + Ed ẍg[k]         # u[k] held over [t_k, t_k+1) (ZOH)

The reported "true" absolute acceleration of a floor at ``t_k`` is ``C_sa z_s[k] + D_sa u[k-1]``
(the accelerometer's value without noise: the left limit at ``t_k``, when u[k-1] still acts). The
same definition is used for every case, so RL1/RL2 compare like with like.

Speed: every case without saturation is linear in ``x = [z_s; z_f; u[k-1]]`` driven by
``w = [ẍg; noise]``, so :func:`propagate` runs it block-wise (matrix powers inside blocks of L
samples, one small recurrence across blocks) instead of a Python loop per sample. The plain
per-sample loop :func:`simulate_stepwise` (IirFilter.step + PhaseControlLaw.force, exactly what
the nodes do) is the reference the tests hold the fast path to, and the path a saturated run takes.
The products inside :func:`propagate` are small for the specimen (16 states), and OpenBLAS's
threads cost more than they save there: up to :data:`BLAS_ONE_THREAD_MAX_STATES` states the
propagation runs on one BLAS thread (threadpoolctl, when installed); larger buildings keep every
thread (``pcatmd benchmark offline`` measures the crossover). The closed loops depend only on the
specimen, the gains and K, not on the record: :func:`closed_loops` builds the structure model once
for all cases, and :func:`simulate_all` keeps the last set, so a run over many records builds them
once.

Units: m, m/s, m/s², N, s.
"""

from __future__ import annotations

import contextlib
import math
import os
from collections.abc import Iterator
from dataclasses import dataclass, replace

import numpy as np
from pcatmd_control.blas import blas_controller
from pcatmd_control.complete_model import PhaseGains
from pcatmd_control.errors import ConfigError, PcatmdError
from pcatmd_control.interlock import Interlock, InterlockSettings
from pcatmd_control.specimen import Specimen
from pcatmd_control.state_space import StructureModel, bare_frame_model

CASES = ("uncontrolled", "passive", "pca_atmd", "lqr")
#: Largest state count propagated on one BLAS thread. From ``pcatmd benchmark offline --repeats 5``
#: (its ``blas_threads`` table, one thread / both, medians), four runs on the 2-core machine,
#: 2026-12-17 03:47-03:48 UTC, load average 2.4-4.0 (the quietest available; other jobs ran):
#: one thread faster at 64 states in 4 of 4 runs (0.55-0.89), at 96 in 1 of 3, at 128 in 1 of 4,
#: at 192 and 256 in none (1.12-1.53). So one thread up to 64 states, every thread above. (At load
#: 6-8 one thread had won at every size up to 192 -- the earlier limit -- a busy machine favours
#: it; the specimen's loops have 6-16 states either way.) docs/simulate.md has the figures.
BLAS_ONE_THREAD_MAX_STATES = 64


@dataclass(frozen=True)
class Response:
    """Time history of one case. Per-floor arrays are ``(n_samples, N)`` with columns floor 1..N
    (bottom-up, as a table is read); column ``N-1`` is the roof.

    Attributes:
        case: one of :data:`CASES`.
        dt: sample time (s).
        t: ``k·dt`` (s).
        ground_accel: ẍg[k] (m/s²).
        roof_abs_accel: true absolute roof acceleration at t_k (m/s², no noise).
        floor_disp, floor_vel: relative to the base (m, m/s).
        floor_abs_accel: true absolute acceleration of every floor (m/s²).
        drift: inter-storey drift ``x_i - x_{i-1}`` (x_0 = base), storeys 1..N (m).
        stroke: ATMD stroke ``x_d - x_j`` (m); zeros when uncontrolled.
        rel_velocity: slider velocity relative to its floor (m/s).
        force: commanded control force u[k] (N), held over [t_k, t_k+1).
        measured_accel: accelerometer sample a[k] incl. noise (m/s²), pca_atmd only.
        filtered_accel: y_f[k] (m/s²), pca_atmd only.
        saturated_samples: samples at which |u| hit the force limit.
        motor_force: force the motor delivers to the slider over [t_k, t_k+1) (N), incl. the
            virtual spring and damper (:func:`pcatmd_sim.plant.metrics.motor_force`); None when
            not known.
        interlock: the interlock's state at the end (:meth:`pcatmd_control.interlock.Interlock.status`
            plus ``trip_k``); None when no interlock ran.
        end_stop: the end stops' impacts (:meth:`pcatmd_sim.plant.end_stop.EndStop.summary`);
            None without end stops.
    """

    case: str
    dt: float
    t: np.ndarray
    ground_accel: np.ndarray
    roof_abs_accel: np.ndarray
    floor_disp: np.ndarray
    floor_vel: np.ndarray
    floor_abs_accel: np.ndarray
    drift: np.ndarray
    stroke: np.ndarray
    rel_velocity: np.ndarray
    force: np.ndarray
    measured_accel: np.ndarray | None = None
    filtered_accel: np.ndarray | None = None
    saturated_samples: int = 0
    motor_force: np.ndarray | None = None
    interlock: dict | None = None
    end_stop: dict | None = None


@dataclass(frozen=True)
class LinearLoop:
    """``x[k+1] = A x + B w``, ``y[k] = C x + D w`` with ``w = [ẍg; noise]`` (m/s²).

    Output rows: floor displacements (N, floor 1..N), velocities (N), absolute accelerations (N),
    stroke, relative velocity, force, measured acceleration, filtered acceleration.
    """

    case: str
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    n_floors: int


# --- inputs -------------------------------------------------------------------------------
def _ground_array(specimen: Specimen, ground_accel: object) -> np.ndarray:
    """Accept a 1-D array (m/s², at specimen.dt) or anything with ``.accel`` and ``.dt``."""
    if hasattr(ground_accel, "accel") and hasattr(ground_accel, "dt"):
        dt = float(ground_accel.dt)  # type: ignore[attr-defined]
        if not math.isclose(dt, specimen.dt, rel_tol=1e-9):
            raise PcatmdError(
                f"ground_accel.dt: record sampled at {dt} s, the controller at {specimen.dt} s "
                f"(load it with dt={specimen.dt})"
            )
        ground_accel = ground_accel.accel  # type: ignore[attr-defined]
    xg = np.asarray(ground_accel, dtype=float)
    if xg.ndim != 1 or xg.size < 2:
        raise PcatmdError(f"ground_accel: expected a 1-D array of >= 2 samples, got shape {xg.shape}")
    if not np.all(np.isfinite(xg)):
        raise PcatmdError("ground_accel: contains NaN or infinite values")
    return xg


def _noise_array(noise: np.ndarray | None, n: int) -> np.ndarray:
    if noise is None:
        return np.zeros(n)
    arr = np.asarray(noise, dtype=float)
    if arr.shape != (n,):
        raise PcatmdError(f"noise: expected {n} samples (one per ground sample), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise PcatmdError("noise: contains NaN or infinite values")
    return arr


def _single_atmd(specimen: Specimen) -> None:
    if specimen.system.n_atmds != 1:
        raise ConfigError(f"atmd: the offline simulator handles one ATMD, got {specimen.system.n_atmds}")


def _lqr_matrix(K: np.ndarray | None, ns: int, m: int = 1) -> np.ndarray:
    """K (m × n_s) of ``u = -K z_s``, checked: m forces (one per ATMD), every state."""
    if K is None:
        raise PcatmdError("lqr_gain: the lqr case needs a state-feedback gain K (u = -K z_s)")
    K = np.atleast_2d(np.asarray(K, dtype=float))
    if K.shape != (m, ns):
        raise PcatmdError(f"lqr_gain: expected shape ({m}, {ns}), got {K.shape}")
    if not np.all(np.isfinite(K)):
        raise PcatmdError("lqr_gain: contains NaN or infinite values")
    return K


# --- the four closed loops ----------------------------------------------------------------
def _structure_rows(sm: StructureModel) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Rows on z_s (and on u[k-1] for accelerations) for every floor, bottom-up."""
    N = sm.system.building.n_floors
    disp = np.array([sm.displacement_row(f) for f in range(1, N + 1)])
    vel = np.array([sm.velocity_row(f) for f in range(1, N + 1)])
    acc = [sm.absolute_acceleration(f) for f in range(1, N + 1)]
    acc_z = np.array([c for c, _ in acc])
    acc_u = np.array([np.atleast_1d(d)[0] for _, d in acc])
    return disp, vel, acc_z, acc_u


def uncontrolled_loop(specimen: Specimen) -> LinearLoop:
    """The slider locked to its floor: the bare frame with md on the ATMD's floor, ``x = z_frame``."""
    frame = specimen.system.with_atmds_locked()
    cont, disc = bare_frame_model(frame, specimen.dt)
    N = frame.n_floors
    nx = 2 * N
    A = disc.Ad
    B = np.hstack([disc.Ed, np.zeros((nx, 1))])
    C = np.zeros((3 * N + 5, nx))
    for f in range(1, N + 1):
        i = N - f  # bare-frame order is top floor first
        C[f - 1, i] = 1.0
        C[N + f - 1, N + i] = 1.0
        # Absolute = relative (A z + E ẍg, E = -1) + ẍg: the ground term cancels.
        C[2 * N + f - 1] = cont.A[N + i]
    return LinearLoop("uncontrolled", A, B, C, np.zeros((3 * N + 5, 2)), N)


def _structural_loop(
    specimen: Specimen, case: str, gains: PhaseGains | None = None, lqr_gain: np.ndarray | None = None,
    sm: StructureModel | None = None,
) -> LinearLoop:
    """passive / pca_atmd / lqr on ``x = [z_s; z_f; u[k-1]]`` (z_f only for pca_atmd). ``sm``: the
    specimen's structure model when the caller already has it (its ZOH is one matrix exponential)."""
    _single_atmd(specimen)
    sm = sm or specimen.structure_model()
    disc = sm.discrete
    ns = sm.n_states
    N = sm.system.building.n_floors
    atmd_floor = sm.system.atmds[0].floor
    c_sa, d_sa = sm.absolute_acceleration(atmd_floor)
    d_sa = float(np.atleast_1d(d_sa)[0])
    if case == "pca_atmd":
        if gains is None:
            raise PcatmdError("gains: the pca_atmd case needs PhaseGains (Ga, ga)")
        fss = specimen.filter.state_space()
        Af, Bf, Cf, Df = fss.Af, fss.Bf, fss.Cf, fss.Df
    else:
        Af, Bf, Cf, Df = np.zeros((0, 0)), np.zeros(0), np.zeros(0), 0.0
    nf = Af.shape[0]
    nx = ns + nf + 1
    iz, izf, iu = slice(0, ns), slice(ns, ns + nf), ns + nf
    # Measured acceleration a[k] = meas_x·x + meas_w·w (w = [ẍg, noise]).
    meas_x = np.zeros(nx)
    meas_x[iz] = c_sa
    meas_x[iu] = d_sa
    meas_w = np.array([0.0, 1.0])
    # Filtered y_f[k] = Cf z_f + Df a[k].
    filt_x = Df * meas_x
    filt_x[izf] += Cf
    filt_w = Df * meas_w
    # Force u[k] = u_x·x + u_w·w.
    u_x = np.zeros(nx)
    u_w = np.zeros(2)
    if case == "pca_atmd":
        u_x[iz] = gains.Ga * sm.relative_velocity_row(0)
        u_x += gains.Ga * gains.ga * filt_x
        u_w = gains.Ga * gains.ga * filt_w
    elif case == "lqr":
        u_x[iz] = -_lqr_matrix(lqr_gain, ns)[0]
    elif case != "passive":
        raise PcatmdError(f"case: expected one of {', '.join(CASES)}, got {case!r}")
    Bd = disc.Bd[:, 0]
    A = np.zeros((nx, nx))
    B = np.zeros((nx, 2))
    A[iz, iz] = disc.Ad
    A[iz] += np.outer(Bd, u_x)
    B[iz] += np.outer(Bd, u_w)
    B[iz, 0] += disc.Ed[:, 0]
    if nf:
        A[izf] += np.outer(Bf, meas_x)
        A[izf, izf] += Af
        B[izf] += np.outer(Bf, meas_w)
    A[iu] = u_x
    B[iu] = u_w
    disp, vel, acc_z, acc_u = _structure_rows(sm)
    ny = 3 * N + 5
    C = np.zeros((ny, nx))
    D = np.zeros((ny, 2))
    C[:N, iz] = disp
    C[N : 2 * N, iz] = vel
    C[2 * N : 3 * N, iz] = acc_z
    C[2 * N : 3 * N, iu] = acc_u
    C[3 * N, iz] = sm.stroke_row(0)
    C[3 * N + 1, iz] = sm.relative_velocity_row(0)
    C[3 * N + 2], D[3 * N + 2] = u_x, u_w
    C[3 * N + 3], D[3 * N + 3] = meas_x, meas_w
    C[3 * N + 4], D[3 * N + 4] = filt_x, filt_w
    return LinearLoop(case, A, B, C, D, N)


def closed_loop(
    specimen: Specimen, case: str, gains: PhaseGains | None = None, lqr_gain: np.ndarray | None = None
) -> LinearLoop:
    """The linear closed loop of one case (no saturation)."""
    if case == "uncontrolled":
        return uncontrolled_loop(specimen)
    return _structural_loop(specimen, case, gains, lqr_gain)


def closed_loops(
    specimen: Specimen, gains: PhaseGains | None, lqr_gain: np.ndarray | None, cases: tuple[str, ...] = CASES
) -> dict[str, LinearLoop]:
    """The linear closed loops of ``cases``, with the structure model built once for all of them."""
    sm = None
    out = {}
    for case in cases:
        if case == "uncontrolled":
            out[case] = uncontrolled_loop(specimen)
            continue
        if case not in CASES:
            raise PcatmdError(f"case: expected one of {', '.join(CASES)}, got {case!r}")
        if sm is None:
            _single_atmd(specimen)
            sm = specimen.structure_model()
        out[case] = _structural_loop(specimen, case, gains, lqr_gain, sm)
    return out


# The loops of the last simulate_all call, for the next record of the same run. Keyed on the
# specimen's identity (it is a frozen dataclass, and the entry holds it, so the id stays its own),
# the gains and K's bytes.
_LAST_LOOPS: list[tuple[tuple, Specimen, dict[str, LinearLoop]]] = []


def _cached_loops(specimen: Specimen, gains: PhaseGains | None, lqr_gain: np.ndarray | None,
                  cases: tuple[str, ...]) -> dict[str, LinearLoop]:
    k = None if lqr_gain is None else np.asarray(lqr_gain, dtype=float)
    key = (id(specimen), None if gains is None else (float(gains.Ga), float(gains.ga)),
           None if k is None else (k.shape, k.tobytes()), cases)
    if _LAST_LOOPS and _LAST_LOOPS[0][0] == key and _LAST_LOOPS[0][1] is specimen:
        return _LAST_LOOPS[0][2]
    loops = closed_loops(specimen, gains, lqr_gain, cases)
    _LAST_LOOPS[:] = [(key, specimen, loops)]
    return loops


# --- BLAS threads ---------------------------------------------------------------------------
@contextlib.contextmanager
def blas_threads_for(n_states: int, max_states: int | None = None) -> Iterator[None]:
    """One BLAS thread while a loop of ``n_states`` states (<= ``max_states``, default
    :data:`BLAS_ONE_THREAD_MAX_STATES`) is propagated, every CPU for a larger one (even when the
    process started with one, as ``pcatmd simulate`` does); the previous setting afterwards."""
    limit = BLAS_ONE_THREAD_MAX_STATES if max_states is None else max_states
    ctl = blas_controller()
    if ctl is None:
        yield
        return
    if n_states <= limit:
        want = 1
    else:
        have = max((lib.num_threads for lib in ctl.select(user_api="blas").lib_controllers), default=1)
        want = max(have, os.cpu_count() or 1)
    with ctl.limit(limits=want, user_api="blas"):
        yield


def loop_states(specimen: Specimen) -> int:
    """An upper bound of the closed loops' state count (for :func:`blas_threads_for`): two states
    per degree of freedom, the filter's seven, one held command per ATMD."""
    return 2 * specimen.system.n_dof + 7 + specimen.system.n_atmds


# --- fast propagation -----------------------------------------------------------------------
def propagate(A: np.ndarray, B: np.ndarray, W: np.ndarray, block: int | None = None) -> np.ndarray:
    """States ``x[0..n-1]`` (rows) of ``x[k+1] = A x[k] + B w[k]``, ``x[0] = 0``; W is (n, p).
    Small systems run on one BLAS thread (:func:`blas_threads_for`).

    Inside a block of L samples ``x[jL+i] = A^i x_j + Σ_{m<i} A^(i-1-m) B w[jL+m]`` is one matrix
    product for all blocks at once; only ``x_{j+1} = A^L x_j + Γ W_j`` runs as a loop (n/L steps).
    The powers are formed by repeated multiplication, so the result equals the per-sample
    recurrence to rounding (no eigen-decomposition, whose conditioning would cost digits).
    """
    with blas_threads_for(A.shape[0]):
        return _propagate(A, B, W, block)


def _propagate(A: np.ndarray, B: np.ndarray, W: np.ndarray, block: int | None) -> np.ndarray:
    W = np.asarray(W, dtype=float)
    n, p = W.shape
    nx = A.shape[0]
    L = block or int(min(max(16, round(math.sqrt(n) / 2)), 128))
    nb = -(-n // L)
    Wp = np.zeros((nb * L, p))
    Wp[:n] = W
    Wb = Wp.reshape(nb, L * p)  # row j = [w[jL], w[jL+1], ...] flattened
    powers = np.empty((L + 1, nx, nx))
    powers[0] = np.eye(nx)
    for i in range(1, L + 1):
        powers[i] = A @ powers[i - 1]
    H = powers[:L] @ B  # H[i] = A^i B
    # T[i, :, m, :] = A^(i-1-m) B for m < i.
    T = np.zeros((L, nx, L, p))
    for i in range(1, L):
        T[i, :, :i, :] = H[i - 1 :: -1].transpose(1, 0, 2)
    T = T.reshape(L * nx, L * p)
    gamma = H[::-1].transpose(1, 0, 2).reshape(nx, L * p)  # [A^(L-1)B, ..., B]
    drive = Wb @ gamma.T  # (nb, nx)
    AL = powers[L]
    xs = np.zeros((nb, nx))
    x = np.zeros(nx)
    for j in range(nb):
        xs[j] = x
        x = AL @ x + drive[j]
    P = powers[:L].reshape(L * nx, nx)
    X = P @ xs.T + T @ Wb.T  # (L*nx, nb)
    return X.reshape(L, nx, nb).transpose(2, 0, 1).reshape(nb * L, nx)[:n]


def _response(case: str, dt: float, xg: np.ndarray, Y: np.ndarray, N: int, saturated: int = 0) -> Response:
    """Response from the stacked outputs Y (n, 3N+5) (layout of :class:`LinearLoop`)."""
    disp, vel, acc = Y[:, :N], Y[:, N : 2 * N], Y[:, 2 * N : 3 * N]
    drift = np.diff(np.hstack([np.zeros((len(xg), 1)), disp]), axis=1)
    pca = case == "pca_atmd"
    return Response(
        case=case,
        dt=dt,
        t=np.arange(len(xg)) * dt,
        ground_accel=xg,
        roof_abs_accel=acc[:, N - 1].copy(),
        floor_disp=disp,
        floor_vel=vel,
        floor_abs_accel=acc,
        drift=drift,
        stroke=Y[:, 3 * N].copy(),
        rel_velocity=Y[:, 3 * N + 1].copy(),
        force=Y[:, 3 * N + 2].copy(),
        measured_accel=Y[:, 3 * N + 3].copy() if pca else None,
        filtered_accel=Y[:, 3 * N + 4].copy() if pca else None,
        saturated_samples=saturated,
    )


def run_loop(loop: LinearLoop, xg: np.ndarray, noise: np.ndarray, dt: float) -> Response:
    """Vectorised run of a linear closed loop."""
    W = np.column_stack([xg, noise])
    with blas_threads_for(loop.A.shape[0]):
        X = _propagate(loop.A, loop.B, W, None)
        Y = X @ loop.C.T + W @ loop.D.T
    return _response(loop.case, dt, xg, Y, loop.n_floors)


def simulate(
    specimen: Specimen,
    ground_accel: object,
    case: str,
    gains: PhaseGains | None = None,
    lqr_gain: np.ndarray | None = None,
    noise: np.ndarray | None = None,
    force_limit: float = math.inf,
    loop: LinearLoop | None = None,
    interlock: InterlockSettings | None = None,
    end_stop_m: float | None = None,
) -> Response:
    """One case under a ground acceleration sampled at ``specimen.dt`` (m/s²).

    Args:
        gains: Eq. 12's (Ga, ga), for ``pca_atmd``.
        lqr_gain: K (1 × n_s) with ``u = -K z_s``, for ``lqr``.
        noise: accelerometer noise per sample (m/s²), e.g.
            :func:`pcatmd_sim.plant.sensor_noise.accelerometer_noise`; only ``pca_atmd`` measures.
        force_limit: |u| limit (N) of the pca_atmd controller. If the linear run never exceeds it
            the linear result is exact; otherwise the case is re-run step by step with clipping.
        loop: the case's :func:`closed_loop`, if the caller built it already.
        interlock: the ATMD's interlock (what the phase_controller_node runs,
            :class:`pcatmd_control.interlock.InterlockSettings`); None = none. When it would act
            (or a slider reach its end stop), the case is re-run step by step.
        end_stop_m: the slider's end stops (m, :mod:`pcatmd_sim.plant.end_stop`); None = none.
    """
    xg = _ground_array(specimen, ground_accel)
    w_noise = _noise_array(noise, xg.size)
    if case not in CASES:
        raise PcatmdError(f"case: expected one of {', '.join(CASES)}, got {case!r}")
    if not force_limit > 0:
        raise PcatmdError(f"force_limit: must be > 0 N, got {force_limit}")
    if loop is None or loop.case != case:
        loop = closed_loop(specimen, case, gains, lqr_gain)
    resp = run_loop(loop, xg, w_noise, specimen.dt)
    from pcatmd_sim.plant.multi_offline import interlock_acts  # it imports this module

    settings = None if interlock is None else (interlock,)
    if (case == "pca_atmd" and np.max(np.abs(resp.force)) > force_limit) or interlock_acts(
            _as_multi_response(resp), settings, end_stop_m):
        return simulate_stepwise(specimen, xg, case, gains, lqr_gain, w_noise, force_limit, interlock,
                                 end_stop_m)
    if interlock is not None and case == "pca_atmd":
        resp = replace(resp, interlock=dict(Interlock(interlock).status(), trip_k=None))
    return resp


def _as_multi_response(r: Response):
    """The one-ATMD response in the per-ATMD layout the interlock check reads."""
    from pcatmd_sim.plant.multi_offline import MultiResponse

    def col(x):
        return None if x is None else np.asarray(x)[:, None]

    return MultiResponse(case=r.case, dt=r.dt, t=r.t, ground_accel=r.ground_accel, floors=(0,),
                         roof_abs_accel=r.roof_abs_accel, floor_disp=r.floor_disp, floor_vel=r.floor_vel,
                         floor_abs_accel=r.floor_abs_accel, drift=r.drift, stroke=col(r.stroke),
                         rel_velocity=col(r.rel_velocity), force=col(r.force),
                         measured_accel=col(r.measured_accel), filtered_accel=col(r.filtered_accel))


def simulate_all(
    specimen: Specimen,
    ground_accel: object,
    gains: PhaseGains,
    lqr_gain: np.ndarray | None,
    noise: np.ndarray | None = None,
    force_limit: float = math.inf,
    cases: tuple[str, ...] = CASES,
    interlock: InterlockSettings | None = None,
    end_stop_m: float | None = None,
) -> dict[str, Response]:
    """Every case of ``cases`` under the same record (``lqr`` skipped when ``lqr_gain`` is None).
    The closed loops are built once (one structure model for every case) and kept for the next
    call with the same specimen, gains and K."""
    run = tuple(c for c in cases if not (c == "lqr" and lqr_gain is None))
    bad = [c for c in run if c not in CASES]
    if bad:
        raise PcatmdError(f"case: expected one of {', '.join(CASES)}, got {bad[0]!r}")
    xg = _ground_array(specimen, ground_accel)
    needs_gains = "pca_atmd" in run and gains is None
    loops = {} if needs_gains else _cached_loops(specimen, gains, lqr_gain, run)
    return {case: simulate(specimen, xg, case, gains, lqr_gain, noise, force_limit, loops.get(case),
                           interlock, end_stop_m)
            for case in run}


# --- reference: one sample at a time -------------------------------------------------------
def simulate_stepwise(
    specimen: Specimen,
    ground_accel: object,
    case: str,
    gains: PhaseGains | None = None,
    lqr_gain: np.ndarray | None = None,
    noise: np.ndarray | None = None,
    force_limit: float = math.inf,
    interlock: InterlockSettings | None = None,
    end_stop_m: float | None = None,
) -> Response:
    """The sampled-data contract of the module docstring, literally, one sample per iteration:
    :class:`IirFilter.step` on the measured sample, :meth:`PhaseControlLaw.force`, then the ZOH
    state update. Slow (a Python loop) but nonlinear-capable (force saturation).

    The loop is :func:`pcatmd_sim.plant.multi_offline.simulate_multi_stepwise`'s with m = 1 (one
    loop for one and for several ATMDs); its one-ATMD numbers are bit for bit those of the loop
    this module had of its own (tests/unit/test_offline.py pins them)."""
    from pcatmd_control.multi_specimen import as_multi

    from pcatmd_sim.plant.multi_offline import simulate_multi_stepwise  # it imports this module

    xg = _ground_array(specimen, ground_accel)
    w_noise = _noise_array(noise, xg.size)
    if case not in CASES:
        raise PcatmdError(f"case: expected one of {', '.join(CASES)}, got {case!r}")
    if case != "uncontrolled":
        _single_atmd(specimen)
    if case == "pca_atmd" and gains is None:
        raise PcatmdError("gains: the pca_atmd case needs PhaseGains (Ga, ga)")
    r = simulate_multi_stepwise(as_multi(specimen), xg, case, None if gains is None else (gains,), lqr_gain,
                                w_noise[:, None], force_limit, interlock, end_stop_m)
    pca = case == "pca_atmd"
    return Response(
        case=case, dt=specimen.dt, t=r.t, ground_accel=xg, roof_abs_accel=r.roof_abs_accel,
        floor_disp=r.floor_disp, floor_vel=r.floor_vel, floor_abs_accel=r.floor_abs_accel, drift=r.drift,
        stroke=r.stroke[:, 0].copy(), rel_velocity=r.rel_velocity[:, 0].copy(), force=r.force[:, 0].copy(),
        measured_accel=r.measured_accel[:, 0].copy() if pca else None,
        filtered_accel=r.filtered_accel[:, 0].copy() if pca else None,
        saturated_samples=int(r.saturated_samples[0]) if r.saturated_samples else 0,
        interlock=r.interlock[0] if r.interlock else None, end_stop=r.end_stop,
    )
