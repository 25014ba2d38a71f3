"""Stability sweeps of the PCA-ATMD loop (paper Figs. 13-14) and the 2-D stability map.

The spectral radius of the paper-model closed loop ``A + B·G·V`` (Eq. 13) is swept over one gain
with the other fixed, in % of a design point. The stable range's ends are exact: the values of
the scale factor at which an eigenvalue crosses the unit circle, from the real-axis crossings of
the loop's Nyquist curve (:mod:`pcatmd_control.design.gain_margin`), not read off the sweep's grid. A
model whose loop is too close to defective for its modal form (e.g. a companion-form filter)
falls back to a grid bracket and bisection on ``ρ = 1`` (``method = "bisection"``).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from pcatmd_control.design.gain_margin import scaled_loop, stable_range_around
from pcatmd_control.errors import ConfigError, PcatmdError
from pcatmd_control.filter.iir_filter import FilterStateSpace, companion_state_space
from pcatmd_control.model.complete_model import CompleteModel, PhaseGains


@dataclass(frozen=True)
class StableRange:
    """Stable range of one gain, in % of the design point.

    Attributes:
        gain: "Ga" or "ga".
        lo_pct, hi_pct: ends of the stable interval containing 100 % (``lo_pct = 0`` if it
            reaches zero gain; ``hi_pct = inf`` if stable up to the search limit; both nan when
            the point itself is unstable).
        pct, rho: the sweep curve (% of the design point, spectral radius).
        method: "nyquist" (exact crossings) or "bisection" (fallback, 1e-4 %).
    """

    gain: str
    lo_pct: float
    hi_pct: float
    pct: np.ndarray
    rho: np.ndarray
    method: str = "nyquist"

    @property
    def stable(self) -> bool:
        """Is the design point (100 %) itself stable?"""
        return not np.isnan(self.hi_pct)

    def as_list(self) -> list[float]:
        return [float(self.lo_pct), float(self.hi_pct)]

    def gain_margin_db(self) -> tuple[float, float]:
        """(down, up) in dB: ``20·log10`` of the stable range's ends over the design point
        (down = -inf when stable to zero gain, up = inf when stable to the search limit)."""
        with np.errstate(divide="ignore"):
            return float(20 * np.log10(self.lo_pct / 100.0)), float(20 * np.log10(self.hi_pct / 100.0))


class CompanionFilter:
    """A direct-form filter realised in the paper's controllable canonical form (Eq. 7).

    Duck-types :class:`~pcatmd_control.filter.iir_filter.IirFilter` for :meth:`CompleteModel.build`
    (only ``state_space()`` is used), so the design model can be assembled with the companion
    form -- e.g. to show the printed ``Cf = [b1 ... bn]`` is wrong (REFERENCE §3).
    """

    def __init__(self, b: Sequence[float], a: Sequence[float], printed: bool = False) -> None:
        self.b, self.a, self.printed = tuple(b), tuple(a), printed

    def state_space(self) -> FilterStateSpace:
        return companion_state_space(self.b, self.a, printed=self.printed)


def _rho(model: CompleteModel, gains: PhaseGains | Sequence[PhaseGains]) -> float:
    return model.spectral_radius(model.closed_loop(gains if isinstance(gains, PhaseGains) else tuple(gains)))


#: How far (% of the point) :func:`stable_range` searches; a range reaching it has ``hi = inf``.
MAX_PCT = 2000.0


def stable_range(
    model: CompleteModel,
    gains: PhaseGains | Sequence[PhaseGains],
    which: str,
    max_pct: float = MAX_PCT,
    n_grid: int = 201,
    plot_max_pct: float | None = None,
    n_curve: int = 241,
    atmd: int = 0,
) -> StableRange:
    """Sweep ``which`` ("Ga": its whole row of K, or "ga") of ATMD ``atmd`` from 0 to ``max_pct`` %
    of its gains, every other gain fixed (Figs. 13-14; one PhaseGains stands for a one-ATMD
    model's). Any number of ATMDs.

    The range's ends are the exact crossing scales (module docstring), the search limit
    ``max_pct``; ``n_grid`` is used only by the bisection fallback; ``n_curve`` points of the
    spectral-radius curve (plot data).
    """
    if which not in ("Ga", "ga"):
        raise ValueError(f"which: 'Ga' or 'ga', got {which!r}")
    every = (gains,) if isinstance(gains, PhaseGains) else tuple(gains)
    m, i = model.n_atmds, atmd
    if len(every) != m or not 0 <= i < m:
        raise ConfigError(f"stable ranges: ATMD {i} of {m}, with one (Ga, ga) per ATMD")
    gi = every[i]
    pattern = np.zeros((m, 2 * m), dtype=bool)
    pattern[i, 2 * i + (0 if which == "Ga" else 1): 2 * i + 2] = True

    def at(pct: float) -> tuple[PhaseGains, ...]:
        f = pct / 100.0
        return (_with_atmd_gain(every, i, gi.Ga * f, gi.ga) if which == "Ga"
                else _with_atmd_gain(every, i, gi.Ga, gi.ga * f))

    method = "nyquist"
    try:
        loop = scaled_loop(model.A, model.B, model.output_matrix(), model.output_feedthrough(),
                           model.local_gain_matrix(every), pattern)
        interval = stable_range_around(loop, 1.0, max_pct / 100.0)
        if interval is None:
            lo = hi = float("nan")
        else:
            lo = 100.0 * interval[0]
            hi = float("inf") if interval[1] >= max_pct / 100.0 else 100.0 * interval[1]
    except PcatmdError:
        method = "bisection"
        lo, hi = _bisection_range(model, at, max_pct, n_grid)
    if np.isfinite(hi):
        pmax = plot_max_pct or min(max_pct, 1.25 * hi)
    else:
        pmax = plot_max_pct or (max_pct if np.isnan(hi) else min(max_pct, 500.0))
    pct = np.linspace(0.0, pmax, n_curve)
    rho = np.array([_rho_or_inf(model, at(p)) for p in pct])
    return StableRange(which, lo, hi, pct, rho, method)


def _with_atmd_gain(gains: tuple[PhaseGains, ...], i: int, Ga: float, ga: float) -> tuple[PhaseGains, ...]:
    out = list(gains)
    out[i] = PhaseGains(Ga, ga)
    return tuple(out)


def _rho_or_inf(model: CompleteModel, gains: PhaseGains | Sequence[PhaseGains]) -> float:
    try:
        return _rho(model, gains)
    except PcatmdError:  # the algebraic loop 1 - Ga·ga·D = 0 has no solution
        return float("inf")


def _bisection_range(model: CompleteModel, at: Callable[[float], Any], max_pct: float,
                     n_grid: int) -> tuple[float, float]:
    """Grid bracket + bisection to 1e-4 % (not exact: an unstable window between grid points
    can be missed)."""

    def stable(pct: float) -> bool:
        return _rho_or_inf(model, at(pct)) < 1.0

    def bisect(good: float, bad: float) -> float:
        while abs(bad - good) > 1e-4:
            mid = 0.5 * (good + bad)
            if stable(mid):
                good = mid
            else:
                bad = mid
        return good

    if not stable(100.0):
        return float("nan"), float("nan")
    grid = np.linspace(0.0, max_pct, n_grid)
    ok = np.array([stable(p) for p in grid])
    hi = float("inf")
    above = np.flatnonzero((grid > 100.0) & ~ok)
    if above.size:
        j = above[0]
        hi = bisect(max(100.0, grid[j - 1]) if ok[j - 1] else 100.0, grid[j])
    lo = 0.0
    below = np.flatnonzero((grid < 100.0) & ~ok)
    if below.size:
        j = below[-1]
        lo = bisect(min(100.0, grid[j + 1]), grid[j])
    return lo, hi


def stable_ranges(model: CompleteModel, gains: PhaseGains | Sequence[PhaseGains], n_curve: int = 241,
                  atmd: int = 0) -> dict[str, StableRange]:
    """Both sweeps (Figs. 13 and 14) of ATMD ``atmd`` at ``gains`` (:func:`stable_range`)."""
    return {w: stable_range(model, gains, w, n_curve=n_curve, atmd=atmd) for w in ("Ga", "ga")}


#: States up to which the plot data (curves, map) are drawn at full resolution; a larger model
#: gets fewer points so that their cost (one eigenvalue problem, O(n³), per point) stays that of
#: a model of this size.
FULL_RESOLUTION_STATES = 32


def plot_resolution(n_states: int, points: int, least: int, dims: int = 1) -> int:
    """Points per axis of a ``dims``-dimensional plot grid for a model of ``n_states`` states:
    ``points`` up to :data:`FULL_RESOLUTION_STATES`, beyond it the whole grid shrinks as
    ``(32/n)³`` (each axis as ``(32/n)^(3/dims)``), never under ``least`` per axis."""
    scale = min(1.0, (FULL_RESOLUTION_STATES / max(n_states, 1)) ** (3.0 / dims))
    return max(least, round(points * scale))


@dataclass(frozen=True)
class StabilityMap:
    """Spectral radius of ``A + B·G·V`` over a (Ga, ga) grid (one ATMD).

    Attributes:
        Ga: grid of Ga (N·s/m), ``ga``: grid of ga (s); ``rho[i, j]`` at ``(Ga[j], ga[i])``.
    """

    Ga: np.ndarray
    ga: np.ndarray
    rho: np.ndarray

    def as_dict(self, digits: int = 6) -> dict[str, list]:
        rho = np.where(np.isfinite(self.rho), np.round(self.rho, digits), np.array(None, dtype=object))
        return {"Ga": [float(x) for x in self.Ga], "ga": [float(x) for x in self.ga],
                "spectral_radius": rho.tolist(), "layout": "spectral_radius[i][j] at (Ga[j], ga[i])"}


def stability_map(model: CompleteModel, Ga_max: float, ga_max: float, n_Ga: int = 81,
                  n_ga: int = 61, gains: Sequence[PhaseGains] | None = None, atmd: int = 0) -> StabilityMap:
    """ρ of the paper-model loop over ATMD ``atmd``'s ``(Ga, ga)`` on the grid
    ``[0, Ga_max] × [0, ga_max]``, every other ATMD at its ``gains`` (needed with several ATMDs).

    With one ATMD the loop is ``A + B·G·V = A + α·b·(d_rv + ga·C)`` with ``α = Ga/(1 - Ga·ga·D)``
    (Eq. 13), a rank-one update batched over each row of the grid; with several, the algebraic
    loop of Eq. 13 is solved at every point.
    """
    if model.n_atmds != 1:
        if gains is None:
            raise ConfigError("stability map: several ATMDs need every ATMD's (Ga, ga)")
        return _stability_map_among(model, tuple(gains), atmd, Ga_max, ga_max, n_Ga, n_ga)
    Ga = np.linspace(0.0, Ga_max, n_Ga)
    ga = np.linspace(0.0, ga_max, n_ga)
    b = model.B[:, 0]
    d = float(model.D[0, 0])
    M1 = np.outer(b, model.d_rv[0])
    M2 = np.outer(b, model.C[0])
    GA, GAa = np.meshgrid(Ga, ga)  # (n_ga, n_Ga)
    with np.errstate(divide="ignore", invalid="ignore"):
        alpha = GA / (1.0 - GA * GAa * d)
    rho = np.full(GA.shape, np.inf)
    for i in range(n_ga):  # one row at a time keeps the stack small
        stack = model.A[None] + alpha[i][:, None, None] * (M1[None] + ga[i] * M2[None])
        good = np.isfinite(alpha[i])
        rho[i, good] = np.max(np.abs(np.linalg.eigvals(stack[good])), axis=1)
    return StabilityMap(Ga, ga, rho)


def _stability_map_among(model: CompleteModel, gains: tuple[PhaseGains, ...], i: int, Ga_max: float,
                         ga_max: float, n_Ga: int, n_ga: int) -> StabilityMap:
    """:func:`stability_map` of ATMD ``i`` among several (the algebraic loop of Eq. 13 solved at
    every point of the grid)."""
    Ga = np.linspace(0.0, Ga_max, n_Ga)
    ga = np.linspace(0.0, ga_max, n_ga)
    V = model.output_matrix()
    rho = np.full((n_ga, n_Ga), np.inf)
    for r, g in enumerate(ga):
        loops, cols = [], []
        for c, G_a in enumerate(Ga):
            try:
                G = model.phase_gain_matrix(_with_atmd_gain(gains, i, float(G_a), float(g)))
            except PcatmdError:
                continue
            loops.append(model.A + model.B @ G @ V)
            cols.append(c)
        if loops:
            rho[r, cols] = np.max(np.abs(np.linalg.eigvals(np.stack(loops))), axis=1)
    return StabilityMap(Ga, ga, rho)
