"""A standard record suite at a stated design level: every horizontal component of a FEMA P695 set
(FEMA P695, *Quantification of Building Seismic Performance Factors*, 2009, App. A: far-field 22
records × 2 components), each scaled so that its 5 %-damped pseudo-spectral acceleration at the
building's first period equals the stated level.

Scaling every record to one Sa(T1) removes the record-to-record scatter of intensity at the period
that matters most and leaves that of spectral shape, which is what a comparison of controllers
over a suite should see (FEMA P695 scales the set's median instead; for ratios such as RL1/RL2 of a
linear structure the two give the same numbers, for strokes and forces this one is the stated level
on every record).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .hdf5_records import SETS, record_ids
from .library import load_record
from .records import G, GroundMotion, RecordError
from .spectrum import response_spectrum


def suite_names(set_name: str = "farfield") -> list[str]:
    """``fema:<set>:<id>:<a|b>`` of every component of a FEMA P695 set."""
    if set_name not in SETS:
        raise RecordError(f"--suite: one of {', '.join(SETS)}, got {set_name!r}")
    return [f"fema:{set_name}:{i}:{c}" for i in record_ids(set_name) for c in ("a", "b")]


def spectral_acceleration(record: GroundMotion, period_s: float, damping: float = 0.05) -> float:
    """Pseudo-spectral acceleration ``ω²·Sd`` (m/s²) of ``record`` at ``period_s`` (s)."""
    return float(response_spectrum(record, periods=np.array([period_s]), damping=damping).psa[0])


def scale_to_sa(record: GroundMotion, period_s: float, sa_g: float, damping: float = 0.05) -> GroundMotion:
    """``record`` scaled so that its pseudo-spectral acceleration at ``period_s`` (s) is ``sa_g``
    (g); the factor and target are in its provenance."""
    if not (np.isfinite(sa_g) and sa_g > 0):
        raise RecordError(f"--sa-g: must be a positive number of g, got {sa_g}")
    sa = spectral_acceleration(record, period_s, damping)
    if not sa > 0:
        raise RecordError(f"{record.name}: zero spectral acceleration at {period_s:g} s, cannot scale")
    factor = sa_g * G / sa
    prov = dict(record.provenance)
    prov["scaling"] = {"target_sa_g": float(sa_g), "period_s": float(period_s), "damping": damping,
                       "factor": float(factor), "sa_before_m_s2": sa}
    return dataclasses.replace(record, accel=record.accel * factor, provenance=prov)


def design_level_suite(period_s: float, sa_g: float, dt: float, set_name: str = "farfield"
                       ) -> list[GroundMotion]:
    """Every component of the set at ``dt`` (s), each scaled to Sa(``period_s``) = ``sa_g`` (g)."""
    return [scale_to_sa(load_record(n, dt=dt), period_s, sa_g) for n in suite_names(set_name)]


def strong_motion_psd(accel: np.ndarray, dt: float, band_hz: tuple[float, float]) -> float:
    """One-sided PSD (m²/s³) of a ground acceleration (m/s²) averaged over ``band_hz`` (Hz), on its
    strong-motion part (5-95 % of the Arias intensity): ``2·|Δt·FFT|²/T`` of that window. The
    measure the tall configs' ``design.response_limits.ground_psd_m2_s3`` is set by (their comments)."""
    a = np.asarray(accel, dtype=float)
    cum = np.cumsum(a * a)
    if not cum[-1] > 0:
        raise RecordError("strong-motion PSD: the record is all zeros")
    i0, i1 = np.searchsorted(cum, [0.05 * cum[-1], 0.95 * cum[-1]])
    seg = a[i0:i1 + 1]
    spec = 2.0 * np.abs(np.fft.rfft(seg) * dt) ** 2 / (seg.size * dt)
    f = np.fft.rfftfreq(seg.size, dt)
    sel = (f >= band_hz[0]) & (f <= band_hz[1])
    return float(np.mean(spec[sel]))


def design_psd(records: list[GroundMotion] | list[np.ndarray], dt: float, f1_hz: float) -> float:
    """The design excitation of a suite: the median over its records of :func:`strong_motion_psd`
    in the band 0.6-1.6 × the first-mode frequency ``f1_hz`` (the tall configs' 0.3-0.8 Hz at
    0.5 Hz), m²/s³."""
    band = (0.6 * f1_hz, 1.6 * f1_hz)
    vals = [strong_motion_psd(getattr(r, "accel", r), dt, band) for r in records]
    return float(np.median(vals))
