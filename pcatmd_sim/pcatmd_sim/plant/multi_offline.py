"""Offline time-history simulator for a building with m >= 1 ATMDs (the N-ATMD twin of
:mod:`pcatmd_sim.plant.offline`, same four cases and the same sampled-data contract per ATMD).

Each ATMD i has its own accelerometer on its own floor, its own filter and its own Eq. 12 law; at
every sample k, with every ``u_j[-1] = 0`` and every filter at rest::

    a_i[k]     = C_sa,i z_s[k] + D_sa,i u[k-1] + noise_i[k]   # sees every ATMD's HELD force
    y_f,i[k]   = filter_i step on a_i[k]
    u_i[k]     = Ga_i·(v_rel,i[k] + ga_i·y_f,i[k])             # only its own signals (decentralised)
    z_s[k+1]   = Ad z_s[k] + Bd u[k] + Ed ẍg[k]

``lqr`` is the centralised baseline ``u[k] = -K z_s[k]`` (K m×n_s: every force sees every state);
``passive`` is every ATMD as a TMD (u = 0); ``uncontrolled`` has every slider locked to its floor.

Noise: ATMD i's accelerometer gets :func:`~pcatmd_sim.plant.sensor_noise.accelerometer_noise` with
seed ``seed + i`` (ATMD 0 the run's seed, so one ATMD here is the one-ATMD simulator's run).

Linear runs use :func:`pcatmd_sim.plant.offline.propagate` on ``x = [z_s; z_f,1..m; u[k-1]]``
driven by ``w = [ẍg; noise_1..m]``; a force limit that is reached re-runs the case step by step
(:func:`simulate_multi_stepwise`, the literal loop above, also the tests' reference).
Units: m, m/s, m/s², N, s.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
from pcatmd_control.complete_model import PhaseGains
from pcatmd_control.errors import PcatmdError
from pcatmd_control.iir_filter import IirFilter
from pcatmd_control.interlock import Interlock, InterlockSettings
from pcatmd_control.multi_specimen import as_multi
from pcatmd_control.phase_control import PhaseControlLaw
from pcatmd_control.specimen import Specimen
from pcatmd_control.state_space import StructureModel, bare_frame_model

from pcatmd_sim.plant.end_stop import EndStop
from pcatmd_sim.plant.offline import CASES, LinearLoop, _ground_array, _lqr_matrix, propagate
from pcatmd_sim.plant.sensor_noise import accelerometer_noise


@dataclass(frozen=True)
class MultiResponse:
    """Time history of one case with m ATMDs. Per-floor arrays are ``(n, N)``, columns floor 1..N;
    per-ATMD arrays are ``(n, m)``, columns in the specimen's ATMD order.

    Attributes:
        case, dt, t, ground_accel: as :class:`pcatmd_sim.plant.offline.Response`.
        floors: ATMD i's floor is ``floors[i]``.
        roof_abs_accel, floor_disp, floor_vel, floor_abs_accel, drift: as the one-ATMD Response.
        stroke, rel_velocity, force: per ATMD (m, m/s, N); zeros when uncontrolled.
        measured_accel, filtered_accel: per ATMD (m/s²), pca_atmd only.
        saturated_samples: per ATMD, samples at which |u_i| hit the force limit.
        applied_force: per ATMD (N), the force the plant applied over [t_k, t_k+1) -- read from
            a run's bag (``atmd/joint_states`` effort); None offline, where it is ``force``.
        interlock: per ATMD, :meth:`pcatmd_control.interlock.Interlock.status` at the end of the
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


def multi_uncontrolled_loop(specimen: Specimen) -> LinearLoop:
    """Every slider locked to its floor; outputs in the layout of :func:`multi_closed_loop`."""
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


def multi_closed_loop(specimen: Specimen, case: str, gains: Sequence[PhaseGains] | None = None,
                      lqr_gain: np.ndarray | None = None, sm: StructureModel | None = None) -> LinearLoop:
    """The linear closed loop of one case on ``x = [z_s; z_f,1..m; u[k-1]]``, ``w = [ẍg; noise_1..m]``.

    Output rows: floor displacements, velocities, absolute accelerations (N each, floor 1..N),
    then m rows each of stroke, relative velocity, force, measured and filtered acceleration
    (for m = 1 the layout of :class:`pcatmd_sim.plant.offline.LinearLoop`).
    """
    if case == "uncontrolled":
        return multi_uncontrolled_loop(specimen)
    if case not in CASES:
        raise PcatmdError(f"case: expected one of {', '.join(CASES)}, got {case!r}")
    ms = as_multi(specimen)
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


def multi_closed_loops(specimen: Specimen, gains: Sequence[PhaseGains] | None, lqr_gain: np.ndarray | None,
                       cases: tuple[str, ...] = CASES) -> dict[str, LinearLoop]:
    """The loops of ``cases`` with one structure model for all (``lqr`` skipped without K)."""
    sm = specimen.structure_model()
    return {c: multi_closed_loop(specimen, c, gains, lqr_gain, sm) for c in cases
            if not (c == "lqr" and lqr_gain is None)}


def _multi_response(case: str, dt: float, xg: np.ndarray, Y: np.ndarray, N: int, floors: tuple[int, ...],
                    saturated: tuple[int, ...] = ()) -> MultiResponse:
    m = len(floors)
    disp, vel, acc = Y[:, :N], Y[:, N:2 * N], Y[:, 2 * N:3 * N]
    r = 3 * N
    blk = [Y[:, r + j * m:r + (j + 1) * m].copy() for j in range(5)]
    pca = case == "pca_atmd"
    return MultiResponse(
        case=case, dt=dt, t=np.arange(len(xg)) * dt, ground_accel=xg, floors=floors,
        roof_abs_accel=acc[:, N - 1].copy(), floor_disp=disp, floor_vel=vel, floor_abs_accel=acc,
        drift=np.diff(np.hstack([np.zeros((len(xg), 1)), disp]), axis=1),
        stroke=blk[0], rel_velocity=blk[1], force=blk[2],
        measured_accel=blk[3] if pca else None, filtered_accel=blk[4] if pca else None,
        saturated_samples=saturated or (0,) * m,
    )


def multi_noise(n_samples: int, m: int, std: float, seed: int | None) -> np.ndarray:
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


def interlock_acts(resp: MultiResponse, settings: tuple[InterlockSettings, ...] | None,
                   end_stop_m: float | None) -> bool:
    """Would an interlock or an end stop act on this linear run (then it is not exact)?"""
    if end_stop_m is not None and resp.case != "uncontrolled" and np.any(np.abs(resp.stroke) > end_stop_m):
        return True
    if settings is None or resp.case != "pca_atmd":
        return False
    return any(s.acts_on(resp.force[:, i], resp.stroke[:, i], resp.rel_velocity[:, i],
                         resp.filtered_accel[:, i]) for i, s in enumerate(settings))


def simulate_multi(specimen: Specimen, ground_accel: object, case: str,
                   gains: Sequence[PhaseGains] | None = None, lqr_gain: np.ndarray | None = None,
                   noise: np.ndarray | None = None, force_limit: float = math.inf,
                   loop: LinearLoop | None = None,
                   interlock: InterlockSettings | Sequence[InterlockSettings] | None = None,
                   end_stop_m: float | None = None) -> MultiResponse:
    """One case under a ground acceleration sampled at ``specimen.dt`` (m/s²).

    Args:
        gains: one ``(Ga, ga)`` per ATMD, for ``pca_atmd``.
        lqr_gain: K (m × n_s), ``u = -K z_s``, for ``lqr``.
        noise: ``(n, m)`` accelerometer noise (m/s²), e.g. :func:`multi_noise`; pca_atmd only.
        force_limit: |u_i| limit (N) of every PCA-ATMD controller (reached: re-run step by step).
        loop: the case's :func:`multi_closed_loop`, if already built.
        interlock: each ATMD's interlock (:class:`pcatmd_control.interlock.InterlockSettings`, one
            for all or one per ATMD), what the phase_controller_node runs; None = none. An
            interlock that would act re-runs the case step by step.
        end_stop_m: the sliders' end stops (m, :mod:`pcatmd_sim.plant.end_stop`); None = none.
    """
    ms = as_multi(specimen)
    xg = _ground_array(ms, ground_accel)
    W_noise = _noise_matrix(noise, xg.size, ms.n_atmds)
    if case not in CASES:
        raise PcatmdError(f"case: expected one of {', '.join(CASES)}, got {case!r}")
    if not force_limit > 0:
        raise PcatmdError(f"force_limit: must be > 0 N, got {force_limit}")
    if loop is None or loop.case != case:
        loop = multi_closed_loop(ms, case, gains, lqr_gain)
    W = np.column_stack([xg, W_noise])
    Y = propagate(loop.A, loop.B, W) @ loop.C.T + W @ loop.D.T
    resp = _multi_response(case, ms.dt, xg, Y, loop.n_floors, ms.floors)
    settings = _interlocks(interlock, ms.n_atmds)
    if (case == "pca_atmd" and np.max(np.abs(resp.force)) > force_limit) or interlock_acts(
            resp, settings, end_stop_m):
        return simulate_multi_stepwise(ms, xg, case, gains, lqr_gain, W_noise, force_limit, settings,
                                       end_stop_m)
    if settings is not None and case == "pca_atmd":
        resp = replace(resp, interlock=tuple(dict(Interlock(s).status(), trip_k=None) for s in settings))
    return resp


def simulate_multi_all(specimen: Specimen, ground_accel: object, gains: Sequence[PhaseGains] | None,
                       lqr_gain: np.ndarray | None, noise: np.ndarray | None = None,
                       force_limit: float = math.inf, cases: tuple[str, ...] = CASES,
                       loops: dict[str, LinearLoop] | None = None,
                       interlock: InterlockSettings | Sequence[InterlockSettings] | None = None,
                       end_stop_m: float | None = None) -> dict[str, MultiResponse]:
    """Every case of ``cases`` under one record (``lqr`` skipped when ``lqr_gain`` is None);
    ``loops`` from :func:`multi_closed_loops` to build them once for many records."""
    ms = as_multi(specimen)
    run = tuple(c for c in cases if not (c == "lqr" and lqr_gain is None))
    loops = loops if loops is not None else multi_closed_loops(ms, gains, lqr_gain, run)
    xg = _ground_array(ms, ground_accel)
    return {c: simulate_multi(ms, xg, c, gains, lqr_gain, noise, force_limit, loops.get(c), interlock,
                              end_stop_m) for c in run}


def simulate_multi_stepwise(specimen: Specimen, ground_accel: object, case: str,
                            gains: Sequence[PhaseGains] | None = None, lqr_gain: np.ndarray | None = None,
                            noise: np.ndarray | None = None, force_limit: float = math.inf,
                            interlock: InterlockSettings | Sequence[InterlockSettings] | None = None,
                            end_stop_m: float | None = None) -> MultiResponse:
    """The contract of the module docstring literally, one sample per iteration (IirFilter.step,
    PhaseControlLaw.force and, when given, Interlock.command per ATMD: what the nodes do; then the
    end stops); slow, handles the force limit, the interlocks and the end stops."""
    ms = as_multi(specimen)
    xg = _ground_array(ms, ground_accel)
    n, m = xg.size, ms.n_atmds
    W_noise = _noise_matrix(noise, n, m)
    if case == "uncontrolled":
        loop = multi_uncontrolled_loop(ms)
        z = np.zeros(loop.A.shape[0])
        Y = np.empty((n, loop.C.shape[0]))
        for k in range(n):
            Y[k] = loop.C @ z
            z = loop.A @ z + loop.B[:, 0] * xg[k]
        return _multi_response(case, ms.dt, xg, Y, loop.n_floors, ms.floors)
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
    resp = _multi_response(case, ms.dt, xg, Y, N, ms.floors, tuple(saturated))
    return replace(resp, interlock=() if locks is None else tuple(
                       dict(lk.status(), trip_k=tk) for lk, tk in zip(locks, trip_k, strict=True)),
                   end_stop=None if stop is None else stop.summary())

