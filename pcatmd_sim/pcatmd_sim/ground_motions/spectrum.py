"""Linear elastic response spectra of a ground motion.

For each period T the SDOF oscillator ``ü + 2ζω u̇ + ω² u = −a_g(t)`` (u relative displacement, m;
ω = 2π/T) is integrated *exactly* for an acceleration that is piecewise linear between samples —
the assumption of Nigam & Jennings (1969, BSSA 59(2)). The exact step comes from the exponential of
the augmented matrix ``[[A, b, 0], [0, 0, 1], [0, 0, 0]]·dt`` (state [u, u̇, a_g, ȧ_g]); the
recurrence ``z[k+1] = Φ z[k] + B0 a[k] + B1 a[k+1]`` is then run as one IIR filter per period
(scipy.signal.lfilter), so the cost is that of a C loop over samples per period.

Pseudo-spectral acceleration PSA(T) = ω²·max|u| (m/s²); as T → 0 it tends to the PGA.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import linalg, signal

from .records import GroundMotion, RecordError

DEFAULT_PERIODS = np.logspace(np.log10(0.02), np.log10(5.0), 120)


@dataclass(frozen=True)
class ResponseSpectrum:
    periods: np.ndarray  # s
    damping: float  # ratio of critical
    sd: np.ndarray  # spectral displacement max|u|, m
    psa: np.ndarray  # pseudo-acceleration ω²·Sd, m/s²
    psv: np.ndarray  # pseudo-velocity ω·Sd, m/s


def _sdof_filter(omega: float, zeta: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """(b, a) of the exact piecewise-linear-input map a_g[k] -> u[k]."""
    A = np.array([[0.0, 1.0], [-(omega**2), -2.0 * zeta * omega]])
    M = np.zeros((4, 4))
    M[:2, :2] = A
    M[1, 2] = -1.0  # b = [0, -1]: the ground acceleration enters with a minus sign
    M[2, 3] = 1.0
    E = linalg.expm(M * dt)
    phi, g_p, g_q = E[:2, :2], E[:2, 2], E[:2, 3]
    b1 = g_q / dt
    b0 = g_p - b1
    # z[k] = w[k] + b1 a[k],  w[k+1] = Φ w[k] + (Φ b1 + b0) a[k]
    num, den = signal.ss2tf(phi, (phi @ b1 + b0)[:, None], np.array([[1.0, 0.0]]), np.array([[b1[0]]]))
    return num[0], den


def sdof_displacement(accel: np.ndarray, dt: float, period: float, damping: float = 0.05) -> np.ndarray:
    """Relative displacement history u[k] (m) of one oscillator, starting at rest."""
    b, a = _sdof_filter(2 * np.pi / period, damping, dt)
    return signal.lfilter(b, a, accel)


def response_spectrum(
    record: GroundMotion | np.ndarray,
    dt: float | None = None,
    periods: np.ndarray | None = None,
    damping: float = 0.05,
) -> ResponseSpectrum:
    """Response spectrum of a record (5 % damping by default).

    Args:
        record: a GroundMotion, or an acceleration array (m/s²) with ``dt`` given.
        dt: sampling interval, s (only with an array).
        periods: oscillator periods, s (> 0); default 120 log-spaced from 0.02 to 5 s.
        damping: ratio of critical, 0 <= ζ < 1.
    """
    if isinstance(record, GroundMotion):
        accel, dt = record.accel, record.dt
    else:
        accel = np.asarray(record, dtype=float)
        if dt is None or not (np.isfinite(dt) and dt > 0):
            raise RecordError(f"response_spectrum: dt must be a positive number of seconds, got {dt!r}")
    periods = DEFAULT_PERIODS if periods is None else np.asarray(periods, dtype=float)
    if periods.ndim != 1 or periods.size == 0 or not np.all(np.isfinite(periods)) or np.any(periods <= 0):
        raise RecordError("response_spectrum: periods must be a non-empty 1-D array of positive seconds")
    if not (0 <= damping < 1):
        raise RecordError(f"response_spectrum: damping must be in [0, 1), got {damping}")
    # trailing zeros (free vibration) so the peak after the record's end is caught, as is customary
    pad = int(np.ceil(max(periods.max(), 1.0) / dt))
    a = np.concatenate([accel, np.zeros(pad)])
    sd = np.empty(periods.size)
    for i, T in enumerate(periods):
        sd[i] = np.max(np.abs(sdof_displacement(a, dt, T, damping)))
    omega = 2 * np.pi / periods
    return ResponseSpectrum(periods=periods, damping=damping, sd=sd, psa=omega**2 * sd, psv=omega * sd)
