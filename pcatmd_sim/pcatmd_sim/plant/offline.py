"""Offline time-history simulator of the complete discrete model (building + m >= 1 ATMDs, each
with its own filter on its own floor), one code path for any number of ATMDs.

Four cases, all on the ZOH-discretised model of Eq. 4 at the specimen's Δt:

``uncontrolled``
    Every slider locked to its floor (``BuildingWithAtmds.with_atmds_locked``): the bare frame of
    :func:`pcatmd_control.model.state_space.bare_frame_model` with md added to its floor; no ATMD state.
``passive``
    Every ATMD a TMD: the motor's virtual spring kd and damper cd only, ``u = 0``.
``pca_atmd``
    Eq. 12 per ATMD with its IIR filter in the loop, on its own signals only (decentralised),
    optional seeded accelerometer noise (ATMD i: seed + i, :func:`atmds_noise`) and an optional
    force limit (saturation).
``lqr``
    Full-state feedback ``u[k] = -K z_s[k]`` (K m × n_s: every force sees every state; no filter,
    no noise).

:func:`simulate_atmds` (and ``_all``, ``_stepwise``) returns :class:`AtmdsResponse` (per-ATMD
columns); :func:`simulate` and the other one-ATMD names are its view for one ATMD
(:class:`Response`, per-ATMD columns as 1-D arrays), bit for bit the same numbers.

Sampled-data contract (docs/topics.md, :meth:`CompleteModel.sampled_closed_loop`) -- the ROS graph
is checked against this to 1e-9, so it is kept exact. With ``u[-1] = 0``, the filter at rest and
``z_s[0] = 0``, at every sample k::

    a[k]     = C_sa z_s[k] + D_sa u[k-1] + noise[k]   # ATMD i's accelerometer: every HELD force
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
the nodes do, per ATMD) is the reference the tests hold the fast path to, and the path a saturated
run or an acting interlock takes.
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
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, replace

import numpy as np
from pcatmd_control.config.specimen import Specimen
from pcatmd_control.errors import ConfigError, PcatmdError
from pcatmd_control.filter.iir_filter import IirFilter
from pcatmd_control.law.interlock import Interlock, InterlockSettings
from pcatmd_control.law.phase_control import PhaseControlLaw
from pcatmd_control.model.blas import blas_controller
from pcatmd_control.model.complete_model import PhaseGains
from pcatmd_control.model.state_space import StructureModel, bare_frame_model

from pcatmd_sim.plant.end_stop import EndStop
from pcatmd_sim.plant.sensor_noise import accelerometer_noise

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
        interlock: the interlock's state at the end (:meth:`pcatmd_control.law.interlock.Interlock.status`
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
        return propagate_on_this_thread(A, B, W, block)


def propagate_on_this_thread(A: np.ndarray, B: np.ndarray, W: np.ndarray, block: int | None) -> np.ndarray:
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


@dataclass(frozen=True)
class AtmdsResponse:
    """Time history of one case with m >= 1 ATMDs (what every simulator here computes;
    :class:`Response` is its one-ATMD view). Per-floor arrays are ``(n, N)``, columns floor 1..N;
    per-ATMD arrays are ``(n, m)``, columns in the specimen's ATMD order.

    Attributes:
        case, dt, t, ground_accel: as :class:`Response`.
        floors: ATMD i's floor is ``floors[i]``.
        roof_abs_accel, floor_disp, floor_vel, floor_abs_accel, drift: as :class:`Response`.
        stroke, rel_velocity, force: per ATMD (m, m/s, N); zeros when uncontrolled.
        measured_accel, filtered_accel: per ATMD (m/s²), pca_atmd only.
        saturated_samples: per ATMD, samples at which |u_i| hit the force limit.
        applied_force: per ATMD (N), the force the plant applied over [t_k, t_k+1) -- read from
            a run's bag (``atmd/joint_states`` effort); None offline, where it is ``force``.
        interlock: per ATMD, :meth:`pcatmd_control.law.interlock.Interlock.status` at the end of the
            run (with ``trip_k``, the sample it tripped at); () when no interlock ran.
        end_stop: :meth:`pcatmd_sim.plant.end_stop.EndStop.summary`; None without end stops.
    """

    case: str
    dt: float
    t: np.ndarray
    ground_accel: np.ndarray
    floors: tuple[int, ...]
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
    saturated_samples: tuple[int, ...] = ()
    applied_force: np.ndarray | None = None
    interlock: tuple[dict, ...] = ()
    end_stop: dict | None = None


def _gains_tuple(gains: Sequence[PhaseGains] | PhaseGains | None, m: int) -> tuple[PhaseGains, ...]:
    if gains is None:
        raise PcatmdError("gains: the pca_atmd case needs one (Ga, ga) per ATMD")
    out = (gains,) if isinstance(gains, PhaseGains) else tuple(gains)
    if len(out) != m:
        raise PcatmdError(f"gains: expected one (Ga, ga) per ATMD ({m}), got {len(out)}")
    return out


def _floor_rows(sm: StructureModel) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Displacement, velocity and absolute-acceleration rows of floors 1..N (acc: on z_s and u)."""
    N = sm.system.building.n_floors
    disp = np.array([sm.displacement_row(f) for f in range(1, N + 1)])
    vel = np.array([sm.velocity_row(f) for f in range(1, N + 1)])
    acc = [sm.absolute_acceleration(f) for f in range(1, N + 1)]
    return disp, vel, np.array([c for c, _ in acc]), np.array([np.atleast_1d(d) for _, d in acc])


def uncontrolled_loop(specimen: Specimen) -> LinearLoop:
    """Every slider locked to its floor; outputs in the layout of :func:`closed_loop`."""
    m = specimen.system.n_atmds
    frame = specimen.system.with_atmds_locked()
    cont, disc = bare_frame_model(frame, specimen.dt)
    N = frame.n_floors
    nx = 2 * N
    B = np.hstack([disc.Ed, np.zeros((nx, m))])
    C = np.zeros((3 * N + 5 * m, nx))
    for f in range(1, N + 1):
        i = N - f  # bare-frame order is top floor first
        C[f - 1, i] = 1.0
        C[N + f - 1, N + i] = 1.0
        C[2 * N + f - 1] = cont.A[N + i]  # relative + ẍg: the ground term cancels
    return LinearLoop("uncontrolled", disc.Ad, B, C, np.zeros((3 * N + 5 * m, 1 + m)), N)


def closed_loop(specimen: Specimen, case: str, gains: Sequence[PhaseGains] | None = None,
                      lqr_gain: np.ndarray | None = None, sm: StructureModel | None = None) -> LinearLoop:
    """The linear closed loop of one case on ``x = [z_s; z_f,1..m; u[k-1]]``, ``w = [ẍg; noise_1..m]``.

    Output rows: floor displacements, velocities, absolute accelerations (N each, floor 1..N),
    then m rows each of stroke, relative velocity, force, measured and filtered acceleration
    (the layout of :class:`LinearLoop`).
    """
    if case == "uncontrolled":
        return uncontrolled_loop(specimen)
    if case not in CASES:
        raise PcatmdError(f"case: expected one of {', '.join(CASES)}, got {case!r}")
    ms = specimen
    sm = sm or ms.structure_model()
    disc = sm.discrete
    ns, m, N = sm.n_states, ms.n_atmds, sm.system.building.n_floors
    pca = case == "pca_atmd"
    g = _gains_tuple(gains, m) if pca else ()
    fss = [f.state_space() for f in ms.filters] if pca else []
    nf = [s.Af.shape[0] for s in fss] if pca else [0] * m
    off = np.concatenate([[ns], ns + np.cumsum(nf)]).astype(int)
    iu = slice(int(off[-1]), int(off[-1]) + m)
    nx = int(off[-1]) + m
    nw = 1 + m
    meas_x, meas_w = np.zeros((m, nx)), np.zeros((m, nw))
    filt_x, filt_w = np.zeros((m, nx)), np.zeros((m, nw))
    u_x, u_w = np.zeros((m, nx)), np.zeros((m, nw))
    for i, a in enumerate(sm.system.atmds):
        c_sa, d_sa = sm.absolute_acceleration(a.floor)
        meas_x[i, :ns] = c_sa
        meas_x[i, iu] = d_sa
        meas_w[i, 1 + i] = 1.0
        if pca:
            s = fss[i]
            filt_x[i] = s.Df * meas_x[i]
            filt_x[i, off[i]:off[i + 1]] += s.Cf
            filt_w[i] = s.Df * meas_w[i]
            u_x[i, :ns] = g[i].Ga * sm.relative_velocity_row(i)
            u_x[i] += g[i].Ga * g[i].ga * filt_x[i]
            u_w[i] = g[i].Ga * g[i].ga * filt_w[i]
    if case == "lqr":
        u_x[:, :ns] = -_lqr_matrix(lqr_gain, ns, m)
    A = np.zeros((nx, nx))
    B = np.zeros((nx, nw))
    A[:ns, :ns] = disc.Ad
    A[:ns] += disc.Bd @ u_x
    B[:ns] += disc.Bd @ u_w
    B[:ns, 0] += disc.Ed[:, 0]
    for i in range(m if pca else 0):
        blk = slice(int(off[i]), int(off[i + 1]))
        A[blk] += np.outer(fss[i].Bf, meas_x[i])
        A[blk, blk] += fss[i].Af
        B[blk] += np.outer(fss[i].Bf, meas_w[i])
    A[iu] = u_x
    B[iu] = u_w
    disp, vel, acc_z, acc_u = _floor_rows(sm)
    ny = 3 * N + 5 * m
    C = np.zeros((ny, nx))
    D = np.zeros((ny, nw))
    C[:N, :ns] = disp
    C[N:2 * N, :ns] = vel
    C[2 * N:3 * N, :ns] = acc_z
    C[2 * N:3 * N, iu] = acc_u
    r = 3 * N
    for i in range(m):
        C[r + i, :ns] = sm.stroke_row(i)
        C[r + m + i, :ns] = sm.relative_velocity_row(i)
    C[r + 2 * m:r + 3 * m], D[r + 2 * m:r + 3 * m] = u_x, u_w
    if pca:
        C[r + 3 * m:r + 4 * m], D[r + 3 * m:r + 4 * m] = meas_x, meas_w
        C[r + 4 * m:r + 5 * m], D[r + 4 * m:r + 5 * m] = filt_x, filt_w
    return LinearLoop(case, A, B, C, D, N)


def closed_loops(specimen: Specimen, gains: Sequence[PhaseGains] | None, lqr_gain: np.ndarray | None,
                       cases: tuple[str, ...] = CASES) -> dict[str, LinearLoop]:
    """The loops of ``cases`` with one structure model for all (``lqr`` skipped without K)."""
    sm = specimen.structure_model()
    return {c: closed_loop(specimen, c, gains, lqr_gain, sm) for c in cases
            if not (c == "lqr" and lqr_gain is None)}


def _atmds_response(case: str, dt: float, xg: np.ndarray, Y: np.ndarray, N: int, floors: tuple[int, ...],
                    saturated: tuple[int, ...] = ()) -> AtmdsResponse:
    m = len(floors)
    disp, vel, acc = Y[:, :N], Y[:, N:2 * N], Y[:, 2 * N:3 * N]
    r = 3 * N
    blk = [Y[:, r + j * m:r + (j + 1) * m].copy() for j in range(5)]
    pca = case == "pca_atmd"
    return AtmdsResponse(
        case=case, dt=dt, t=np.arange(len(xg)) * dt, ground_accel=xg, floors=floors,
        roof_abs_accel=acc[:, N - 1].copy(), floor_disp=disp, floor_vel=vel, floor_abs_accel=acc,
        drift=np.diff(np.hstack([np.zeros((len(xg), 1)), disp]), axis=1),
        stroke=blk[0], rel_velocity=blk[1], force=blk[2],
        measured_accel=blk[3] if pca else None, filtered_accel=blk[4] if pca else None,
        saturated_samples=saturated or (0,) * m,
    )


def atmds_noise(n_samples: int, m: int, std: float, seed: int | None) -> np.ndarray:
    """``(n, m)`` accelerometer noise, ATMD i with seed ``seed + i`` (module docstring)."""
    if seed is None:
        return np.zeros((int(n_samples), m))
    return np.column_stack([accelerometer_noise(n_samples, std, int(seed) + i) for i in range(m)])


def _noise_matrix(noise: np.ndarray | None, n: int, m: int) -> np.ndarray:
    if noise is None:
        return np.zeros((n, m))
    arr = np.asarray(noise, dtype=float)
    if arr.ndim == 1 and m == 1:
        arr = arr[:, None]
    if arr.shape != (n, m):
        raise PcatmdError(f"noise: expected shape ({n}, {m}) (samples × ATMDs), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise PcatmdError("noise: contains NaN or infinite values")
    return arr


def _interlocks(settings: InterlockSettings | Sequence[InterlockSettings] | None, m: int
                ) -> tuple[InterlockSettings, ...] | None:
    if settings is None:
        return None
    out = (settings,) * m if isinstance(settings, InterlockSettings) else tuple(settings)
    if len(out) != m:
        raise PcatmdError(f"interlock: expected one per ATMD ({m}), got {len(out)}")
    return out


def interlock_acts(resp: AtmdsResponse, settings: tuple[InterlockSettings, ...] | None,
                   end_stop_m: float | None) -> bool:
    """Would an interlock or an end stop act on this linear run (then it is not exact)?"""
    if end_stop_m is not None and resp.case != "uncontrolled" and np.any(np.abs(resp.stroke) > end_stop_m):
        return True
    if settings is None or resp.case != "pca_atmd":
        return False
    return any(s.acts_on(resp.force[:, i], resp.stroke[:, i], resp.rel_velocity[:, i],
                         resp.filtered_accel[:, i]) for i, s in enumerate(settings))


def simulate_atmds(specimen: Specimen, ground_accel: object, case: str,
                   gains: Sequence[PhaseGains] | None = None, lqr_gain: np.ndarray | None = None,
                   noise: np.ndarray | None = None, force_limit: float = math.inf,
                   loop: LinearLoop | None = None,
                   interlock: InterlockSettings | Sequence[InterlockSettings] | None = None,
                   end_stop_m: float | None = None) -> AtmdsResponse:
    """One case under a ground acceleration sampled at ``specimen.dt`` (m/s²).

    Args:
        gains: one ``(Ga, ga)`` per ATMD, for ``pca_atmd``.
        lqr_gain: K (m × n_s), ``u = -K z_s``, for ``lqr``.
        noise: ``(n, m)`` accelerometer noise (m/s²), e.g. :func:`atmds_noise`; pca_atmd only.
        force_limit: |u_i| limit (N) of every PCA-ATMD controller (reached: re-run step by step).
        loop: the case's :func:`closed_loop`, if already built.
        interlock: each ATMD's interlock (:class:`pcatmd_control.law.interlock.InterlockSettings`, one
            for all or one per ATMD), what the phase_controller_node runs; None = none. An
            interlock that would act re-runs the case step by step.
        end_stop_m: the sliders' end stops (m, :mod:`pcatmd_sim.plant.end_stop`); None = none.
    """
    ms = specimen
    xg = _ground_array(ms, ground_accel)
    W_noise = _noise_matrix(noise, xg.size, ms.n_atmds)
    if case not in CASES:
        raise PcatmdError(f"case: expected one of {', '.join(CASES)}, got {case!r}")
    if not force_limit > 0:
        raise PcatmdError(f"force_limit: must be > 0 N, got {force_limit}")
    if loop is None or loop.case != case:
        loop = closed_loop(ms, case, gains, lqr_gain)
    W = np.column_stack([xg, W_noise])
    Y = propagate(loop.A, loop.B, W) @ loop.C.T + W @ loop.D.T
    resp = _atmds_response(case, ms.dt, xg, Y, loop.n_floors, ms.floors)
    settings = _interlocks(interlock, ms.n_atmds)
    if (case == "pca_atmd" and np.max(np.abs(resp.force)) > force_limit) or interlock_acts(
            resp, settings, end_stop_m):
        return simulate_atmds_stepwise(ms, xg, case, gains, lqr_gain, W_noise, force_limit, settings,
                                       end_stop_m)
    if settings is not None and case == "pca_atmd":
        resp = replace(resp, interlock=tuple(dict(Interlock(s).status(), trip_k=None) for s in settings))
    return resp


def simulate_atmds_all(specimen: Specimen, ground_accel: object, gains: Sequence[PhaseGains] | None,
                       lqr_gain: np.ndarray | None, noise: np.ndarray | None = None,
                       force_limit: float = math.inf, cases: tuple[str, ...] = CASES,
                       loops: dict[str, LinearLoop] | None = None,
                       interlock: InterlockSettings | Sequence[InterlockSettings] | None = None,
                       end_stop_m: float | None = None) -> dict[str, AtmdsResponse]:
    """Every case of ``cases`` under one record (``lqr`` skipped when ``lqr_gain`` is None);
    ``loops`` from :func:`closed_loops` to build them once for many records."""
    ms = specimen
    run = tuple(c for c in cases if not (c == "lqr" and lqr_gain is None))
    loops = loops if loops is not None else closed_loops(ms, gains, lqr_gain, run)
    xg = _ground_array(ms, ground_accel)
    return {c: simulate_atmds(ms, xg, c, gains, lqr_gain, noise, force_limit, loops.get(c), interlock,
                              end_stop_m) for c in run}


def simulate_atmds_stepwise(specimen: Specimen, ground_accel: object, case: str,
                            gains: Sequence[PhaseGains] | None = None, lqr_gain: np.ndarray | None = None,
                            noise: np.ndarray | None = None, force_limit: float = math.inf,
                            interlock: InterlockSettings | Sequence[InterlockSettings] | None = None,
                            end_stop_m: float | None = None) -> AtmdsResponse:
    """The contract of the module docstring literally, one sample per iteration (IirFilter.step,
    PhaseControlLaw.force and, when given, Interlock.command per ATMD: what the nodes do; then the
    end stops); slow, handles the force limit, the interlocks and the end stops."""
    ms = specimen
    xg = _ground_array(ms, ground_accel)
    n, m = xg.size, ms.n_atmds
    W_noise = _noise_matrix(noise, n, m)
    if case == "uncontrolled":
        loop = uncontrolled_loop(ms)
        z = np.zeros(loop.A.shape[0])
        Y = np.empty((n, loop.C.shape[0]))
        for k in range(n):
            Y[k] = loop.C @ z
            z = loop.A @ z + loop.B[:, 0] * xg[k]
        return _atmds_response(case, ms.dt, xg, Y, loop.n_floors, ms.floors)
    if case not in CASES:
        raise PcatmdError(f"case: expected one of {', '.join(CASES)}, got {case!r}")
    sm = ms.structure_model()
    disc = sm.discrete
    N = sm.system.building.n_floors
    acc_rows = [sm.absolute_acceleration(a.floor) for a in sm.system.atmds]
    d_rv = np.array([sm.relative_velocity_row(i) for i in range(m)])
    strokes = np.array([sm.stroke_row(i) for i in range(m)])
    disp, vel, acc_z, acc_u = _floor_rows(sm)
    K = _lqr_matrix(lqr_gain, sm.n_states, m) if case == "lqr" else None
    settings = _interlocks(interlock, m)
    locks = [Interlock(x) for x in settings] if settings is not None and case == "pca_atmd" else None
    trip_k: list[int | None] = [None] * m
    stop = EndStop.for_system(sm.system, end_stop_m)
    if case == "pca_atmd":
        laws = [PhaseControlLaw(g, force_limit) for g in _gains_tuple(gains, m)]
        filts = [IirFilter(f.sos) for f in ms.filters]  # fresh filters, at rest
    Y = np.zeros((n, 3 * N + 5 * m))
    z = np.zeros(sm.n_states)
    u_prev = np.zeros(m)
    saturated = [0] * m
    r = 3 * N
    for k in range(n):
        Y[k, :N] = disp @ z
        Y[k, N:2 * N] = vel @ z
        Y[k, 2 * N:3 * N] = acc_z @ z + acc_u @ u_prev
        Y[k, r:r + m] = strokes @ z
        v_rel = d_rv @ z
        Y[k, r + m:r + 2 * m] = v_rel
        u = np.zeros(m)
        if case == "pca_atmd":
            for i in range(m):
                c_sa, d_sa = acc_rows[i]
                a = float(c_sa @ z) + float(d_sa @ u_prev) + float(W_noise[k, i])
                y_f = filts[i].step(a)
                u[i], sat = laws[i].force(float(v_rel[i]), y_f)
                saturated[i] += sat
                if locks is not None:
                    was = locks[i].tripped
                    u[i] = locks[i].command(float(u[i]), float(Y[k, r + i]), float(v_rel[i]), y_f, k * ms.dt)
                    if locks[i].tripped and not was:
                        trip_k[i] = k
                Y[k, r + 3 * m + i] = a
                Y[k, r + 4 * m + i] = y_f
        elif case == "lqr":
            # Row by row (a dot product each), as the one-ATMD loop did: m = 1 stays bit for bit.
            u = -np.array([float(K[i] @ z) for i in range(m)])
        Y[k, r + 2 * m:r + 3 * m] = u
        z = disc.Ad @ z + disc.Bd @ u + disc.Ed[:, 0] * xg[k]
        if stop is not None:
            z = stop.apply(z, k + 1)
        u_prev = u
    resp = _atmds_response(case, ms.dt, xg, Y, N, ms.floors, tuple(saturated))
    return replace(resp, interlock=() if locks is None else tuple(
                       dict(lk.status(), trip_k=tk) for lk, tk in zip(locks, trip_k, strict=True)),
                   end_stop=None if stop is None else stop.summary())


# --- one ATMD: views of the runs above ---------------------------------------------------------
def _one_atmd(specimen: Specimen, gains: PhaseGains | None, case: str) -> None:
    if case != "uncontrolled" and specimen.system.n_atmds != 1:
        raise ConfigError(f"atmd: the one-ATMD view handles one ATMD, got {specimen.system.n_atmds} "
                          "(simulate_atmds takes any number)")
    if case == "pca_atmd" and gains is None:
        raise PcatmdError("gains: the pca_atmd case needs PhaseGains (Ga, ga)")


def one_atmd_response(r: AtmdsResponse) -> Response:
    """The run of a one-ATMD specimen as :class:`Response` (per-ATMD columns as 1-D arrays)."""
    pca = r.case == "pca_atmd"

    def col(x: np.ndarray | None) -> np.ndarray | None:
        return None if x is None or not pca else x[:, 0].copy()

    return Response(
        case=r.case, dt=r.dt, t=r.t, ground_accel=r.ground_accel, roof_abs_accel=r.roof_abs_accel,
        floor_disp=r.floor_disp, floor_vel=r.floor_vel, floor_abs_accel=r.floor_abs_accel, drift=r.drift,
        stroke=r.stroke[:, 0].copy(), rel_velocity=r.rel_velocity[:, 0].copy(), force=r.force[:, 0].copy(),
        measured_accel=col(r.measured_accel), filtered_accel=col(r.filtered_accel),
        saturated_samples=int(r.saturated_samples[0]) if r.saturated_samples else 0,
        interlock=r.interlock[0] if r.interlock else None, end_stop=r.end_stop,
    )


def run_loop(loop: LinearLoop, xg: np.ndarray, noise: np.ndarray, dt: float) -> Response:
    """Vectorised run of a one-ATMD linear closed loop (``noise`` 1-D, m/s²)."""
    W = np.column_stack([xg, noise])
    Y = propagate(loop.A, loop.B, W) @ loop.C.T + W @ loop.D.T
    return one_atmd_response(_atmds_response(loop.case, dt, xg, Y, loop.n_floors, (0,)))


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
    """:func:`simulate_atmds` of a one-ATMD specimen, as :class:`Response`.

    Args:
        gains: Eq. 12's (Ga, ga), for ``pca_atmd``.
        lqr_gain: K (1 × n_s) with ``u = -K z_s``, for ``lqr``.
        noise: accelerometer noise per sample (m/s²), e.g.
            :func:`pcatmd_sim.plant.sensor_noise.accelerometer_noise`; only ``pca_atmd`` measures.
        force_limit: |u| limit (N) of the pca_atmd controller. If the linear run never exceeds it
            the linear result is exact; otherwise the case is re-run step by step with clipping.
        loop: the case's :func:`closed_loop`, if the caller built it already.
        interlock: the ATMD's interlock (what the phase_controller_node runs,
            :class:`pcatmd_control.law.interlock.InterlockSettings`); None = none. When it would act
            (or a slider reach its end stop), the case is re-run step by step.
        end_stop_m: the slider's end stops (m, :mod:`pcatmd_sim.plant.end_stop`); None = none.
    """
    xg = _ground_array(specimen, ground_accel)
    w_noise = _noise_array(noise, xg.size)
    if case not in CASES:
        raise PcatmdError(f"case: expected one of {', '.join(CASES)}, got {case!r}")
    _one_atmd(specimen, gains, case)
    r = simulate_atmds(specimen, xg, case, None if gains is None else (gains,), lqr_gain, w_noise[:, None],
                       force_limit, loop, interlock, end_stop_m)
    return one_atmd_response(r)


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


# The loops of the last simulate_all call, for the next record of the same run. Keyed on the
# specimen's identity (it is a frozen dataclass, and the entry holds it, so the id stays its own),
# the gains and K's bytes.
LAST_LOOPS: list[tuple[tuple, Specimen, dict[str, LinearLoop]]] = []


def _cached_loops(specimen: Specimen, gains: PhaseGains | None, lqr_gain: np.ndarray | None,
                  cases: tuple[str, ...]) -> dict[str, LinearLoop]:
    k = None if lqr_gain is None else np.asarray(lqr_gain, dtype=float)
    key = (id(specimen), None if gains is None else (float(gains.Ga), float(gains.ga)),
           None if k is None else (k.shape, k.tobytes()), cases)
    if LAST_LOOPS and LAST_LOOPS[0][0] == key and LAST_LOOPS[0][1] is specimen:
        return LAST_LOOPS[0][2]
    _one_atmd(specimen, gains, "passive")
    loops = closed_loops(specimen, None if gains is None else (gains,), lqr_gain, cases)
    LAST_LOOPS[:] = [(key, specimen, loops)]
    return loops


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
    """:func:`simulate_atmds_stepwise` (the sampled-data contract literally, one sample per
    iteration: :class:`IirFilter.step`, :meth:`PhaseControlLaw.force`, then the ZOH state update)
    of a one-ATMD specimen, as :class:`Response`."""
    xg = _ground_array(specimen, ground_accel)
    w_noise = _noise_array(noise, xg.size)
    if case not in CASES:
        raise PcatmdError(f"case: expected one of {', '.join(CASES)}, got {case!r}")
    _one_atmd(specimen, gains, case)
    r = simulate_atmds_stepwise(specimen, xg, case, None if gains is None else (gains,), lqr_gain,
                                w_noise[:, None], force_limit, interlock, end_stop_m)
    return one_atmd_response(r)
