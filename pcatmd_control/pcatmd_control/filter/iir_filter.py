"""The accelerometer's IIR band-pass filter (Eqs. 6-7), run as cascaded second-order sections.

The paper's 7th-order filter (Table 3) lost its last row in print; REFERENCE §3 restores it:
``b = b0·(1 - z⁻¹)²(1 + z⁻¹)⁵`` (b7 = b0) and a 2nd-order high-pass × 5th-order low-pass
denominator with a7 = -0.83429714. A single direct form with the printed 6-decimal coefficients
has a pole at |z| = 1.0000136, so the filter runs -- and enters the design model -- as sections.

Each section is a transposed direct form II (DF2T). Its two delay registers are the filter's
state, so the state-space realisation used in the design model (:meth:`IirFilter.state_space`)
has exactly the states the running filter holds.

``scipy.signal`` is imported only where a filter is designed or analysed (``tf2sos``, ``sosfilt``,
``sosfreqz``), never where one runs: a node process that only steps the filter would otherwise
pay 0.7 s and ~78 MB for the import.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from pcatmd_control.errors import ConfigError, UnstableError

#: REFERENCE §3: numerator gain b0 of Table 3.
PAPER_B0 = 1.767198e-7
#: REFERENCE §3: high-pass section denominator (8 decimals).
PAPER_HIGH_PASS_DEN = (1.0, -1.97337288, 0.97538188)
#: REFERENCE §3: 5th-order low-pass denominator (8 decimals).
PAPER_LOW_PASS_DEN = (1.0, -4.82147108, 9.32300188, -9.03670636, 4.39053565, -0.85535436)
#: Table 3 as printed (b0..b6, a0..a6): what the restored filter must reproduce.
TABLE3_B = (1.767198e-7, 5.301594e-7, 1.767198e-7, -8.835990e-7, -8.835990e-7, 1.767198e-7,
            5.301594e-7)
TABLE3_A = (1.0, -6.794844, 19.812944, -32.137241, 31.316814, -18.333758, 5.970382)

#: Largest pole radius accepted for a section: a pole this close to |z| = 1 is refused.
MAX_POLE_RADIUS = 1.0 - 1e-9


@dataclass(frozen=True)
class FilterStateSpace:
    """``z_f[k+1] = Af z_f + Bf u_f``, ``y_f = Cf z_f + Df u_f`` (Eq. 7), Bf and Cf as vectors."""

    Af: np.ndarray
    Bf: np.ndarray
    Cf: np.ndarray
    Df: float


def _section_order(sec: np.ndarray) -> int:
    return 1 if sec[2] == 0.0 and sec[5] == 0.0 else 2


def _as_sos(sos: Sequence[float] | np.ndarray) -> np.ndarray:
    arr = np.asarray(sos, dtype=float)
    if arr.ndim == 1:
        if arr.size == 0 or arr.size % 6:
            raise ConfigError(
                f"filter.sos: expected 6 numbers per section [b0 b1 b2 1 a1 a2 ...], got {arr.size}"
            )
        arr = arr.reshape(-1, 6)
    if arr.ndim != 2 or arr.shape[1] != 6:
        raise ConfigError(f"filter.sos: expected shape (n_sections, 6), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ConfigError("filter.sos: every coefficient must be a finite number")
    if np.any(arr[:, 3] == 0):
        raise ConfigError("filter.sos: a0 of every section must be non-zero")
    arr = arr / arr[:, 3:4]  # normalise a0 = 1
    return arr


def section_pole_radii(sos: np.ndarray) -> np.ndarray:
    """Largest pole radius |z| of each section."""
    radii = []
    for sec in sos:
        den = sec[3:] if _section_order(sec) == 2 else sec[3:5]
        roots = np.roots(den)
        radii.append(float(np.max(np.abs(roots))) if roots.size else 0.0)
    return np.asarray(radii)


class IirFilter:
    """Cascade of DF2T second-order sections; ``step`` filters one sample (m/s² in, m/s² out).

    Args:
        sos: ``(n_sections, 6)`` rows ``[b0, b1, b2, 1, a1, a2]`` (or the same flattened, as a
            ROS ``double[]`` parameter holds it). A first-order section has ``b2 = a2 = 0``.

    Raises:
        UnstableError: a section has a pole on or outside the unit circle (names the section).
    """

    def __init__(self, sos: Sequence[float] | np.ndarray) -> None:
        self.sos = _as_sos(sos)
        radii = section_pole_radii(self.sos)
        bad = np.flatnonzero(radii > MAX_POLE_RADIUS)
        if bad.size:
            i = int(bad[0])
            raise UnstableError(
                f"filter: section {i + 1} of {len(self.sos)} has a pole at |z| = {radii[i]:.7f} "
                "(must be < 1): the filter itself is unstable"
            )
        self._orders = [_section_order(s) for s in self.sos]
        self._state = np.zeros((len(self.sos), 2))
        # Plain-float copies: per-sample stepping in a node is faster on Python floats.
        self._coef = [tuple(float(c) for c in s) for s in self.sos]

    # --- construction -------------------------------------------------------------------
    @staticmethod
    def from_transfer_function(b: Sequence[float], a: Sequence[float]) -> IirFilter:
        """Filter from direct-form coefficients (Eq. 6), split into sections.

        Raises:
            UnstableError: the denominator has a root on or outside the unit circle.
        """
        b_arr = np.atleast_1d(np.asarray(b, dtype=float))
        a_arr = np.atleast_1d(np.asarray(a, dtype=float))
        for name, arr in (("filter.numerator", b_arr), ("filter.denominator", a_arr)):
            if arr.size == 0 or not np.all(np.isfinite(arr)):
                raise ConfigError(f"{name}: needs finite coefficients, got {list(arr)}")
        if a_arr[0] == 0:
            raise ConfigError("filter.denominator: a0 must be non-zero")
        poles = np.roots(a_arr)
        if poles.size and np.max(np.abs(poles)) > MAX_POLE_RADIUS:
            raise UnstableError(
                f"filter: the denominator has a pole at |z| = {np.max(np.abs(poles)):.7f} "
                "(must be < 1): the filter itself is unstable"
            )
        from scipy import signal

        sos = signal.tf2sos(b_arr, a_arr, pairing="nearest")
        return IirFilter(_trim_first_order(sos))

    @staticmethod
    def paper() -> IirFilter:
        """The paper's 7th-order band-pass filter, Table 3 with the lost row restored."""
        return IirFilter(paper_sos())

    # --- runtime --------------------------------------------------------------------------
    @property
    def order(self) -> int:
        return int(sum(self._orders))

    def reset(self) -> None:
        """Zero the delay registers (the filter starts at rest)."""
        self._state[:] = 0.0

    def step(self, x: float) -> float:
        """Filter one sample through every section (DF2T). ``x`` must be finite."""
        st = self._state
        for i, (b0, b1, b2, _a0, a1, a2) in enumerate(self._coef):
            s1, s2 = st[i, 0], st[i, 1]
            y = b0 * x + s1
            st[i, 0] = b1 * x - a1 * y + s2
            st[i, 1] = b2 * x - a2 * y
            x = y
        return float(x)

    def filter(self, x: np.ndarray) -> np.ndarray:
        """Filter a whole signal from rest (vectorised; equals repeated :meth:`step`)."""
        from scipy import signal

        return signal.sosfilt(self.sos, np.asarray(x, dtype=float))

    @property
    def state(self) -> np.ndarray:
        """The delay registers in :meth:`state_space` order (copy)."""
        return np.concatenate([self._state[i, :o] for i, o in enumerate(self._orders)])

    # --- analysis -------------------------------------------------------------------------
    def transfer_function(self) -> tuple[np.ndarray, np.ndarray]:
        """Direct-form ``(b, a)`` the sections multiply out to (Eq. 6), a0 = 1."""
        b, a = np.array([1.0]), np.array([1.0])
        for sec, o in zip(self.sos, self._orders, strict=True):
            b = np.convolve(b, sec[: o + 1])
            a = np.convolve(a, sec[3 : 3 + o + 1])
        return b, a

    def frequency_response(self, f_hz: np.ndarray, dt: float) -> np.ndarray:
        """Complex gain at frequencies ``f_hz`` (Hz) for sample time ``dt`` (s)."""
        from scipy import signal

        _, h = signal.sosfreqz(self.sos, worN=2 * np.pi * np.asarray(f_hz, dtype=float) * dt)
        return h

    def state_space(self) -> FilterStateSpace:
        """Eq. 7 realisation of the cascade whose state is the DF2T delay registers.

        Section i with input x: ``y = b0 x + s1``, ``s1' = (b1 - a1 b0) x - a1 s1 + s2``,
        ``s2' = (b2 - a2 b0) x - a2 s1``. This is the correct feed-through form (REFERENCE §3:
        the paper's printed ``Cf = [b1 ... bn]`` omits the ``- b0·ai`` terms).
        """
        n = self.order
        Af = np.zeros((n, n))
        Bf = np.zeros(n)
        # Running map from the cascade input and state to the current section's input:
        # x_i = cx · z + dx · u.
        cx = np.zeros(n)
        dx = 1.0
        offset = 0
        for (b0, b1, b2, _a0, a1, a2), o in zip(self._coef, self._orders, strict=True):
            i1 = offset
            Af[i1, :] += (b1 - a1 * b0) * cx
            Af[i1, i1] += -a1
            Bf[i1] += (b1 - a1 * b0) * dx
            if o == 2:
                i2 = offset + 1
                Af[i1, i2] += 1.0
                Af[i2, :] += (b2 - a2 * b0) * cx
                Af[i2, i1] += -a2
                Bf[i2] += (b2 - a2 * b0) * dx
            # Output of this section becomes the next input: y = b0 x + s1.
            cx = b0 * cx
            cx[i1] += 1.0
            dx = b0 * dx
            offset += o
        return FilterStateSpace(Af, Bf, cx, float(dx))


def _trim_first_order(sos: np.ndarray) -> np.ndarray:
    """tf2sos pads an odd order with a section ``[b0 b1 0 1 a1 0]`` -- keep it first-order."""
    out = np.array(sos, dtype=float)
    for sec in out:
        if abs(sec[2]) < 1e-300 and abs(sec[5]) < 1e-300:
            sec[2] = sec[5] = 0.0
    return out


def paper_sos() -> np.ndarray:
    """Sections of the paper's filter, from the factored form of REFERENCE §3.

    High-pass ``(1 - z⁻¹)² / HP(z)`` and low-pass ``b0·(1 + z⁻¹)⁵ / LP(z)``, the 5th-order LP
    split into two second-order sections and one first-order section by its (distinct) poles.
    Each section's numerator is scaled to unit gain at 1.429 Hz except the last, which carries
    the rest of b0 -- only the product matters, the split keeps the registers well scaled.
    """
    lp_poles = np.roots(PAPER_LOW_PASS_DEN)
    complex_poles = sorted((p for p in lp_poles if p.imag > 1e-12), key=lambda p: abs(p))
    real_poles = [p.real for p in lp_poles if abs(p.imag) <= 1e-12]
    dens = [np.asarray(PAPER_HIGH_PASS_DEN)]
    dens += [np.real(np.poly([p, np.conj(p)])) for p in complex_poles]
    dens += [np.array([1.0, -r, 0.0]) for r in real_poles]
    nums = [np.array([1.0, -2.0, 1.0])]
    nums += [np.array([1.0, 2.0, 1.0]) for _ in complex_poles]
    nums += [np.array([1.0, 1.0, 0.0]) for _ in real_poles]
    sos = np.array([np.concatenate([n, d]) for n, d in zip(nums, dens, strict=True)])
    w = 2 * np.pi * 1.429 * 0.005
    zinv = np.exp(-1j * w)
    gain_left = PAPER_B0
    for i in range(len(sos) - 1):
        h = np.polyval(sos[i, 2::-1], zinv) / np.polyval(sos[i, 5:2:-1], zinv)
        g = float(1.0 / abs(h))
        sos[i, :3] *= g
        gain_left /= g
    sos[-1, :3] *= gain_left
    return sos


def companion_state_space(b: Sequence[float], a: Sequence[float], printed: bool = False) -> FilterStateSpace:
    """The paper's controllable canonical form of Eq. 7 for a direct-form filter.

    ``Af`` has ``[-a1 ... -an]`` in its first row, ``Bf = e1``, ``Df = b0``. With
    ``printed=False`` (correct): ``Cf = [b1 - b0 a1, ..., bn - b0 an]``. ``printed=True`` gives
    the paper's printed ``Cf = [b1 ... bn]``, kept only to show it is wrong (REFERENCE §3).
    """
    b_arr = np.asarray(b, dtype=float)
    a_arr = np.asarray(a, dtype=float)
    b_arr, a_arr = b_arr / a_arr[0], a_arr / a_arr[0]
    n = max(len(a_arr), len(b_arr)) - 1
    b_arr = np.pad(b_arr, (0, n + 1 - len(b_arr)))
    a_arr = np.pad(a_arr, (0, n + 1 - len(a_arr)))
    Af = np.zeros((n, n))
    Af[0, :] = -a_arr[1:]
    Af[1:, :-1] = np.eye(n - 1)
    Bf = np.zeros(n)
    Bf[0] = 1.0
    Cf = b_arr[1:].copy() if printed else b_arr[1:] - b_arr[0] * a_arr[1:]
    return FilterStateSpace(Af, Bf, Cf, float(b_arr[0]))
