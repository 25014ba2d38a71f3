"""The ATMD's interlocks: what keeps a run inside what the hardware can do. Pure (no rclpy): the
phase_controller_node, the shaking-table plant and the offline simulator all call these objects,
so a lock-step ROS run and the offline simulator take the same decisions at the same samples.

Four guards, per ATMD, on by default:

* **Motor force clamp.** The motor makes the active force u *and* the virtual spring and damper
  (Sec. 4.2): its whole force is ``f = u + kd·stroke + cd·v_rel`` (N, the sign convention of u,
  :func:`pcatmd_sim.plant.metrics.motor_force`). The command is clamped so that ``|f| <= F`` and
  ``|u| <= F`` (F = ``force_limit_n``, the specimen's ``motor_force_n`` unless asked otherwise):
  ``u ∈ [max(-F, -F - w), min(F, F - w)]`` with ``w = kd·stroke + cd·v_rel``. Clamped samples
  are counted.
* **Stroke interlock.** ``|stroke| >= trip_fraction · stroke_m`` (90 % by default) puts the ATMD
  in its safe state, the passive TMD (u = 0: the virtual spring and damper stay), latched until
  :meth:`Interlock.rearm`.
* **Divergence detector.** A command (before the clamp) beyond ``command_bound_n`` or a measured
  (filtered) acceleration beyond ``accel_bound_m_s2``, or either not finite: the same safe state.
  The bounds are physical: no healthy run of a 200 N motor asks for ten times its force, and the
  frame's floors do not reach 5 g. An unstable loop that the clamp holds at the motor's limit (a
  limit cycle, e.g. under command delay) never grows past them, so the command held at the clamp
  for more than ``SATURATION_FRACTION`` of the last ``SATURATION_WINDOW`` samples trips too.
* **Deadline guard** (:class:`DeadlineGuard`, real time only): more than ``max_fraction`` of the
  last ``window`` samples without a command in time means the loop runs with extra delay, which
  the gains may not tolerate (a held command is one more sample of delay): the same safe state.

Units: N, m, m/s, m/s², s.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import Any

from pcatmd_control.errors import ConfigError

#: Stroke interlock level, as a fraction of the specimen's ``stroke_m``.
DEFAULT_TRIP_FRACTION = 0.9
#: Divergence bound on the command before the clamp: this many times the motor force limit (N).
COMMAND_BOUND_FACTOR = 10.0
#: Divergence bound on the measured (filtered) floor acceleration (m/s², about 5 g).
DEFAULT_ACCEL_BOUND = 50.0
#: Divergence: the clamp acting on more than this fraction of the last SATURATION_WINDOW samples.
SATURATION_WINDOW = 100
SATURATION_FRACTION = 0.5
#: Deadline guard: window (samples) and the largest fraction of it allowed to miss.
DEFAULT_GUARD_WINDOW = 100
DEFAULT_GUARD_FRACTION = 0.2

#: Why an interlock tripped (the ``kind`` of :attr:`Interlock.trip_kind`).
TRIP_KINDS = ("stroke", "divergence", "deadline", "manual")


def clamp_motor_force(u: float, stroke: float, v_rel: float, stiffness: float, damping: float,
                      limit: float) -> tuple[float, bool]:
    """``(u', clamped)``: u (N) clamped so that ``|u'| <= limit`` and the motor's whole force
    ``|u' + kd·stroke + cd·v_rel| <= limit`` (module docstring). When no u satisfies both
    (``|kd·stroke + cd·v_rel| > 2·limit``) the motor force is brought as close as |u'| <= limit
    allows."""
    if limit == math.inf:
        return u, False
    w = stiffness * stroke + damping * v_rel
    lo, hi = max(-limit, -limit - w), min(limit, limit - w)
    if lo > hi:
        target = min(max(-w, -limit), limit)
        return target, target != u
    if u > hi:
        return hi, True
    if u < lo:
        return lo, True
    return u, False


@dataclass(frozen=True)
class InterlockSettings:
    """The limits one ATMD's interlock enforces.

    Attributes:
        force_limit_n: F, bound of |u| and of the motor's whole force (N); ``inf`` = no clamp.
        stiffness: kd, the virtual spring the motor makes (N/m).
        damping: cd, the virtual damper (N·s/m).
        stroke_trip_m: |stroke| at or beyond this trips (m); ``inf`` = no stroke interlock.
        command_bound_n: |u| before the clamp beyond this trips (N); ``inf`` = none.
        accel_bound_m_s2: |filtered acceleration| beyond this trips (m/s²); ``inf`` = none.
        enabled: False = no guard at all (studies: ``--no-interlock``).
    """

    force_limit_n: float = math.inf
    stiffness: float = 0.0
    damping: float = 0.0
    stroke_trip_m: float = math.inf
    command_bound_n: float = math.inf
    accel_bound_m_s2: float = DEFAULT_ACCEL_BOUND
    enabled: bool = True

    def __post_init__(self) -> None:
        for name in ("force_limit_n", "stroke_trip_m", "command_bound_n", "accel_bound_m_s2"):
            v = float(getattr(self, name))
            if math.isnan(v) or v <= 0:
                raise ConfigError(f"{name}: must be > 0 (inf = none), got {v}")

    @staticmethod
    def for_atmd(atmd: Any, limits: Any, force_limit_n: float | None = None,
                 trip_fraction: float = DEFAULT_TRIP_FRACTION, enabled: bool = True,
                 accel_bound_m_s2: float = DEFAULT_ACCEL_BOUND) -> InterlockSettings:
        """The settings of ``atmd`` (kd, cd) under the specimen's ``limits``
        (:class:`pcatmd_control.config.specimen.SpecimenLimits`, or None): F = ``force_limit_n`` if given
        (``inf`` = none), else the specimen's ``motor_force_n`` (none when the config has none);
        the stroke trips at ``trip_fraction · stroke_m``."""
        if not (0 < trip_fraction <= 1):
            raise ConfigError(f"interlock.stroke_fraction: must be in (0, 1], got {trip_fraction}")
        motor = getattr(limits, "motor_force_n", None)
        stroke = getattr(limits, "stroke_m", None)
        F = (float(force_limit_n) if force_limit_n is not None
             else math.inf if motor is None else float(motor))
        bound = COMMAND_BOUND_FACTOR * float(motor if motor is not None else F)
        return InterlockSettings(
            force_limit_n=F, stiffness=float(atmd.stiffness), damping=float(atmd.damping),
            stroke_trip_m=math.inf if stroke is None else trip_fraction * float(stroke),
            command_bound_n=bound if math.isfinite(bound) else math.inf,
            accel_bound_m_s2=accel_bound_m_s2, enabled=enabled)

    def acts_on(self, u: Any, stroke: Any, v_rel: Any, accel: Any) -> bool:
        """Would any guard act on these sample arrays (the offline simulator's test of whether
        its linear run is exact)? Arrays of u (N), stroke (m), v_rel (m/s), filtered accel (m/s²)."""
        import numpy as np

        if not self.enabled:
            return False
        u, s, v, a = (np.asarray(x, dtype=float) for x in (u, stroke, v_rel, accel))
        if not (np.all(np.isfinite(u)) and np.all(np.isfinite(a)) and np.all(np.isfinite(s))):
            return True
        if np.any(np.abs(s) >= self.stroke_trip_m) or np.any(np.abs(u) > self.command_bound_n):
            return True
        if np.any(np.abs(a) > self.accel_bound_m_s2):
            return True
        if math.isfinite(self.force_limit_n):
            w = self.stiffness * s + self.damping * v
            F = self.force_limit_n
            if np.any(np.abs(u) > F) or np.any(np.abs(u + w) > F):
                return True
        return False


@dataclass
class Interlock:
    """One ATMD's interlock: clamp, stroke interlock and divergence detector, with its latch.

    :meth:`command` takes the law's command u (N) of a sample with that sample's measured stroke
    (m), relative velocity (m/s) and filtered acceleration (m/s²) and returns what the ATMD may
    be commanded. Tripped, it returns 0 (the passive TMD) until :meth:`rearm`.
    """

    settings: InterlockSettings
    clamped_samples: int = 0
    trips: int = 0
    tripped: bool = False
    trip_kind: str | None = None
    trip_reason: str | None = None
    trip_t: float | None = None
    passive_samples: int = 0
    _clamps: deque = field(default_factory=deque, repr=False)
    _n_clamps: int = 0

    def trip(self, kind: str, reason: str, t: float | None) -> bool:
        """Latch the safe state (kind in :data:`TRIP_KINDS`); True if it was armed (a new trip)."""
        if self.tripped:
            return False
        self.tripped, self.trip_kind, self.trip_reason, self.trip_t = True, kind, reason, t
        self.trips += 1
        return True

    def rearm(self) -> bool:
        """Leave the safe state; True if it was tripped."""
        was = self.tripped
        self.tripped, self.trip_kind, self.trip_reason, self.trip_t = False, None, None, None
        self._clamps.clear()
        self._n_clamps = 0
        return was

    def command(self, u: float, stroke: float, v_rel: float, accel: float, t: float | None = None) -> float:
        """The command (N) the ATMD gets at sample time ``t`` (s) for the law's ``u`` (N)."""
        s = self.settings
        if not s.enabled:
            return u
        if not self.tripped:
            self._check(u, stroke, v_rel, accel, t)
        if self.tripped:
            self.passive_samples += 1
            return 0.0
        out, clamped = clamp_motor_force(u, stroke, v_rel, s.stiffness, s.damping, s.force_limit_n)
        self.clamped_samples += clamped
        if s.command_bound_n != math.inf:  # with the divergence detector on
            self._clamps.append(clamped)
            self._n_clamps += clamped
            if len(self._clamps) > SATURATION_WINDOW:
                self._n_clamps -= self._clamps.popleft()
            if self._n_clamps > SATURATION_FRACTION * SATURATION_WINDOW:
                self.trip("divergence", f"divergence: the command was clamped at the motor force limit "
                                        f"{s.force_limit_n:g} N in {self._n_clamps} of the last "
                                        f"{SATURATION_WINDOW} samples (an unstable or overdriven loop)", t)
                self.passive_samples += 1
                return 0.0
        return out

    def _check(self, u: float, stroke: float, v_rel: float, accel: float, t: float | None) -> None:
        s = self.settings
        if not (math.isfinite(u) and math.isfinite(stroke) and math.isfinite(v_rel) and math.isfinite(accel)):
            self.trip("divergence", f"divergence: non-finite value (u={u}, stroke={stroke}, "
                                    f"v_rel={v_rel}, filtered acceleration={accel})", t)
        elif abs(stroke) >= s.stroke_trip_m:
            self.trip("stroke", f"stroke interlock: |stroke| {abs(stroke) * 100:.2f} cm reached the trip "
                                f"level {s.stroke_trip_m * 100:.2f} cm", t)
        elif abs(u) > s.command_bound_n:
            self.trip("divergence", f"divergence: command {u:.4g} N beyond {s.command_bound_n:g} N", t)
        elif abs(accel) > s.accel_bound_m_s2:
            self.trip("divergence", f"divergence: filtered acceleration {accel:.4g} m/s² beyond "
                                    f"{s.accel_bound_m_s2:g} m/s²", t)

    def status(self) -> dict[str, Any]:
        """Key-value state for /diagnostics and result files."""
        return {"interlock": "tripped" if self.tripped else ("armed" if self.settings.enabled else "off"),
                "interlock_trips": self.trips, "interlock_reason": self.trip_reason or "",
                "interlock_trip_t_s": self.trip_t if self.trip_t is not None else "",
                "clamped_samples": self.clamped_samples, "interlock_passive_samples": self.passive_samples,
                "force_limit_n": self.settings.force_limit_n, "stroke_trip_m": self.settings.stroke_trip_m}


#: Two answered samples at most this many periods apart show the loop running at the sample rate
#: (the deadline guard arms).
ARM_GAP_PERIODS = 1.5


@dataclass
class DeadlineGuard:
    """Misses over a sliding window of samples: :meth:`record` says when more than ``max_fraction``
    of the last ``window`` samples had no command in time (real time); :meth:`answer` counts them
    from the stamps (ns) of the samples the controller answers.

    Armed once the loop runs at the sample rate: from the first answered sample at most
    ``ARM_GAP_PERIODS`` periods after the one before it, or at the latest after ``window``
    answered samples. Before that the samples are the plant's handshake re-sends of sample 0 (a
    fresh stamp every ``handshake_period_s``, 0.1 s, until the loop answers): the gaps between
    them are not skipped samples, the plant has not started its schedule."""

    window: int = DEFAULT_GUARD_WINDOW
    max_fraction: float = DEFAULT_GUARD_FRACTION
    _hist: deque = field(init=False)
    _misses: int = field(init=False, default=0)
    samples: int = field(init=False, default=0)
    misses: int = field(init=False, default=0)
    armed: bool = field(init=False, default=False)
    _unarmed_answers: int = field(init=False, default=0)

    def __post_init__(self) -> None:
        if int(self.window) < 1:
            raise ConfigError(f"deadline_guard_window: must be >= 1 sample, got {self.window}")
        if not (0 <= self.max_fraction <= 1):
            raise ConfigError(f"deadline_guard_fraction: must be in [0, 1], got {self.max_fraction}")
        self._hist = deque()

    def record(self, missed: bool) -> bool:
        """Add one sample; True when the misses among the last ``window`` samples are more than
        ``max_fraction · window`` (a run's first samples count against the whole window)."""
        self._hist.append(bool(missed))
        self._misses += bool(missed)
        self.samples += 1
        self.misses += bool(missed)
        if len(self._hist) > self.window:
            self._misses -= self._hist.popleft()
        return self._misses > self.max_fraction * self.window

    def answer(self, stamp_ns: int, last_ns: int, now_ns: int, period_ns: int) -> bool:
        """The command for the sample stamped ``stamp_ns`` goes out at ``now_ns``; ``last_ns`` is
        the stamp of the sample answered before it (-1: none). Every sample between the two that
        got no command, and this one if its command goes out more than one period after its stamp,
        count as misses (once armed); True when the guard trips. Times in ns, the node's clock."""
        gap = stamp_ns - last_ns if last_ns >= 0 else None
        if not self.armed:
            self._unarmed_answers += 1
            if (gap is None or gap > ARM_GAP_PERIODS * period_ns) and self._unarmed_answers < self.window:
                return False
            self.armed = True
        skipped = 0 if gap is None else max(0, round(gap / period_ns) - 1)
        late = now_ns - stamp_ns > period_ns
        tripped = False
        for missed in [True] * min(skipped, self.window) + [late]:
            tripped = self.record(missed) or tripped
        return tripped

    @property
    def window_misses(self) -> int:
        return self._misses
