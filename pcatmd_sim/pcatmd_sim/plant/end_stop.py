"""The slider's end stops: the guide ends at ``|stroke| = stroke_m`` (the specimen's
``specimen.atmd.limits.stroke_m``). Pure; the shaking-table plant and the offline simulator both
apply it after every state update, so a failed run stays finite and the two stay equal.

The stop is a clamp with a perfectly inelastic impact: a slider that would pass the stop is put
on it (``x_d = x_j ± stroke_m``) and, if it still moves outwards, its velocity relative to its
floor is set to zero (the stop takes the momentum). Each impact (a sample at which a moving slider
reaches the stop) is counted with its impact speed (m/s).

State layout: z = [x; ẋ] of :class:`pcatmd_control.model.state_space.StructureModel`, ATMD i's slider
at degree of freedom i (``BuildingWithAtmds.relative_vector``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


@dataclass
class EndStop:
    """End stops of m sliders at ``limit_m`` (m) each; :meth:`apply` after every state update.

    Attributes:
        limit_m: stroke at the stop (m), one per ATMD; ``inf`` = none.
        floor_dof: the degree of freedom of ATMD i's floor.
        n_dof: degrees of freedom (the velocity of dof j is ``z[n_dof + j]``).
        impacts: impacts per ATMD.
        max_impact_speed: largest impact speed per ATMD (m/s).
        first_impact_k: sample index of each ATMD's first impact (None = none).
    """

    limit_m: tuple[float, ...]
    floor_dof: tuple[int, ...]
    n_dof: int
    impacts: list[int] = field(default_factory=list)
    max_impact_speed: list[float] = field(default_factory=list)
    first_impact_k: list[int | None] = field(default_factory=list)
    _on_stop: list[bool] = field(default_factory=list)

    def __post_init__(self) -> None:
        m = len(self.limit_m)
        self.impacts = [0] * m
        self.max_impact_speed = [0.0] * m
        self.first_impact_k = [None] * m
        self._on_stop = [False] * m

    @staticmethod
    def for_system(system, limit_m: float | None) -> EndStop | None:
        """The stops of every ATMD of ``system`` (:class:`BuildingWithAtmds`) at ``limit_m``;
        None when there is no limit."""
        if limit_m is None or not math.isfinite(limit_m):
            return None
        m = system.n_atmds
        return EndStop(tuple([float(limit_m)] * m), tuple(system.floor_dof(a.floor) for a in system.atmds),
                       system.n_dof)

    @property
    def active(self) -> bool:
        return any(math.isfinite(x) for x in self.limit_m)

    def apply(self, z: np.ndarray, k: int) -> np.ndarray:
        """z after the stops (a new array only when a slider is past its stop); ``k`` is the
        sample the state belongs to (for the first-impact record)."""
        n = self.n_dof
        out = z
        for i, (limit, j) in enumerate(zip(self.limit_m, self.floor_dof, strict=True)):
            s = float(z[i] - z[j])
            if abs(s) <= limit:
                self._on_stop[i] = abs(s) >= limit
                continue
            if out is z:
                out = z.copy()
            side = 1.0 if s > 0 else -1.0
            out[i] = out[j] + side * limit
            v = float(out[n + i] - out[n + j])
            if v * side > 0:
                out[n + i] = out[n + j]
                if not self._on_stop[i]:
                    self.impacts[i] += 1
                    self.max_impact_speed[i] = max(self.max_impact_speed[i], abs(v))
                    if self.first_impact_k[i] is None:
                        self.first_impact_k[i] = k
            self._on_stop[i] = True
        return out

    def summary(self) -> dict[str, object]:
        """Per-ATMD counts for result files and /diagnostics."""
        return {"end_stop_m": list(self.limit_m), "end_stop_impacts": list(self.impacts),
                "end_stop_max_impact_speed_m_per_s": list(self.max_impact_speed),
                "end_stop_first_impact_k": list(self.first_impact_k)}
