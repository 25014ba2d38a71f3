"""Exact stable intervals of a scaled static output feedback: where, as one gain is scaled by
``s``, a closed-loop eigenvalue crosses the unit circle (the discrete Nyquist criterion).

Plant ``z[k+1] = A z + B u``, measurements ``y = V z + F u`` (F: the accelerometer's
feed-through, Eq. 10's D), local gains ``u = K y`` (Eq. 12: ``K = [Ga, Ga·ga]`` per ATMD). A
*scaling* multiplies the entries of K selected by a boolean ``pattern`` by ``s``:
``K(s) = K_f + s·K_v`` (Figs. 13-14 scale Ga -- the whole row -- or ga -- the acceleration entry).

With the fixed part ``K_f`` closed, the loop seen by the scaled entries is the scalar transfer
function ``P(z) = C_f (zI - A_f)⁻¹ B_f + D_f`` from an extra force input ``v`` to ``w = K_v y``,
and ``v = s·w`` closes it. ``A(s)`` has an eigenvalue ``z`` with ``det(zI - A(s)) = 0`` exactly
when ``1 - s·P(z) = 0`` (or z is a pole of P that no s moves). So an eigenvalue lies *on* the unit
circle at a real ``s`` only where ``P(e^{jθ})`` is real, at ``s = 1/P(e^{jθ})``: the real-axis
crossings of the Nyquist curve. Between two consecutive crossing values the number of unstable
eigenvalues cannot change, so one eigenvalue check per piece gives the stable set exactly.

The crossings are found by a certified subdivision of ``θ ∈ [0, π]`` (P(e^{-jθ}) is the
conjugate of P(e^{jθ})): in the modal form ``P = D_f + Σ r_i/(z - λ_i)``,
``|dP/dθ| ≤ Σ |r_i| / dist(λ_i, arc)²`` on an arc, so an arc ``[a, b]`` on which
``|Im P(a)| + |Im P(b)| > L·(b - a)`` cannot contain a zero of ``Im P``, and one on which
``Re P < 1/s_max`` throughout cannot contain a crossing with ``s ≤ s_max``. Every other arc is
halved until P is known on it to ``rtol``. Unlike a sweep over s, no crossing can fall between
grid points: the bound, not a grid, rules arcs out. (The bound is exact for the modal form; the
modal form is checked against a direct solve, see :func:`crossing_scales`.)
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from pcatmd_control.errors import PcatmdError


@dataclass(frozen=True)
class ScaledLoop:
    """The loop ``v -> w`` seen by the scaled gain entries (module docstring)."""

    Af: np.ndarray
    Bf: np.ndarray  # n×1
    Cf: np.ndarray  # 1×n
    Df: float

    def closed(self, s: float) -> np.ndarray:
        """``A(s) = A_f + B_f·s/(1 - s·D_f)·C_f`` (the algebraic loop through D_f solved)."""
        return self.Af + (s / (1.0 - s * self.Df)) * (self.Bf @ self.Cf)


def scaled_loop(A: np.ndarray, B: np.ndarray, V: np.ndarray, F: np.ndarray, K: np.ndarray,
                pattern: np.ndarray) -> ScaledLoop:
    """Split ``K = K_f + K_v`` by ``pattern`` and close ``K_f`` (module docstring).

    Args:
        A (n×n), B (n×m), V (p×n), F (p×m): the plant and measurements.
        K: m×p local gains (``u = K y``).
        pattern: m×p booleans, the entries scaled together; they must lie in one row of K (one
            ATMD's loop: loop-at-a-time margins, as Figs. 13-14).
    """
    pattern = np.asarray(pattern, dtype=bool)
    rows = np.flatnonzero(pattern.any(axis=1))
    if rows.size != 1:
        raise PcatmdError(
            f"gain scaling: the scaled entries must lie in one row of K (one loop), got rows {list(rows)}")
    Kv = np.where(pattern, K, 0.0)
    Kf = K - Kv
    m = B.shape[1]
    Linv = np.linalg.inv(np.eye(m) - Kf @ F)
    Af = A + B @ Linv @ Kf @ V
    Bf = B @ Linv
    w = Kv[rows[0]]  # the one scaled row: w = w·y
    Cf = (w @ (V + F @ Linv @ Kf @ V))[None, :]
    Df = float(w @ F @ Linv[:, rows[0]])
    return ScaledLoop(Af, Bf[:, rows[0] : rows[0] + 1], Cf, Df)


def crossing_scales(loop: ScaledLoop, s_max: float = 100.0, rtol: float = 1e-10,
                    max_arcs: int = 200_000) -> np.ndarray:
    """Every ``s`` in ``(0, s_max]`` at which ``A(s)`` has an eigenvalue on the unit circle.

    Returns:
        Sorted crossing values, each to ``rtol`` relative. A crossing is an arc on which Im P
        changes sign; a tangential touch (a double zero of Im P: one eigenvalue touching the
        circle at a single s and turning back) is not reported.

    Raises:
        PcatmdError: the modal form disagrees with a direct solve (a nearly defective loop), or
            the subdivision does not finish.
    """
    lam, W = np.linalg.eig(loop.Af)
    Winv = np.linalg.inv(W)
    r = (loop.Cf @ W)[0] * (Winv @ loop.Bf)[:, 0]
    d = loop.Df

    def p(theta: np.ndarray) -> np.ndarray:
        z = np.exp(1j * theta)
        return d + (r[None, :] / (z[:, None] - lam[None, :])).sum(axis=1)

    _check_modal_form(loop, p)
    ar = np.abs(r)
    mod, ang = np.abs(lam), np.angle(lam)

    def lipschitz(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        # Distance of each pole to the arc [a, b]: radial if its angle is inside, else an end.
        ends = np.minimum(np.abs(np.exp(1j * a)[:, None] - lam), np.abs(np.exp(1j * b)[:, None] - lam))
        inside = (ang >= a[:, None]) & (ang <= b[:, None])
        dist = np.where(inside, np.abs(1.0 - mod)[None, :], ends)
        with np.errstate(divide="ignore"):
            return (ar[None, :] / dist**2).sum(axis=1)

    thr = 1.0 / s_max
    edges = np.linspace(0.0, np.pi, 65)
    a, b = edges[:-1], edges[1:]
    pa, pb = p(a), p(b)
    found: list[float] = []
    # θ = 0 and θ = π: P is real there (eigenvalues through z = +1 and z = -1).
    for v in p(np.array([0.0, np.pi])):
        if v.real >= thr:
            found.append(1.0 / v.real)
    while a.size:
        L = lipschitz(a, b)
        w = b - a
        keep = np.abs(pa.imag) + np.abs(pb.imag) <= L * w  # a zero of Im P is not ruled out
        keep &= 0.5 * (pa.real + pb.real) + 0.5 * L * w >= thr  # nor Re P >= 1/s_max
        done = keep & (L * w <= rtol * np.maximum(np.abs(pa), thr))
        for i in np.flatnonzero(done):
            changes = pa[i].imag == 0 or pb[i].imag == 0 or np.sign(pa[i].imag) != np.sign(pb[i].imag)
            re = 0.5 * (pa[i].real + pb[i].real)
            if changes and re >= thr and a[i] > 0 and b[i] < np.pi:
                found.append(1.0 / re)
        keep &= ~done
        a, b, pa, pb = a[keep], b[keep], pa[keep], pb[keep]
        if a.size > max_arcs:
            raise PcatmdError("gain margin: the Nyquist subdivision did not finish (loop nearly marginal)")
        mid = 0.5 * (a + b)
        pm = p(mid)
        a, b = np.concatenate([a, mid]), np.concatenate([mid, b])
        pa, pb = np.concatenate([pa, pm]), np.concatenate([pm, pb])
    s = np.sort(np.asarray(found))
    # Neighbouring arcs report the same crossing: merge values equal to 1e-8.
    if s.size:
        s = s[np.concatenate([[True], np.diff(s) > 1e-8 * s[1:]])]
    return s


def _check_modal_form(loop: ScaledLoop, p: Callable[[np.ndarray], np.ndarray]) -> None:
    """Refuse a loop whose modal sum ``p`` (θ -> P(e^{jθ})) disagrees with a direct solve."""
    theta = np.linspace(0.013, np.pi - 0.013, 9)
    n = loop.Af.shape[0]
    direct = np.array([
        (loop.Cf @ np.linalg.solve(np.exp(1j * t) * np.eye(n) - loop.Af, loop.Bf))[0, 0] + loop.Df
        for t in theta
    ])
    modal = p(theta)
    scale = max(float(np.max(np.abs(direct))), 1e-300)
    if not np.all(np.abs(modal - direct) <= 1e-7 * scale):
        raise PcatmdError("gain margin: the loop is too close to defective for its modal form "
                          "(eigenvectors ill-conditioned)")


def _stable(A: np.ndarray) -> bool:
    return bool(np.max(np.abs(np.linalg.eigvals(A))) < 1.0)


def stable_intervals(loop: ScaledLoop, s_max: float = 100.0) -> list[tuple[float, float]]:
    """The stable subsets of ``[0, s_max]``, as closed-open intervals (exact up to rounding).

    ``s_max`` stands for "stable beyond the search limit" when it ends an interval.
    """
    cuts = [c for c in crossing_scales(loop, s_max) if 0 < c < s_max]
    pts = [0.0, *cuts, s_max]
    out: list[tuple[float, float]] = []
    for lo, hi in itertools.pairwise(pts):
        if _stable(loop.closed(0.5 * (lo + hi))):
            if out and out[-1][1] == lo:
                out[-1] = (out[-1][0], hi)
            else:
                out.append((lo, hi))
    return out


def stable_range_around(loop: ScaledLoop, s: float = 1.0, s_max: float = 100.0) -> tuple[float, float] | None:
    """The stable interval containing ``s`` (None if ``A(s)`` is unstable).

    ``hi == s_max`` means stable at least up to the search limit.
    """
    for lo, hi in stable_intervals(loop, s_max):
        if lo <= s < hi or (s == hi == s_max):
            return lo, hi
    return None


def stable_over(loop: ScaledLoop, s_hi: float, s_lo: float = 0.0) -> tuple[bool, float | None]:
    """Is ``A(s)`` stable for every ``s`` in ``[s_lo, s_hi]``? Returns (yes, first bad s or None)."""
    if not _stable(loop.closed(s_lo)):
        return False, s_lo
    for c in crossing_scales(loop, max(s_hi, 1e-12) * (1 + 1e-9)):
        if s_lo < c <= s_hi:
            return False, float(c)
    return True, None
