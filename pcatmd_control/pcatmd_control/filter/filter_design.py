"""Design the accelerometer's band-pass filter for any building from its modes (Sec. 4.4, Eqs. 6-7).

The paper's filter (Table 3, restored in REFERENCE §3) is a 2nd-order high-pass (HP) times a
5th-order low-pass (LP): ``H(z) = b0·(1 - z⁻¹)²(1 + z⁻¹)⁵ / (HP(z)·LP(z))``. Its numerator is what
the bilinear transform gives for an analog ``s²/(s² + 2ζ_h ω_h s + ω_h²)`` times an all-pole
5th-order low-pass, so the design works on that analog pair and maps it with the bilinear
transform at the controller's Δt. Sec. 4.4 states what the filter must do:

* the mode the ATMD targets passes with about 0 rad of phase (the HP's lead, about +90° near its
  corner, cancels the LP's lag);
* the next mode up gets about 2π of phase (the LP's lightly damped pair sits just below it, so
  the LP's lag there is close to 360°);
* the modes above are attenuated (the LP's stop band).

The printed filter's analog pre-image at Δt = 0.005 s (:func:`paper_shape`): HP 1.4360 Hz with
ζ_h = 0.2764; LP = a real pole at 1.1511 Hz, a pair at 2.9599 Hz (ζ = 0.5286) and a pair at
4.4934 Hz (ζ = 0.0780). That is no classic prototype (no Butterworth, Chebyshev I or Bessel of
order 5 reproduces the printed coefficients: ``docs/filter_design.md``), so the *shape* is kept as
printed -- ζ_h and the LP's poles relative to its top pair -- and only the two cut-offs move:

* ``ω_h`` (HP corner) and ``ω_c`` (LP top pair) are solved so that the phase is
  ``phase_target_deg`` at the target mode and ``next_phase_target_deg`` at the next mode. The
  phase used is the exact unwrapped phase of the bilinear map
  (``H_d(e^{jωΔt}) = H_a(j·(2/Δt)·tan(ωΔt/2))``), so no unwrapping of sampled data is involved.

The default targets are the printed filter's own phases at the paper frame's modes (+2.96°,
-351.38°): on the paper's frame the design then gives back the printed sections (tested). With
the literal 0° and -360° it lands 0.17 % (HP) and 3.4 % (LP) below the printed cut-offs
(``docs/filter_design.md`` has the numbers and why the printed phases are the default).

The result is an :class:`~pcatmd_control.filter.iir_filter.IirFilter` of second-order sections: the
running filter and the design model's filter states (its DF2T registers) are the same thing.
Pure: numpy and scipy only, no rclpy. Frequencies in Hz, Δt in s, phases in degrees.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from pcatmd_control.errors import ConfigError
from pcatmd_control.filter.iir_filter import (
    PAPER_HIGH_PASS_DEN,
    PAPER_LOW_PASS_DEN,
    IirFilter,
    section_pole_radii,
)
from pcatmd_control.model.building import ShearBuilding

#: Δt the paper's filter was designed for (Table 2), s.
PAPER_DT = 0.005
#: The paper frame's first two natural frequencies (Hz), computed from Table 1's masses and
#: stiffnesses (Table 1 prints 1.429 / 5.054): the modes the printed filter was shaped for.
PAPER_MODE_HZ = (1.42925913, 5.05495809)


class FilterDesignError(ConfigError):
    """No filter of the paper's structure meets the design conditions for this building."""


@dataclass(frozen=True)
class FilterShape:
    """Normalised analog shape of the HP × LP filter.

    Attributes:
        hp_damping: ζ_h of the 2nd-order high-pass ``s²/(s² + 2ζ_h ω_h s + ω_h²)``.
        lp_pairs: ``(ω/ω_c, ζ)`` of each complex-pole pair of the all-pole LP; the top pair
            (ratio 1) defines the LP cut-off ω_c.
        lp_real: ``r = ω_r/ω_c`` of each real LP pole, a first-order section ``ω_r/(s + ω_r)``.
    """

    hp_damping: float
    lp_pairs: tuple[tuple[float, float], ...]
    lp_real: tuple[float, ...]

    def __post_init__(self) -> None:
        if not 0 < self.hp_damping < 1:
            raise ConfigError(f"filter shape: hp_damping must be in (0, 1), got {self.hp_damping}")
        for r, z in self.lp_pairs:
            if not (r > 0 and 0 < z < 1):
                raise ConfigError(f"filter shape: LP pair ({r}, {z}) needs ratio > 0, 0 < ζ < 1")
        if any(not r > 0 for r in self.lp_real):
            raise ConfigError(f"filter shape: LP real poles must be > 0, got {self.lp_real}")

    @property
    def lp_order(self) -> int:
        return 2 * len(self.lp_pairs) + len(self.lp_real)

    def lp_poles(self, omega_c: float) -> np.ndarray:
        """Analog LP poles (rad/s) for the cut-off ``omega_c`` (upper half-plane pairs + reals)."""
        poles = [omega_c * r * complex(-z, math.sqrt(1 - z * z)) for r, z in self.lp_pairs]
        poles += [complex(-omega_c * r, 0.0) for r in self.lp_real]
        return np.asarray(poles)


def _bilinear_inverse(z: np.ndarray, dt: float) -> np.ndarray:
    """s = (2/Δt)(z - 1)/(z + 1): the analog pole a digital pole came from."""
    return 2.0 / dt * (z - 1.0) / (z + 1.0)


def _bilinear(s: complex, dt: float) -> complex:
    """z = (1 + sΔt/2)/(1 - sΔt/2)."""
    return (1.0 + s * dt / 2.0) / (1.0 - s * dt / 2.0)


def _warp(f_hz: np.ndarray | float, dt: float) -> np.ndarray:
    """Analog frequency (rad/s) the bilinear transform maps to the digital ``f_hz``."""
    return 2.0 / dt * np.tan(np.pi * np.asarray(f_hz, dtype=float) * dt)


def _unwarp(omega: float, dt: float) -> float:
    """Digital frequency (Hz) of the analog ``omega`` (rad/s) under the bilinear transform."""
    return math.atan(omega * dt / 2.0) / (math.pi * dt)


@dataclass(frozen=True)
class PaperFilterAnalog:
    """The printed filter (REFERENCE §3 sections) seen through the inverse bilinear transform."""

    shape: FilterShape
    hp_hz: float
    lp_cutoff_hz: float


def paper_analog(dt: float = PAPER_DT) -> PaperFilterAnalog:
    """Shape and cut-offs of the paper's filter (HP/LP denominators of REFERENCE §3)."""
    hp_s = _bilinear_inverse(np.roots(PAPER_HIGH_PASS_DEN), dt)
    hp_s = hp_s[np.argmax(hp_s.imag)]
    lp_s = _bilinear_inverse(np.roots(PAPER_LOW_PASS_DEN), dt)
    omega_c = float(np.max(np.abs(lp_s)))
    pairs = sorted(
        ((abs(p) / omega_c, -p.real / abs(p)) for p in lp_s if p.imag > 1e-9),
        key=lambda rz: -rz[0],
    )
    reals = tuple(float(-p.real / omega_c) for p in lp_s if abs(p.imag) <= 1e-9)
    shape = FilterShape(float(-hp_s.real / abs(hp_s)), tuple((float(r), float(z)) for r, z in pairs), reals)
    return PaperFilterAnalog(shape, _unwarp(abs(hp_s), dt), _unwarp(omega_c, dt))


def paper_shape() -> FilterShape:
    """ζ_h and the LP's normalised poles of the printed filter (its analog pre-image, Δt = 5 ms)."""
    return paper_analog().shape


# --- phase of the analog pre-image ---------------------------------------------------------
def hp_phase(f_hz: np.ndarray | float, omega_h: float, zeta_h: float, dt: float) -> np.ndarray:
    """Unwrapped phase (rad) of the HP section at digital ``f_hz``: +π at DC falling to 0."""
    w = _warp(f_hz, dt)
    return np.pi - np.arctan2(2.0 * zeta_h * omega_h * w, omega_h**2 - w**2)


def lp_phase(f_hz: np.ndarray | float, omega_c: float, shape: FilterShape, dt: float) -> np.ndarray:
    """Unwrapped phase (rad) of the all-pole LP at digital ``f_hz``: 0 at DC, down to -order·π/2."""
    w = _warp(f_hz, dt)
    phase = np.zeros_like(w)
    for r, z in shape.lp_pairs:
        wn = omega_c * r
        phase -= np.arctan2(2.0 * z * wn * w, wn**2 - w**2)
    for r in shape.lp_real:
        phase -= np.arctan2(w, omega_c * r)
    return phase


def filter_phase(f_hz: np.ndarray | float, omega_h: float, omega_c: float, shape: FilterShape,
                 dt: float) -> np.ndarray:
    """Unwrapped phase (rad) of HP × LP at digital ``f_hz`` (Hz)."""
    return hp_phase(f_hz, omega_h, shape.hp_damping, dt) + lp_phase(f_hz, omega_c, shape, dt)


def _hp_corner_for_phase(f_hz: float, phase: float, zeta_h: float, dt: float) -> float:
    """ω_h (rad/s) at which the HP has ``phase`` (rad, in (0, π)) at ``f_hz``: closed form.

    With r = Ω/ω_h and ψ = π - phase, the HP phase condition is ``(1 - r²) sin ψ = 2ζ r cos ψ``,
    whose positive root is ``r = (-ζ cos ψ + sqrt(ζ² cos² ψ + sin² ψ)) / sin ψ``.
    """
    psi = math.pi - phase
    s, c = math.sin(psi), math.cos(psi)
    r = (-zeta_h * c + math.sqrt((zeta_h * c) ** 2 + s * s)) / s
    return float(_warp(f_hz, dt)) / r


def paper_mode_phases_deg() -> tuple[float, float]:
    """Unwrapped phase (°) of the printed filter at the paper frame's first two modes
    (:data:`PAPER_MODE_HZ`): +2.96° and -351.38°, Sec. 4.4's "approximately 0 rad" and "2π rad"."""
    pa = paper_analog()
    w_h, w_c = float(_warp(pa.hp_hz, PAPER_DT)), float(_warp(pa.lp_cutoff_hz, PAPER_DT))
    ph = np.degrees(filter_phase(np.asarray(PAPER_MODE_HZ), w_h, w_c, pa.shape, PAPER_DT))
    return float(ph[0]), float(ph[1])


#: The printed filter's phases at the paper frame's modes 1 and 2 (°): the default targets.
PAPER_MODE_PHASES_DEG = paper_mode_phases_deg()


@dataclass(frozen=True)
class FilterSpec:
    """What the designed filter must do, after Sec. 4.4.

    Attributes:
        target_mode: mode (1 = first) the ATMD is tuned to; it passes with ``phase_target_deg``.
        phase_target_deg: phase at the target mode. Default: the printed filter's +2.96° at the
            paper frame's mode 1 (Sec. 4.4: "approximately 0 rad").
        next_phase_target_deg: unwrapped phase at the next mode up. Default: the printed filter's
            -351.38° at mode 2 (Sec. 4.4: "2π rad"; the filter lags). 0° and -360° are the literal
            reading; ``docs/filter_design.md`` compares the two.
        phase_tolerance_deg: largest accepted miss of either phase target (mod 360°).
        max_higher_mode_gain: largest accepted gain at the modes above the next one (attenuated).
        target_gain_range: accepted gain at the target mode (the HP corner must not eat it).
        max_pole_radius: a section pole closer to |z| = 1 than this is refused.
        shape: the normalised HP × LP shape (default: the printed filter's).
    """

    target_mode: int = 1
    phase_target_deg: float = PAPER_MODE_PHASES_DEG[0]
    next_phase_target_deg: float = PAPER_MODE_PHASES_DEG[1]
    phase_tolerance_deg: float = 10.0
    max_higher_mode_gain: float = 0.05
    target_gain_range: tuple[float, float] = (0.5, 2.5)
    max_pole_radius: float = 0.9999
    shape: FilterShape = field(default_factory=paper_shape)

    def __post_init__(self) -> None:
        t = self.target_mode
        if isinstance(t, bool) or not isinstance(t, int | np.integer) or t < 1:
            raise ConfigError(f"filter.design.target_mode: a mode number >= 1, got {self.target_mode!r}")
        for name in ("phase_target_deg", "next_phase_target_deg", "phase_tolerance_deg",
                     "max_higher_mode_gain", "max_pole_radius"):
            if not math.isfinite(float(getattr(self, name))):
                raise ConfigError(f"filter.design.{name}: must be a finite number")
        if not 0 < self.phase_tolerance_deg < 180:
            raise ConfigError(
                f"filter.design.phase_tolerance_deg: in (0, 180), got {self.phase_tolerance_deg}")
        if not 0 < self.max_pole_radius < 1:
            raise ConfigError(f"filter.design.max_pole_radius: in (0, 1), got {self.max_pole_radius}")
        lo, hi = self.target_gain_range
        if not 0 < lo < hi:
            raise ConfigError(
                f"filter.design.target_gain_range: need 0 < low < high, got {self.target_gain_range}")


@dataclass(frozen=True)
class FilterCheck:
    """One design condition: ``value`` against ``limit`` (units in ``name``)."""

    name: str
    value: float
    limit: str
    ok: bool


@dataclass(frozen=True)
class FilterDesign:
    """A designed filter and what it does at every mode.

    Attributes:
        filter: the sections, ready to run and to enter the design model.
        dt: sample time (s).
        target_mode: mode the cut-offs were chosen for (1-based).
        hp_hz, lp_cutoff_hz: HP corner and LP top-pair frequency (Hz, digital).
        mode_frequencies_hz: the building's natural frequencies (Hz).
        mode_gain: |H| at each mode.
        mode_phase_deg: unwrapped phase at each mode (°, exact for the bilinear map).
        max_pole_radius: largest section pole radius.
        checks: the conditions of :class:`FilterSpec`, each with its value.
    """

    filter: IirFilter
    dt: float
    target_mode: int
    hp_hz: float
    lp_cutoff_hz: float
    mode_frequencies_hz: tuple[float, ...]
    mode_gain: tuple[float, ...]
    mode_phase_deg: tuple[float, ...]
    max_pole_radius: float
    checks: tuple[FilterCheck, ...]

    @property
    def ok(self) -> bool:
        return all(c.ok for c in self.checks)

    def report_lines(self) -> list[str]:
        """Human-readable summary (one line per mode, then the checks)."""
        lines = [
            f"designed filter for mode {self.target_mode}: HP 2nd-order at {self.hp_hz:.4f} Hz, "
            f"LP 5th-order with top pair at {self.lp_cutoff_hz:.4f} Hz; {len(self.filter.sos)} sections, "
            f"largest pole radius {self.max_pole_radius:.6f}",
        ]
        for i, (f, g, p) in enumerate(zip(self.mode_frequencies_hz, self.mode_gain, self.mode_phase_deg,
                                          strict=True), start=1):
            lines.append(f"  mode {i:2d} {f:8.4f} Hz: gain {g:8.5f}, phase {p:+9.2f} deg")
        for c in self.checks:
            lines.append(f"  check {c.name}: {c.value:.4g} ({c.limit}) {'ok' if c.ok else 'FAILED'}")
        return lines

    def as_dict(self) -> dict:
        """JSON-ready summary (what ``pcatmd design --json`` can carry)."""
        # Plain floats and bools (numpy scalars are not JSON): json.dumps must take it as it is.
        return {
            "target_mode": int(self.target_mode),
            "hp_hz": float(self.hp_hz),
            "lp_cutoff_hz": float(self.lp_cutoff_hz),
            "sos": [[float(x) for x in row] for row in self.filter.sos],
            "modes": [
                {"mode": i, "frequency_hz": float(f), "gain": float(g), "phase_deg": float(p)}
                for i, (f, g, p) in enumerate(
                    zip(self.mode_frequencies_hz, self.mode_gain, self.mode_phase_deg, strict=True), start=1)
            ],
            "max_pole_radius": float(self.max_pole_radius),
            "checks": [{"name": c.name, "value": float(c.value), "limit": str(c.limit), "ok": bool(c.ok)}
                       for c in self.checks],
            "ok": bool(self.ok),
        }


# --- sections -------------------------------------------------------------------------------
def filter_sections(omega_h: float, omega_c: float, shape: FilterShape, dt: float,
                    gain_frequency_hz: float) -> np.ndarray:
    """Second-order sections ``[b0 b1 b2 1 a1 a2]`` of HP × LP by the bilinear transform.

    Order as :func:`pcatmd_control.filter.iir_filter.paper_sos`: the HP, the LP pairs by pole radius,
    the real pole(s) as first-order sections last. The HP has unit gain at Nyquist and the LP at
    DC (what the bilinear transform keeps of the analog unit gains); the total gain is then
    redistributed so every section but the last has unit gain at ``gain_frequency_hz``, which
    keeps the registers well scaled (only the product matters for the transfer function).
    """
    p_h = omega_h * complex(-shape.hp_damping, math.sqrt(1 - shape.hp_damping**2))
    z_h = _bilinear(p_h, dt)
    a1, a2 = -2.0 * z_h.real, abs(z_h) ** 2
    g = (1.0 - a1 + a2) / 4.0  # unit gain at Nyquist (z = -1)
    rows = [np.array([g, -2.0 * g, g, 1.0, a1, a2])]
    pairs, reals = [], []
    for p in shape.lp_poles(omega_c):
        z = _bilinear(p, dt)
        if p.imag > 0:
            a1, a2 = -2.0 * z.real, abs(z) ** 2
            g = (1.0 + a1 + a2) / 4.0  # unit gain at DC (z = 1)
            pairs.append((abs(z), np.array([g, 2.0 * g, g, 1.0, a1, a2])))
        else:
            a1 = -z.real
            g = (1.0 + a1) / 2.0
            reals.append(np.array([g, g, 0.0, 1.0, a1, 0.0]))
    rows += [row for _, row in sorted(pairs, key=lambda t: t[0])]
    rows += reals
    sos = np.vstack(rows)
    zinv = np.exp(-1j * 2.0 * np.pi * gain_frequency_hz * dt)
    for i in range(len(sos) - 1):
        h = np.polyval(sos[i, 2::-1], zinv) / np.polyval(sos[i, 5:2:-1], zinv)
        g = float(1.0 / abs(h))
        sos[i, :3] *= g
        sos[-1, :3] /= g
    return sos


# --- design ----------------------------------------------------------------------------------
def _wrap_deg(x: float) -> float:
    return (x + 180.0) % 360.0 - 180.0


def design_filter(mode_frequencies_hz: Sequence[float], dt: float,
                  spec: FilterSpec | None = None) -> FilterDesign:
    """Filter of the paper's structure for a building with natural frequencies ``mode_frequencies_hz``.

    Args:
        mode_frequencies_hz: natural frequencies (Hz), any order (sorted here).
        dt: controller sample time (s).
        spec: targets and limits (default: mode 1, 0° there, -360° at mode 2).

    Raises:
        FilterDesignError: the targets cannot be met (names the condition and the numbers), or a
            check of :class:`FilterSpec` fails.
    """
    spec = spec or FilterSpec()
    freqs = np.sort(np.asarray(mode_frequencies_hz, dtype=float).reshape(-1))
    if freqs.size == 0 or not np.all(np.isfinite(freqs)) or np.any(freqs <= 0):
        raise FilterDesignError(f"filter design: needs positive natural frequencies, got {list(freqs)}")
    if not (math.isfinite(dt) and dt > 0):
        raise FilterDesignError(f"filter design: sample time must be > 0 s, got {dt}")
    t = spec.target_mode
    if t > freqs.size:
        raise FilterDesignError(
            f"filter.design.target_mode: mode {t} requested, the building has {freqs.size} modes")
    nyquist = 0.5 / dt
    f_t = float(freqs[t - 1])
    f_next = float(freqs[t]) if t < freqs.size else None
    for name, f in (("target", f_t), ("next", f_next)):
        if f is not None and f >= 0.45 * nyquist:
            raise FilterDesignError(
                f"filter design: {name} mode at {f:.3f} Hz is too close to Nyquist ({nyquist:.1f} Hz at "
                f"Δt = {dt} s); use a shorter sample time")
    shape = spec.shape
    phi_t = math.radians(spec.phase_target_deg)

    def hp_for(omega_c: float) -> float:
        need = phi_t - float(lp_phase(f_t, omega_c, shape, dt))
        if not 0.0 < need < math.pi:
            raise FilterDesignError(
                f"filter design: the low-pass lags {math.degrees(-need + phi_t):.1f} deg at mode {t} "
                f"({f_t:.4f} Hz); a 2nd-order high-pass can lead by 0..180 deg only, so "
                f"{spec.phase_target_deg:g} deg there is out of reach (modes {t} and {t + 1} too close?)")
        return _hp_corner_for_phase(f_t, need, shape.hp_damping, dt)

    paper = paper_analog()
    if f_next is None:
        # No mode above: keep the printed LP-to-target ratio, only the HP is solved.
        omega_c = float(_warp(f_t * paper.lp_cutoff_hz / PAPER_MODE_HZ[0], dt))
    else:
        phi_next = math.radians(spec.next_phase_target_deg)

        def miss(log_ratio: float) -> float:
            omega_c = float(_warp(f_next, dt)) * math.exp(log_ratio)
            try:
                omega_h = hp_for(omega_c)
            except FilterDesignError:
                return math.nan
            return float(filter_phase(f_next, omega_h, omega_c, shape, dt)) - phi_next

        # Imported here, not at the top: every command loads this module with the specimen
        # (config -> filter_config) and scipy.optimize costs 0.3-0.4 s of import.
        from scipy.optimize import brentq

        grid = np.linspace(math.log(0.2), math.log(2.0), 181)
        values = np.array([miss(x) for x in grid])
        roots = []
        for i in range(len(grid) - 1):
            a, b = values[i], values[i + 1]
            if np.isfinite(a) and np.isfinite(b) and a * b <= 0:
                roots.append(brentq(miss, grid[i], grid[i + 1], xtol=1e-14, rtol=1e-14))
        if not roots:
            best = np.nanmin(np.abs(values)) if np.any(np.isfinite(values)) else math.nan
            raise FilterDesignError(
                f"filter design: no low-pass cut-off gives {spec.next_phase_target_deg:.4g} deg at mode "
                f"{t + 1} ({f_next:.4f} Hz) together with {spec.phase_target_deg:.4g} deg at mode {t} "
                f"({f_t:.4f} Hz): modes {t} and {t + 1} are {f_next / f_t:.2f}x apart, the paper's "
                f"shape needs about 2.35x (closest miss {math.degrees(best):.1f} deg)")
        # Several cut-offs can meet the condition: take the one nearest the printed ratio.
        printed = math.log(paper.lp_cutoff_hz / PAPER_MODE_HZ[1])
        log_ratio = min(roots, key=lambda x: abs(x - printed))
        omega_c = float(_warp(f_next, dt)) * math.exp(log_ratio)
    omega_h = hp_for(omega_c)
    return _evaluate(freqs, dt, spec, omega_h, omega_c)


def _evaluate(freqs: np.ndarray, dt: float, spec: FilterSpec, omega_h: float, omega_c: float) -> FilterDesign:
    shape = spec.shape
    t = spec.target_mode
    f_t = float(freqs[t - 1])
    sos = filter_sections(omega_h, omega_c, shape, dt, f_t)
    radii = section_pole_radii(sos)
    rmax = float(np.max(radii))
    checks = [FilterCheck("largest pole radius", rmax, f"< {spec.max_pole_radius}",
                          rmax < spec.max_pole_radius)]
    if rmax >= spec.max_pole_radius:
        # IirFilter would refuse |z| >= 1 anyway; a margin keeps the registers well conditioned.
        raise FilterDesignError(
            f"filter design: a section pole at |z| = {rmax:.7f} (limit {spec.max_pole_radius}); the "
            f"cut-offs ({_unwarp(omega_h, dt):.4f} Hz, {_unwarp(omega_c, dt):.4f} Hz) are too low for "
            f"Δt = {dt} s")
    filt = IirFilter(sos)
    h = filt.frequency_response(freqs, dt)
    gains = np.abs(h)
    phase = np.degrees(filter_phase(freqs, omega_h, omega_c, shape, dt))
    # The analog formula must agree with the running sections (mod 360°): a cheap self-check.
    digital = np.degrees(np.angle(h))
    if np.max(np.abs([_wrap_deg(a - b) for a, b in zip(phase, digital, strict=True)])) > 1e-6:
        raise FilterDesignError("filter design: internal phase check failed (analog and digital disagree)")
    miss_t = _wrap_deg(phase[t - 1] - spec.phase_target_deg)
    checks.append(FilterCheck(f"phase at mode {t} (deg)", float(phase[t - 1]),
                              f"{spec.phase_target_deg:g} ± {spec.phase_tolerance_deg:g}",
                              abs(miss_t) <= spec.phase_tolerance_deg))
    if t < freqs.size:
        miss_n = _wrap_deg(phase[t] - spec.next_phase_target_deg)
        checks.append(FilterCheck(f"phase at mode {t + 1} (deg)", float(phase[t]),
                                  f"{spec.next_phase_target_deg:g} ± {spec.phase_tolerance_deg:g}",
                                  abs(miss_n) <= spec.phase_tolerance_deg))
    lo, hi = spec.target_gain_range
    checks.append(FilterCheck(f"gain at mode {t}", float(gains[t - 1]), f"in [{lo:g}, {hi:g}]",
                              lo <= gains[t - 1] <= hi))
    if t + 1 < freqs.size:
        g_hi = float(np.max(gains[t + 1:]))
        checks.append(FilterCheck(f"largest gain at modes {t + 2}..{freqs.size}", g_hi,
                                  f"<= {spec.max_higher_mode_gain:g}", g_hi <= spec.max_higher_mode_gain))
    design = FilterDesign(
        filter=filt, dt=dt, target_mode=t, hp_hz=_unwarp(omega_h, dt), lp_cutoff_hz=_unwarp(omega_c, dt),
        mode_frequencies_hz=tuple(float(f) for f in freqs), mode_gain=tuple(float(g) for g in gains),
        mode_phase_deg=tuple(float(p) for p in phase), max_pole_radius=rmax, checks=tuple(checks),
    )
    failed = [c for c in checks if not c.ok]
    if failed:
        raise FilterDesignError(
            "filter design: " + "; ".join(f"{c.name} = {c.value:.4g}, needs {c.limit}" for c in failed))
    return design


def design_filter_for_building(building: ShearBuilding, dt: float,
                               spec: FilterSpec | None = None) -> FilterDesign:
    """:func:`design_filter` on the bare frame's natural frequencies (as Table 1 and Sec. 4.4 do)."""
    return design_filter([float(f) for f in building.natural_frequencies_hz()], dt, spec)
