"""The simulated shaking table: the specimen (frame + its ATMDs) on a uniaxial table playing a record.

A pure object (no rclpy): ``plant_node`` wraps it, the tests step it directly. It follows the
sampling contract of docs/topics.md exactly (the offline simulator's, see
:mod:`pcatmd_sim.plant.offline`): at sample k the state is ``z_s[k]``; the accelerometer reads
``C_sa z_s[k] + D_sa·u_applied[k-1] + noise[k]``; the command answering sample k is held over
``[t_k, t_k+1)`` and ``z_s[k+1] = Ad z_s[k] + Bd u_applied[k] + Ed ẍg[k]``.

Cases: ``uncontrolled`` (the slider locked to its floor: the bare frame with md on that floor),
``passive`` (u = 0: the motor's virtual spring and damper only) and ``pca_atmd``.

Actuator modes:

``force``
    The commanded force u (N) is applied, plus the slider's friction (below).
``servo_velocity``
    Sec. 4.3: the motor's own velocity loop (PI plus reference feed-forward, at ``substeps``
    inner steps per sample, 2 kHz by default) makes the slider track the reference velocity
    v_ref[k+1] (m/s) from the predictor. The mechanics are then the specimen with kd = cd = 0:
    the virtual spring and damper are whatever the tracked reference implies.

Friction (Coulomb + viscous) acts between slider and floor against the relative velocity. With
``b = -dᵀ`` (``u > 0`` decelerates the relative motion, building.py) it enters as ``+F(v_rel)``.
The Coulomb sign is regularised (``tanh(v/v_eps)``) so the discrete model does not chatter.

Encoder: 131,072 counts/rev on a 40 mm-lead ball screw -> 40e-3/131072 m per count (Sec. 4.1).

Hardware limits (``specimen.atmd.limits``, when given): every slider has its end stop at the
specimen's ``stroke_m`` (:class:`pcatmd_sim.plant.end_stop.EndStop`, the offline simulator's),
so a failed run stays finite and readable, and the motor cannot deliver more than
``motor_force_n``: in force mode the applied u is clamped so that the motor's whole force
``u + kd·stroke + cd·v_rel`` stays within it (:func:`pcatmd_control.law.interlock.clamp_motor_force`,
the controller's clamp: a command the controller clamped passes unchanged), in servo-velocity
mode the velocity loop's force is. Samples at the motor's limit are counted
(``motor_saturated_samples``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
from pcatmd_control.config.specimen import Specimen
from pcatmd_control.errors import ConfigError, PcatmdError
from pcatmd_control.law.interlock import clamp_motor_force
from pcatmd_control.law.velocity_predictor import VelocityPredictor
from pcatmd_control.model.building import Atmd, BuildingWithAtmds
from pcatmd_control.model.state_space import StructureModel, bare_frame_model

from pcatmd_sim.plant.end_stop import EndStop

CASES = ("uncontrolled", "passive", "pca_atmd")
ACTUATORS = ("force", "servo_velocity")
ENCODER_COUNTS_PER_REV = 131_072
BALL_SCREW_LEAD_M = 40e-3
ENCODER_RESOLUTION_M = BALL_SCREW_LEAD_M / ENCODER_COUNTS_PER_REV


@dataclass(frozen=True)
class Friction:
    """Slider friction ``F(v) = Fc·tanh(v/v_eps) + cv·v`` (N), opposing the relative motion.

    Attributes:
        coulomb_n: Fc (N).
        viscous_n_s_per_m: cv (N·s/m).
        smoothing_m_per_s: v_eps (m/s), width of the regularised sign.
    """

    coulomb_n: float = 0.0
    viscous_n_s_per_m: float = 0.0
    smoothing_m_per_s: float = 1e-3

    def __post_init__(self) -> None:
        for name in ("coulomb_n", "viscous_n_s_per_m"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ConfigError(f"friction.{name}: must be >= 0, got {v}")
        if not (math.isfinite(self.smoothing_m_per_s) and self.smoothing_m_per_s > 0):
            raise ConfigError(f"friction.smoothing_m_per_s: must be > 0 m/s, got {self.smoothing_m_per_s}")

    def force(self, v_rel: float) -> float:
        return self.coulomb_n * math.tanh(v_rel / self.smoothing_m_per_s) + self.viscous_n_s_per_m * v_rel


#: Default friction when friction is switched on: a small ball-screw slider (Fc ≈ 2 N, cv ≈ 5 N·s/m,
#: an assumption -- the paper gives no friction figures).
DEFAULT_FRICTION = Friction(coulomb_n=2.0, viscous_n_s_per_m=5.0)


@dataclass(frozen=True)
class ServoLoop:
    """The motor driver's velocity loop (servo-velocity mode).

    Attributes:
        bandwidth_hz: proportional gain ``kp = m·2π·f`` on the moving mass m = md + mi.
        integral_hz: ``ki = kp·2π·f_i``.
        substeps: inner steps per control sample (10 at Δt = 5 ms -> 2 kHz).
    """

    bandwidth_hz: float = 80.0
    integral_hz: float = 10.0
    substeps: int = 10

    def __post_init__(self) -> None:
        if not (self.bandwidth_hz > 0 and self.integral_hz >= 0):
            raise ConfigError("servo.bandwidth_hz must be > 0 and servo.integral_hz >= 0")
        if int(self.substeps) < 1:
            raise ConfigError(f"servo.substeps: must be >= 1, got {self.substeps}")


@dataclass
class Sample:
    """What the plant shows at sample k (SI units). ``measured_*`` are the sensor values, the
    rest is ground truth. Per-floor arrays are floor 1..N (bottom-up). The scalar ATMD fields are
    ATMD 0's; the ``*s`` arrays hold every ATMD's, in the specimen's order (m >= 1)."""

    k: int
    t: float
    ground_accel: float
    measured_accel: float
    stroke: float
    rel_velocity: float
    applied_force: float
    floor_disp: np.ndarray
    floor_vel: np.ndarray
    floor_abs_accel: np.ndarray
    true_stroke: float
    true_rel_velocity: float
    measured_accels: np.ndarray | None = None
    strokes: np.ndarray | None = None
    rel_velocities: np.ndarray | None = None
    applied_forces: np.ndarray | None = None
    true_strokes: np.ndarray | None = None
    true_rel_velocities: np.ndarray | None = None


def _cols_times(M: np.ndarray, u: np.ndarray) -> np.ndarray:
    """``M @ u`` as a sum of scaled columns, column 0 first: with one ATMD this is exactly the
    one-column product ``M[:, 0] * u[0]`` the one-ATMD plant always computed (same rounding)."""
    out = M[:, 0] * u[0]
    for i in range(1, M.shape[1]):
        out = out + M[:, i] * u[i]
    return out


class ShakingTablePlant:
    """The discrete plant, one sample at a time, with m >= 1 ATMDs.

    Args:
        specimen: the set-up (one ATMD, or a :class:`~pcatmd_control.config.specimen.Specimen`
            with several: each ATMD has its own accelerometer on its own floor and takes its own
            command).
        ground_accel: ẍg[k] (m/s²) sampled at ``specimen.dt``.
        case: ``uncontrolled`` | ``passive`` | ``pca_atmd``.
        actuator: ``force`` | ``servo_velocity``.
        noise: accelerometer noise per sample (m/s²), from
            :func:`pcatmd_sim.plant.sensor_noise.accelerometer_noise`; ``(n,)`` for one ATMD,
            ``(n, m)`` for m; None = none.
        friction: slider friction (every slider), None = none.
        quantize: encoder quantisation of the stroke and velocity.
        servo: the motor velocity loop (servo_velocity mode; every ATMD has its own).
        end_stop_m: the sliders' end stops (m); None = the specimen's ``stroke_m`` (none if it
            gives none); ``inf`` = none.
        motor_force_limit_n: the motors' force limit (N); None = the specimen's
            ``motor_force_n`` (none if it gives none); ``inf`` = none.
    """

    def __init__(
        self,
        specimen: Specimen,
        ground_accel: np.ndarray,
        case: str = "pca_atmd",
        actuator: str = "force",
        noise: np.ndarray | None = None,
        friction: Friction | None = None,
        quantize: bool = False,
        servo: ServoLoop | None = None,
        end_stop_m: float | None = None,
        motor_force_limit_n: float | None = None,
    ) -> None:
        if case not in CASES:
            raise PcatmdError(f"case: expected one of {', '.join(CASES)}, got {case!r}")
        if actuator not in ACTUATORS:
            raise PcatmdError(f"actuator: expected one of {', '.join(ACTUATORS)}, got {actuator!r}")
        if len(specimen.system.atmds) < 1:
            raise PcatmdError("specimen: the shaking-table plant needs at least one ATMD")
        xg = np.asarray(ground_accel, dtype=float)
        if xg.ndim != 1 or xg.size < 2 or not np.all(np.isfinite(xg)):
            raise PcatmdError("ground_accel: expected a finite 1-D array of >= 2 samples (m/s²)")
        self.specimen = specimen
        self.case = case
        self.actuator = actuator if case != "uncontrolled" else "force"
        self.dt = specimen.dt
        self.xg = xg
        self.n_samples = xg.size
        self.atmds: tuple[Atmd, ...] = tuple(specimen.system.atmds)
        self.m = m = len(self.atmds)
        if noise is None:
            noise = np.zeros((xg.size, m))
        noise = np.asarray(noise, dtype=float)
        if noise.ndim == 1 and m == 1:
            noise = noise[:, None]
        if noise.shape != (xg.size, m):
            raise PcatmdError(f"noise: expected {xg.size} samples" + (f" x {m} ATMDs" if m > 1 else "")
                              + f", got shape {noise.shape}")
        self.noise = noise
        self.friction = friction
        self.quantize = bool(quantize)
        self.servo = servo or ServoLoop()
        self.atmd: Atmd = self.atmds[0]
        self.n_floors = specimen.system.building.n_floors
        self.predictors = tuple(VelocityPredictor(a, self.dt) for a in self.atmds)
        self.predictor = self.predictors[0]
        self.k = 0
        self.u_held = np.zeros(m)  # force acting just before t_k (N): what the accelerometers see
        self.u_mean = np.zeros(m)  # force averaged over the last step (N): JointState effort
        self.v_ref = np.zeros(m)  # reference tracked over the last step (m/s)
        self._integ = np.zeros(m)
        # Each ATMD's own limits (specimen.atmd.limits, or specimen.atmds.<name>.limits).
        per_atmd = getattr(specimen, "atmd_limits", None) or (specimen.limits,) * m
        if end_stop_m is None:
            strokes = [x.stroke_m for x in per_atmd if getattr(x, "stroke_m", None) is not None]
            end_stop_m = min(strokes) if strokes else None  # one travel for all: the shortest guide
        if motor_force_limit_n is None:
            forces = [getattr(x, "motor_force_n", None) for x in per_atmd]
        else:
            forces = [motor_force_limit_n] * m
        self.motor_force_limits = np.array([math.inf if f is None else float(f) for f in forces])
        if not np.all(self.motor_force_limits > 0):
            raise PcatmdError(f"motor_force_limit_n: must be > 0 N, got {motor_force_limit_n}")
        #: The smallest of them (N), for the health report.
        self.motor_force_limit = float(np.min(self.motor_force_limits))
        self.end_stop = None if case == "uncontrolled" else EndStop.for_system(specimen.system, end_stop_m)
        self.motor_saturated_samples = np.zeros(m, dtype=int)
        self._build()

    # --- models ---------------------------------------------------------------------------
    def _build(self) -> None:
        N, m = self.n_floors, self.m
        if self.case == "uncontrolled":
            frame = self.specimen.system.with_atmds_locked()
            cont, disc = bare_frame_model(frame, self.dt)
            self._Ad, self._Bd, self._Ed = disc.Ad, np.zeros((disc.Ad.shape[0], m)), disc.Ed[:, 0]
            # State [x (top-down); ẋ]: floor f sits at index N - f.
            idx = [N - f for f in range(1, N + 1)]
            self._disp = np.eye(2 * N)[idx]
            self._vel = np.eye(2 * N)[[N + i for i in idx]]
            self._acc_z = self._vel @ cont.A
            self._acc_u = np.zeros((N, m))
            self._stroke = np.zeros((m, 2 * N))
            self._rv = np.zeros((m, 2 * N))
            self._c_sa = np.vstack([self._acc_z[a.floor - 1] for a in self.atmds])
            self._d_sa = np.zeros((m, m))
            self.z = np.zeros(2 * N)
            return
        sm = self.specimen.structure_model()
        self._set_rows(sm)
        d = sm.discrete
        self._Ad, self._Bd, self._Ed = d.Ad, d.Bd, d.Ed[:, 0]
        if self.actuator == "servo_velocity":
            # The motors make the springs and dampers: the mechanics have kd = cd = 0.
            bare = tuple(replace(a, stiffness=0.0, damping=0.0) for a in self.atmds)
            system = BuildingWithAtmds(self.specimen.system.building, bare)
            h = self.dt / int(self.servo.substeps)
            inner = StructureModel.build(system, h)
            self._set_rows(inner)
            di = inner.discrete
            self._Ad, self._Bd, self._Ed = di.Ad, di.Bd, di.Ed[:, 0]
            mass = np.array([a.moving_mass for a in self.atmds])
            self._kp = mass * 2 * math.pi * self.servo.bandwidth_hz
            self._ki = self._kp * 2 * math.pi * self.servo.integral_hz
            self._h = h
        self.z = np.zeros(sm.n_states)

    def _set_rows(self, sm: StructureModel) -> None:
        floors = range(1, self.n_floors + 1)
        self._disp = np.vstack([sm.displacement_row(f) for f in floors])
        self._vel = np.vstack([sm.velocity_row(f) for f in floors])
        acc = [sm.absolute_acceleration(f) for f in floors]
        self._acc_z = np.vstack([a[0] for a in acc])
        self._acc_u = np.vstack([np.atleast_1d(a[1]).astype(float) for a in acc])
        self._stroke = np.vstack([sm.stroke_row(i) for i in range(self.m)])
        self._rv = np.vstack([sm.relative_velocity_row(i) for i in range(self.m)])
        rows = [sm.absolute_acceleration(a.floor) for a in self.atmds]
        self._c_sa = np.vstack([c for c, _ in rows])
        self._d_sa = np.vstack([np.atleast_1d(d).astype(float) for _, d in rows])

    # --- sampling -------------------------------------------------------------------------
    @property
    def done(self) -> bool:
        return self.k >= self.n_samples

    def _quantize(self, stroke: float, v: float) -> tuple[float, float]:
        if not self.quantize:
            return stroke, v
        q = ENCODER_RESOLUTION_M
        # The drive's velocity is counts per sample: resolution q/Δt.
        return round(stroke / q) * q, round(v * self.dt / q) * q / self.dt

    def sample(self) -> Sample:
        """The sensors and the ground truth at the current sample k (does not advance)."""
        if self.done:
            raise PcatmdError(f"plant: the record has {self.n_samples} samples; nothing at k={self.k}")
        z, k = self.z, self.k
        acc = self._acc_z @ z + _cols_times(self._acc_u, self.u_held)
        strokes = self._stroke @ z
        vels = self._rv @ z
        # Each accelerometer sees every ATMD's held force (D_sa has a column per ATMD).
        meas = self._c_sa @ z + _cols_times(self._d_sa, self.u_held) + self.noise[k]
        s_ms, v_ms = strokes, vels
        if self.quantize:
            q = np.array([self._quantize(float(a), float(b)) for a, b in zip(strokes, vels, strict=True)])
            s_ms, v_ms = q[:, 0], q[:, 1]
        return Sample(
            k=k, t=k * self.dt, ground_accel=float(self.xg[k]), measured_accel=float(meas[0]),
            stroke=float(s_ms[0]), rel_velocity=float(v_ms[0]), applied_force=float(self.u_mean[0]),
            floor_disp=self._disp @ z, floor_vel=self._vel @ z, floor_abs_accel=acc,
            true_stroke=float(strokes[0]), true_rel_velocity=float(vels[0]),
            measured_accels=meas, strokes=s_ms, rel_velocities=v_ms, applied_forces=self.u_mean,
            true_strokes=strokes, true_rel_velocities=vels,
        )

    def passive_command(self, sample: Sample, i: int = 0) -> float:
        """ATMD i's command as a passive TMD (the fail-safe): u = 0 in force mode; in servo mode
        the reference velocity Eq. 18 predicts with u = 0 (virtual spring and damper only)."""
        if self.actuator == "force":
            return 0.0
        if sample.strokes is None:
            _, v = self.predictors[i].predict(sample.stroke, sample.rel_velocity, 0.0, sample.measured_accel)
            return v
        _, v = self.predictors[i].predict(float(sample.strokes[i]), float(sample.rel_velocities[i]), 0.0,
                                          float(sample.measured_accels[i]))
        return v

    def advance(self, command: float | Sequence[float]) -> None:
        """Hold ``command`` over ``[t_k, t_k+1)`` and move to sample k+1.

        ``command`` (one per ATMD; a float for one ATMD) is u[k] (N) in force mode and v_ref[k+1]
        (m/s) in servo-velocity mode; it is ignored when uncontrolled (sliders locked) and for the
        passive case in force mode (u = 0).
        """
        if self.done:
            raise PcatmdError("plant: the record is over")
        # Plain floats: this runs once per sample in the plant node (a few µs matter in lock-step).
        scalar = isinstance(command, int | float | np.floating)
        cmd = [float(command)] if scalar else [float(c) for c in command]
        if len(cmd) != self.m:
            raise PcatmdError(f"command: expected {self.m} value(s) (one per ATMD), got {len(cmd)}")
        for c in cmd:
            if not math.isfinite(c):
                raise PcatmdError(f"command: must be finite, got {c}")
        xg = float(self.xg[self.k])
        if self.case == "uncontrolled":
            self.z = self._Ad @ self.z + self._Ed * xg
        elif self.actuator == "force":
            u = [0.0] * self.m if self.case == "passive" else cmd
            Fs = self.motor_force_limits
            if np.any(np.isfinite(Fs)):
                # The stroke and velocity exactly as sample() computes them (what the controller
                # got): a command it clamped is not changed here.
                strokes, vels = self._stroke @ self.z, self._rv @ self.z
                u = list(u)
                for i, a in enumerate(self.atmds):
                    u[i], sat = clamp_motor_force(u[i], float(strokes[i]), float(vels[i]), a.stiffness,
                                                  a.damping, float(Fs[i]))
                    self.motor_saturated_samples[i] += sat
            if self.friction is not None:
                u = [u[i] + self.friction.force(float(self._rv[i] @ self.z)) for i in range(self.m)]
            bu = self._Bd[:, 0] * u[0]  # column 0 first: with one ATMD the one-ATMD plant's Bd·u
            for i in range(1, self.m):
                bu = bu + self._Bd[:, i] * u[i]
            self.z = self._Ad @ self.z + bu + self._Ed * xg
            if self.end_stop is not None:
                self.z = self.end_stop.apply(self.z, self.k + 1)
            # Replaced, never changed in place: a Sample may hold them.
            self.u_held = self.u_mean = np.array(u)
        else:
            self._servo_step(np.array(cmd), xg)
        self.k += 1

    def _servo_step(self, v_target: np.ndarray, xg: float) -> None:
        n, m = int(self.servo.substeps), self.m
        mass = np.array([a.moving_mass for a in self.atmds])
        v0 = self.v_ref
        # Feed-forward of the reference's acceleration: u > 0 decelerates the relative motion.
        u_ff = -mass * (v_target - v0) / self.dt
        total = np.zeros(m)
        u = np.zeros(m)
        Fs = self.motor_force_limits
        saturated = np.zeros(m, dtype=bool)
        for j in range(1, n + 1):
            u = np.empty(m)
            for i in range(m):
                r = v0[i] + (v_target[i] - v0[i]) * j / n
                e = r - float(self._rv[i] @ self.z)
                self._integ[i] += e * self._h
                u[i] = u_ff[i] - self._kp[i] * e - self._ki[i] * self._integ[i]
                if abs(u[i]) > Fs[i]:  # the motor loop's force is the motor's whole force
                    u[i] = math.copysign(float(Fs[i]), u[i])
                    saturated[i] = True
                if self.friction is not None:
                    u[i] += self.friction.force(float(self._rv[i] @ self.z))
            self.z = self._Ad @ self.z + _cols_times(self._Bd, u) + self._Ed * xg
            if self.end_stop is not None:
                self.z = self.end_stop.apply(self.z, self.k + 1)
            total += u
        self.motor_saturated_samples += saturated
        self.u_held = u
        self.u_mean = total / n
        self.v_ref = np.array(v_target, dtype=float)
