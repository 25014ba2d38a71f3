"""Stability sweeps of the PCA-ATMD loop (paper Figs. 13-14).

The spectral radius of the paper-model closed loop ``A + B·G·V`` (Eq. 13) is swept over one gain
with the other fixed, in % of a design point; the stable range's ends are found by bisection on
``ρ = 1`` (not read off a coarse grid).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .complete_model import CompleteModel, PhaseGains
from .iir_filter import FilterStateSpace, companion_state_space


@dataclass(frozen=True)
class StableRange:
    """Stable range of one gain, in % of the design point.

    Attributes:
        gain: "Ga" or "ga".
        lo_pct, hi_pct: ends of the stable interval containing 100 % (``lo_pct = 0`` if it
            reaches zero gain; ``hi_pct = inf`` if stable up to the search limit).
        pct, rho: the sweep curve (% of the design point, spectral radius).
    """

    gain: str
    lo_pct: float
    hi_pct: float
    pct: np.ndarray
    rho: np.ndarray

    def as_list(self) -> list[float]:
        return [float(self.lo_pct), float(self.hi_pct)]


class CompanionFilter:
    """A direct-form filter realised in the paper's controllable canonical form (Eq. 7).

    Duck-types :class:`~pcatmd_control.iir_filter.IirFilter` for :meth:`CompleteModel.build`
    (only ``state_space()`` is used), so the design model can be assembled with the companion
    form -- e.g. to show the printed ``Cf = [b1 ... bn]`` is wrong (REFERENCE §3).
    """

    def __init__(self, b: Sequence[float], a: Sequence[float], printed: bool = False) -> None:
        self.b, self.a, self.printed = tuple(b), tuple(a), printed

    def state_space(self) -> FilterStateSpace:
        return companion_state_space(self.b, self.a, printed=self.printed)


def _rho(model: CompleteModel, gains: PhaseGains) -> float:
    return model.spectral_radius(model.closed_loop(gains))


def stable_range(
    model: CompleteModel,
    gains: PhaseGains,
    which: str,
    max_pct: float = 2000.0,
    n_grid: int = 201,
    plot_max_pct: float | None = None,
) -> StableRange:
    """Sweep ``which`` ("Ga" or "ga") from 0 to ``max_pct`` % of ``gains``, other gain fixed.

    The boundary is bracketed on a grid and refined by bisection to 1e-4 %.
    """
    if which not in ("Ga", "ga"):
        raise ValueError(f"which: 'Ga' or 'ga', got {which!r}")

    def at(pct: float) -> PhaseGains:
        f = pct / 100.0
        return PhaseGains(gains.Ga * f, gains.ga) if which == "Ga" else PhaseGains(gains.Ga, gains.ga * f)

    def stable(pct: float) -> bool:
        try:
            return _rho(model, at(pct)) < 1.0
        except Exception:  # the algebraic loop 1 - Ga·ga·D = 0 has no solution
            return False

    def bisect(good: float, bad: float) -> float:
        while abs(bad - good) > 1e-4:
            mid = 0.5 * (good + bad)
            if stable(mid):
                good = mid
            else:
                bad = mid
        return good

    grid = np.linspace(0.0, max_pct, n_grid)
    ok = np.array([stable(p) for p in grid])
    hi = float("inf")
    above = np.flatnonzero((grid > 100.0) & ~ok)
    if stable(100.0) and above.size:
        j = above[0]
        hi = bisect(max(100.0, grid[j - 1]) if ok[j - 1] else 100.0, grid[j])
    lo = 0.0
    below = np.flatnonzero((grid < 100.0) & ~ok)
    if below.size:
        j = below[-1]
        lo = bisect(min(100.0, grid[j + 1]), grid[j])
    pmax = plot_max_pct or (min(max_pct, 1.25 * hi) if np.isfinite(hi) else max_pct)
    pct = np.linspace(0.0, pmax, 241)
    rho = np.array([_rho(model, at(p)) for p in pct])
    return StableRange(which, lo, hi, pct, rho)


def stable_ranges(model: CompleteModel, gains: PhaseGains) -> dict[str, StableRange]:
    """Both sweeps (Figs. 13 and 14) at ``gains``."""
    return {"Ga": stable_range(model, gains, "Ga"), "ga": stable_range(model, gains, "ga")}
