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

:func:`simulate` (and ``_all``, ``_stepwise``) returns :class:`Response` for any number of ATMDs
(per-floor and per-ATMD columns; one ATMD is m = 1, its columns ``[:, 0]``). The output rows of
every loop are named by :class:`OutputRows`.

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
from pcatmd_control.errors import PcatmdError
from pcatmd_control.filter.iir_filter import IirFilter
from pcatmd_control.law.interlock import Interlock, InterlockSettings
from pcatmd_control.law.phase_control import PhaseControlLaw
from pcatmd_control.model.blas import blas_controller
from pcatmd_control.model.complete_model import PhaseGains
from pcatmd_control.model.state_space import StructureModel, bare_frame_model

from pcatmd_sim.plant.end_stop import EndStop
from pcatmd_sim.plant.sensor_noise import accelerometer_noise

CASES = ("uncontrolled", "passive", "pca_atmd", "lqr")
#: Largest state count propagated on one BLAS thread: the largest size at which one thread beats
#: both in every run of ``pcatmd benchmark offline`` (its ``blas_threads`` table, one thread /
#: both, medians) on a quiet 2-core machine; a busy machine favours one thread further up. The
#: specimen's loops have 6-16 states either way. docs/simulate.md has the figures.
BLAS_ONE_THREAD_MAX_STATES = 64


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


def _block(k: int, doc: str) -> property:
    """The slice of block ``k`` of :class:`OutputRows` (0-2: a row per floor, 3-7: a row per ATMD)."""

    def rows(self: OutputRows) -> slice:
        N, m = self.n_floors, self.n_atmds
        start = k * N if k < 3 else 3 * N + (k - 3) * m
        return slice(start, start + (N if k < 3 else m))

    return property(rows, doc=doc)


@dataclass(frozen=True)
class OutputRows:
    """The named rows of a loop's output ``y = C x + D w`` (:class:`LinearLoop`) for N floors and
    m ATMDs: three blocks of N (floor 1..N) then five blocks of m (ATMD 0..m-1). Each name is a
    slice of its whole block; the ``*_row`` methods give the row of floor f (1..N) or ATMD i."""

    n_floors: int
    n_atmds: int

    disp = _block(0, "Floor displacements relative to the base (m).")
    vel = _block(1, "Floor velocities relative to the base (m/s).")
    acc = _block(2, "True absolute floor accelerations (m/s²).")
    stroke = _block(3, "ATMD strokes ``x_d - x_j`` (m).")
    rel_velocity = _block(4, "ATMD slider velocities relative to their floors (m/s).")
    force = _block(5, "Commanded forces u (N).")
    measured = _block(6, "Accelerometer samples a[k] incl. noise (m/s²).")
    filtered = _block(7, "Filtered accelerations y_f[k] (m/s²).")

    @property
    def size(self) -> int:
        """Rows of C: ``3 N + 5 m``."""
        return 3 * self.n_floors + 5 * self.n_atmds

    def acc_row(self, floor: int) -> int:
        """The row of floor ``floor``'s (1..N) absolute acceleration."""
        return self.acc.start + floor - 1

    def stroke_row(self, i: int) -> int:
        """The row of ATMD i's stroke."""
        return self.stroke.start + i

    def force_row(self, i: int) -> int:
        """The row of ATMD i's commanded force."""
        return self.force.start + i

    def measured_row(self, i: int) -> int:
        """The row of ATMD i's accelerometer sample."""
        return self.measured.start + i

    def filtered_row(self, i: int) -> int:
        """The row of ATMD i's filtered acceleration."""
        return self.filtered.start + i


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
    process started with one, as ``pcatmd simulate`` does); the previous setting afterwards.
    A campaign worker (``PCATMD_BLAS_THREADS=1``, :mod:`pcatmd_sim.plant.workers`) always keeps
    one: the other cores run the other workers."""
    limit = BLAS_ONE_THREAD_MAX_STATES if max_states is None else max_states
    ctl = blas_controller()
    if ctl is None:
        yield
        return
    if n_states <= limit or os.environ.get("PCATMD_BLAS_THREADS") == "1":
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
class Response:
    """Time history of one case with m >= 1 ATMDs (one ATMD is m = 1: its columns are ``[:, 0]``).
    Per-floor arrays are ``(n_samples, N)`` with columns floor 1..N (bottom-up, as a table is
    read; column ``N-1`` is the roof); per-ATMD arrays are ``(n_samples, m)``, columns in the
    specimen's ATMD order.

    Attributes:
        case: one of :data:`CASES`.
        dt: sample time (s).
        t: ``k·dt`` (s).
        ground_accel: ẍg[k] (m/s²).
        floors: ATMD i's floor is ``floors[i]``.
        roof_abs_accel: true absolute roof acceleration at t_k (m/s², no noise).
        floor_disp, floor_vel: relative to the base (m, m/s).
        floor_abs_accel: true absolute acceleration of every floor (m/s²).
        drift: inter-storey drift ``x_i - x_{i-1}`` (x_0 = base), storeys 1..N (m).
        stroke: per ATMD, stroke ``x_d - x_j`` (m); zeros when uncontrolled.
        rel_velocity: per ATMD, slider velocity relative to its floor (m/s).
        force: per ATMD, commanded control force u[k] (N), held over [t_k, t_k+1).
        measured_accel: per ATMD, accelerometer sample a[k] incl. noise (m/s²), pca_atmd only.
        filtered_accel: per ATMD, y_f[k] (m/s²), pca_atmd only.
        saturated_samples: per ATMD, samples at which |u_i| hit the force limit.
        applied_force: per ATMD (N), the u the plant applied over [t_k, t_k+1) -- read from a
            run's bag (``atmd/joint_states`` effort), or offline the command clipped where the
            motor saturated (``saturate``); None where it is ``force``.
        motor_force: per ATMD, force the motor delivers to the slider over [t_k, t_k+1) (N), incl.
            the virtual spring and damper (:func:`pcatmd_sim.plant.metrics.motor_force`); None when
            not known.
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
    motor_force: np.ndarray | None = None
    interlock: tuple[dict, ...] = ()
    end_stop: dict | None = None

    @property
    def n_atmds(self) -> int:
        """m, the number of ATMDs (per-ATMD columns)."""
        return len(self.floors)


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
    rows = OutputRows(N, m)
    C = np.zeros((rows.size, nx))
    for f in range(1, N + 1):
        i = N - f  # bare-frame order is top floor first
        C[rows.disp.start + f - 1, i] = 1.0
        C[rows.vel.start + f - 1, N + i] = 1.0
        C[rows.acc_row(f)] = cont.A[N + i]  # relative + ẍg: the ground term cancels
    return LinearLoop("uncontrolled", disc.Ad, B, C, np.zeros((rows.size, 1 + m)), N)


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
    rows = OutputRows(N, m)
    C = np.zeros((rows.size, nx))
    D = np.zeros((rows.size, nw))
    C[rows.disp, :ns] = disp
    C[rows.vel, :ns] = vel
    C[rows.acc, :ns] = acc_z
    C[rows.acc, iu] = acc_u
    C[rows.stroke, :ns] = [sm.stroke_row(i) for i in range(m)]
    C[rows.rel_velocity, :ns] = [sm.relative_velocity_row(i) for i in range(m)]
    C[rows.force], D[rows.force] = u_x, u_w
    if pca:
        C[rows.measured], D[rows.measured] = meas_x, meas_w
        C[rows.filtered], D[rows.filtered] = filt_x, filt_w
    return LinearLoop(case, A, B, C, D, N)


def closed_loops(specimen: Specimen, gains: Sequence[PhaseGains] | None, lqr_gain: np.ndarray | None,
                       cases: tuple[str, ...] = CASES) -> dict[str, LinearLoop]:
    """The loops of ``cases`` with one structure model for all (``lqr`` skipped without K)."""
    sm = specimen.structure_model()
    return {c: closed_loop(specimen, c, gains, lqr_gain, sm) for c in cases
            if not (c == "lqr" and lqr_gain is None)}


def _atmds_response(case: str, dt: float, xg: np.ndarray, Y: np.ndarray, N: int, floors: tuple[int, ...],
                    saturated: tuple[int, ...] = ()) -> Response:
    m = len(floors)
    rows = OutputRows(N, m)
    disp, vel, acc = Y[:, rows.disp], Y[:, rows.vel], Y[:, rows.acc]
    pca = case == "pca_atmd"
    return Response(
        case=case, dt=dt, t=np.arange(len(xg)) * dt, ground_accel=xg, floors=floors,
        roof_abs_accel=acc[:, N - 1].copy(), floor_disp=disp, floor_vel=vel, floor_abs_accel=acc,
        drift=np.diff(np.hstack([np.zeros((len(xg), 1)), disp]), axis=1),
        stroke=Y[:, rows.stroke].copy(), rel_velocity=Y[:, rows.rel_velocity].copy(),
        force=Y[:, rows.force].copy(),
        measured_accel=Y[:, rows.measured].copy() if pca else None,
        filtered_accel=Y[:, rows.filtered].copy() if pca else None,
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


def interlock_acts(resp: Response, settings: tuple[InterlockSettings, ...] | None,
                   end_stop_m: float | None) -> bool:
    """Would an interlock or an end stop act on this linear run (then it is not exact)?"""
    if end_stop_m is not None and resp.case != "uncontrolled" and np.any(np.abs(resp.stroke) > end_stop_m):
        return True
    if settings is None or resp.case != "pca_atmd":
        return False
    return any(s.acts_on(resp.force[:, i], resp.stroke[:, i], resp.rel_velocity[:, i],
                         resp.filtered_accel[:, i]) for i, s in enumerate(settings))


def simulate(specimen: Specimen, ground_accel: object, case: str,
             gains: Sequence[PhaseGains] | PhaseGains | None = None, lqr_gain: np.ndarray | None = None,
             noise: np.ndarray | None = None, force_limit: float = math.inf,
             loop: LinearLoop | None = None,
             interlock: InterlockSettings | Sequence[InterlockSettings] | None = None,
             end_stop_m: float | None = None, saturate: Sequence[float] | None = None) -> Response:
    """One case under a ground acceleration sampled at ``specimen.dt`` (m/s²), for m >= 1 ATMDs.

    Args:
        gains: Eq. 12's ``(Ga, ga)`` per ATMD (one PhaseGains stands for a one-ATMD specimen's),
            for ``pca_atmd``.
        lqr_gain: K (m × n_s), ``u = -K z_s``, for ``lqr``.
        noise: ``(n, m)`` accelerometer noise (m/s²; a 1-D array for m = 1), e.g.
            :func:`atmds_noise`; only ``pca_atmd`` measures.
        force_limit: |u_i| limit (N) of every PCA-ATMD controller. If the linear run never exceeds
            it the linear result is exact; otherwise the case is re-run step by step with clipping.
        loop: the case's :func:`closed_loop`, if already built.
        interlock: each ATMD's interlock (:class:`pcatmd_control.law.interlock.InterlockSettings`, one
            for all or one per ATMD), what the phase_controller_node runs; None = none. An
            interlock that would act (or a slider reaching its end stop) re-runs the case step by step.
        end_stop_m: the sliders' end stops (m, :mod:`pcatmd_sim.plant.end_stop`); None = none.
        saturate: each ATMD's motor force limit F_i (N, inf = none): the motor cannot make more, so
            the plant applies ``u_i`` clipped so that ``|u_i + kd_i·s_i + cd_i·ṡ_i| <= F_i`` in
            every controlled case (the whole force alone: the ROS plant's
            :func:`pcatmd_control.law.interlock.clamp_motor_force` also bounds |u_i|, which differs only
            when the spring and damper alone need more than 2·F_i); a linear run that
            stays within it is exact, else the case is re-run step by step and ``applied_force``
            holds what the plant applied. None = no saturation.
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
            resp, settings, end_stop_m) or motor_saturates(ms, resp, saturate):
        return simulate_stepwise(ms, xg, case, gains, lqr_gain, W_noise, force_limit, settings, end_stop_m,
                                 saturate)
    if settings is not None and case == "pca_atmd":
        resp = replace(resp, interlock=tuple(dict(Interlock(s).status(), trip_k=None) for s in settings))
    return resp


def motor_saturates(specimen: Specimen, resp: Response, saturate: Sequence[float] | None) -> bool:
    """Would a motor of limit ``saturate[i]`` (N) saturate on this linear run (whole force
    ``u + kd·s + cd·ṡ`` beyond it)?"""
    if saturate is None or resp.case == "uncontrolled":
        return False
    for i, a in enumerate(specimen.system.atmds):
        f = resp.force[:, i] + a.stiffness * resp.stroke[:, i] + a.damping * resp.rel_velocity[:, i]
        if np.any(np.abs(f) > float(saturate[i])):
            return True
    return False


def simulate_all(specimen: Specimen, ground_accel: object, gains: Sequence[PhaseGains] | PhaseGains | None,
                 lqr_gain: np.ndarray | None, noise: np.ndarray | None = None,
                 force_limit: float = math.inf, cases: tuple[str, ...] = CASES,
                 interlock: InterlockSettings | Sequence[InterlockSettings] | None = None,
                 end_stop_m: float | None = None, loops: dict[str, LinearLoop] | None = None,
                 saturate: Sequence[float] | None = None) -> dict[str, Response]:
    """Every case of ``cases`` under one record (``lqr`` skipped when ``lqr_gain`` is None);
    ``saturate`` as :func:`simulate`.

    The closed loops depend on the specimen, the gains and K only: ``loops`` from
    :func:`closed_loops` builds them once for many records; without it they are built here."""
    run = tuple(c for c in cases if not (c == "lqr" and lqr_gain is None))
    bad = [c for c in run if c not in CASES]
    if bad:
        raise PcatmdError(f"case: expected one of {', '.join(CASES)}, got {bad[0]!r}")
    xg = _ground_array(specimen, ground_accel)
    if loops is None:
        needs_gains = "pca_atmd" in run and gains is None
        # Built per call: the loops cost about 2 ms against 0.1-0.3 s of simulation per record
        # (measured on the paper specimen and the 3-ATMD building), so no memo is kept.
        g = None if gains is None else _gains_tuple(gains, specimen.n_atmds)
        loops = {} if needs_gains else closed_loops(specimen, g, lqr_gain, run)
    return {c: simulate(specimen, xg, c, gains, lqr_gain, noise, force_limit, loops.get(c), interlock,
                        end_stop_m, saturate) for c in run}


def run_loop(loop: LinearLoop, xg: np.ndarray, noise: np.ndarray, dt: float,
             floors: tuple[int, ...] | None = None) -> Response:
    """Vectorised run of a linear closed loop: ``noise`` ``(n, m)`` (1-D for m = 1, m/s²);
    ``floors`` the ATMDs' floors (default: one ATMD on the roof)."""
    W = np.column_stack([xg, noise])
    Y = propagate(loop.A, loop.B, W) @ loop.C.T + W @ loop.D.T
    floors = (loop.n_floors,) if floors is None else tuple(floors)
    return _atmds_response(loop.case, dt, xg, Y, loop.n_floors, floors)


def simulate_stepwise(specimen: Specimen, ground_accel: object, case: str,
                      gains: Sequence[PhaseGains] | PhaseGains | None = None,
                      lqr_gain: np.ndarray | None = None, noise: np.ndarray | None = None,
                      force_limit: float = math.inf,
                      interlock: InterlockSettings | Sequence[InterlockSettings] | None = None,
                      end_stop_m: float | None = None, saturate: Sequence[float] | None = None) -> Response:
    """The contract of the module docstring literally, one sample per iteration (IirFilter.step,
    PhaseControlLaw.force and, when given, Interlock.command per ATMD: what the nodes do; then the
    motors' saturation ``saturate`` and the end stops); slow, handles the force limit, the
    interlocks, the saturation and the end stops. ``force`` is the command, ``applied_force``
    (with ``saturate``) what the plant applied."""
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
    rows = OutputRows(N, m)
    Y = np.zeros((n, rows.size))
    z = np.zeros(sm.n_states)
    u_prev = np.zeros(m)
    saturated = [0] * m
    applied = np.zeros((n, m)) if saturate is not None else None
    motors = [(float(a.stiffness), float(a.damping), float(saturate[i]))
              for i, a in enumerate(sm.system.atmds)] if saturate is not None else None
    for k in range(n):
        Y[k, rows.disp] = disp @ z
        Y[k, rows.vel] = vel @ z
        Y[k, rows.acc] = acc_z @ z + acc_u @ u_prev
        Y[k, rows.stroke] = strokes @ z
        v_rel = d_rv @ z
        Y[k, rows.rel_velocity] = v_rel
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
                    u[i] = locks[i].command(float(u[i]), float(Y[k, rows.stroke_row(i)]), float(v_rel[i]),
                                            y_f, k * ms.dt)
                    if locks[i].tripped and not was:
                        trip_k[i] = k
                Y[k, rows.measured_row(i)] = a
                Y[k, rows.filtered_row(i)] = y_f
        elif case == "lqr":
            # Row by row (a dot product each), as the one-ATMD loop did: m = 1 stays bit for bit.
            u = -np.array([float(K[i] @ z) for i in range(m)])
        Y[k, rows.force] = u
        if motors is not None:
            # The motor makes at most F_i of its whole force u + kd·s + cd·ṡ (Eq. 2's slider row):
            # the plant applies what it can, the command stays what the controller asked.
            u = u.copy()
            for i, (kd, cd, F) in enumerate(motors):
                w = kd * float(Y[k, rows.stroke_row(i)]) + cd * float(v_rel[i])
                u[i] = min(max(float(u[i]) + w, -F), F) - w
            applied[k] = u
        z = disc.Ad @ z + disc.Bd @ u + disc.Ed[:, 0] * xg[k]
        if stop is not None:
            z = stop.apply(z, k + 1)
        u_prev = u
    resp = _atmds_response(case, ms.dt, xg, Y, N, ms.floors, tuple(saturated))
    return replace(resp, applied_force=applied, interlock=() if locks is None else tuple(
                       dict(lk.status(), trip_k=tk) for lk, tk in zip(locks, trip_k, strict=True)),
                   end_stop=None if stop is None else stop.summary())


