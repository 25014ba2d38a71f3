"""The phase-control law of Eq. 12: ``u[k] = Ga·(v_rel[k] + ga·y_f[k])``, with saturation.

A pure object: the phase_controller_node, the offline simulator and the tests all call
:meth:`PhaseControlLaw.force`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from pcatmd_control.errors import ConfigError
from pcatmd_control.model.complete_model import PhaseGains


@dataclass
class PhaseControlLaw:
    """Eq. 12 for one PCA-ATMD.

    Attributes:
        gains: Ga (N·s/m) and ga (s).
        force_limit: |u| is clipped to this (N); ``math.inf`` for none.
    """

    gains: PhaseGains
    force_limit: float = math.inf

    def __post_init__(self) -> None:
        if not (self.force_limit > 0):
            raise ConfigError(f"force_limit_n: must be > 0 N, got {self.force_limit}")

    def trajectory_error(self, v_rel: float, y_f: float) -> float:
        """``e_a = v_rel + ga·y_f`` (m/s), Eq. 11."""
        return v_rel + self.gains.ga * y_f

    def force(self, v_rel: float, y_f: float) -> tuple[float, bool]:
        """Control force u (N) from the relative velocity (m/s) and filtered acceleration (m/s²).

        Returns ``(u, saturated)``.
        """
        u = self.gains.Ga * self.trajectory_error(v_rel, y_f)
        if u > self.force_limit:
            return self.force_limit, True
        if u < -self.force_limit:
            return -self.force_limit, True
        return u, False
