"""The one-step reference-velocity predictor of the servo-velocity ATMD (Eqs. 16-18, Fig. 8).

The ATMD alone, in relative coordinates (Eq. 16)::

    (md + mi)·s̈ + cd·ṡ + kd·s = -u - md·ẍ_jt,      s = x_d - x_j (stroke, m)

is an SDOF system driven by the control force u (N) and the absolute acceleration ẍ_jt (m/s²)
of its floor. With ``z̄ = [s; ṡ]`` (Eq. 17) and both inputs held over one sample (ZOH), Eq. 18::

    z̄[k+1] = Ād z̄[k] + B̄d u[k] + Ēd ẍ_jt[k]

The predicted relative velocity ``ṡ[k+1]`` is the reference sent to the motor's velocity loop.
The measured stroke replaces the predicted one at every sample (the corrector of Fig. 8), so
position errors never accumulate. The discretisation is the same block-exponential ZOH as the
structure (:func:`pcatmd_control.model.state_space.zoh_discretize`), which, unlike the paper's
``Ā⁻¹(Ād - I)B̄``, also holds for kd = 0.

No structural information enters, so the predictor stays valid when the frame is non-linear.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from pcatmd_control.errors import ConfigError
from pcatmd_control.model.building import Atmd
from pcatmd_control.model.state_space import ContinuousModel, DiscreteModel, zoh_discretize


def atmd_relative_model(atmd: Atmd) -> ContinuousModel:
    """Eq. 17: ``Ā = [[0, 1], [-kd/m, -cd/m]]``, ``B̄ = [0; -1/m]``, ``Ē = [0; -md/m]``,
    with ``m = md + mi`` (kg)."""
    m = atmd.moving_mass
    A = np.array([[0.0, 1.0], [-atmd.stiffness / m, -atmd.damping / m]])
    B = np.array([[0.0], [-1.0 / m]])
    E = np.array([[0.0], [-atmd.slider_mass / m]])
    return ContinuousModel(A, B, E)


@dataclass
class VelocityPredictor:
    """Eq. 18 with the stroke corrector (Fig. 8), one ATMD.

    Attributes:
        atmd: md, mi, kd, cd of the ATMD.
        dt: sample time (s).
    """

    atmd: Atmd
    dt: float
    discrete: DiscreteModel = field(init=False)
    _v_pred: float = field(init=False, default=0.0)
    _have_prediction: bool = field(init=False, default=False)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.dt) and self.dt > 0):
            raise ConfigError(f"sample_time_s: must be > 0 s, got {self.dt}")
        self.discrete = zoh_discretize(atmd_relative_model(self.atmd), self.dt)
        d = self.discrete
        # Plain floats: a node calls predict() once per sample.
        self._a = [[float(x) for x in row] for row in d.Ad]
        self._b = [float(d.Bd[0, 0]), float(d.Bd[1, 0])]
        self._e = [float(d.Ed[0, 0]), float(d.Ed[1, 0])]

    def predict(self, stroke: float, velocity: float, u: float, floor_accel: float) -> tuple[float, float]:
        """One step of Eq. 18 from ``z̄[k] = [stroke (m), velocity (m/s)]`` with u[k] (N) and the
        floor's absolute acceleration (m/s²) held; returns ``(stroke[k+1], velocity[k+1])``."""
        a, b, e = self._a, self._b, self._e
        s_next = a[0][0] * stroke + a[0][1] * velocity + b[0] * u + e[0] * floor_accel
        v_next = a[1][0] * stroke + a[1][1] * velocity + b[1] * u + e[1] * floor_accel
        return s_next, v_next

    def step(self, stroke: float, u: float, floor_accel: float, measured_velocity: float = 0.0) -> float:
        """Reference velocity ``v_ref[k+1]`` (m/s) from sample k.

        The state is ``[measured stroke; predicted velocity]``: the corrector of Fig. 8 replaces
        the stroke, the velocity is this predictor's own previous prediction (what the motor loop
        was told to reach). Until a prediction exists (start, or after :meth:`reset`, e.g. when
        commands stopped) ``measured_velocity`` seeds it.
        """
        v = self._v_pred if self._have_prediction else measured_velocity
        _, v_next = self.predict(stroke, v, u, floor_accel)
        self._v_pred = v_next
        self._have_prediction = True
        return v_next

    def reset(self) -> None:
        """Forget the previous prediction (the next step starts from the measured velocity)."""
        self._v_pred = 0.0
        self._have_prediction = False
