"""Record processing: exact PGA scaling, anti-aliased resampling, baseline correction.

The order :func:`pcatmd_sim.ground_motions.load_record` applies is
``baseline_correct -> resample -> scale_to_pga``: scaling last keeps the requested PGA exact.

The resampler is written in numpy (:func:`kaiser_lowpass`, :func:`resample_poly`), the same
design and algorithm as ``scipy.signal.kaiserord`` / ``firwin`` / ``resample_poly`` (the tests hold
it to them to 1e-12): importing ``scipy.signal`` costs about 0.5 s of CPU, a third of ``pcatmd
simulate --record all``, and loading a record needs nothing else from it.
"""

from __future__ import annotations

import dataclasses
import math
from fractions import Fraction

import numpy as np

from .records import GAL, G, GroundMotion, RecordError

#: unit name -> factor to m/s²
PGA_UNITS = {"gal": GAL, "g": G, "m/s2": 1.0, "m/s²": 1.0}


def pga_to_si(pga: float, unit: str = "gal") -> float:
    """A PGA value in ``unit`` ("gal", "g" or "m/s2") converted to m/s²."""
    if unit not in PGA_UNITS:
        raise RecordError(f"pga unit must be one of {sorted(PGA_UNITS)}, got {unit!r}")
    try:
        value = float(pga)
    except (TypeError, ValueError):
        raise RecordError(f"pga must be a number, got {pga!r}") from None
    if not (np.isfinite(value) and value > 0):
        raise RecordError(f"pga must be a positive finite number of {unit}, got {pga!r}")
    return value * PGA_UNITS[unit]


def scale_to_pga(record: GroundMotion, pga: float, unit: str = "gal") -> GroundMotion:
    """The record scaled so that max|a| equals ``pga`` (in ``unit``) exactly.

    A plain multiplication can land one ulp off the target; the scaled samples are therefore
    clipped to ±target (a change of at most one ulp), which makes ``result.pga == target`` hold
    in floating point.
    """
    target = pga_to_si(pga, unit)
    peak = record.pga
    if peak <= 0:
        raise RecordError(f"{record.name}: cannot scale an all-zero record to a PGA")
    factor = target / peak
    accel = np.clip(record.accel * factor, -target, target)
    k = int(np.argmax(np.abs(accel)))
    accel[k] = np.copysign(target, accel[k])
    prov = dict(record.provenance)
    prov["scaling"] = {
        "target_pga": float(pga),
        "unit": unit,
        "target_pga_m_s2": target,
        "factor": factor,
        "pga_before_m_s2": peak,
    }
    return dataclasses.replace(record, accel=accel, provenance=prov)


def _ratio(dt_in: float, dt_out: float) -> tuple[int, int]:
    """(up, down) with up/down = dt_in/dt_out exactly enough (1e-9 relative)."""
    ratio = Fraction(dt_in / dt_out).limit_denominator(1000)
    if ratio <= 0 or abs(float(ratio) - dt_in / dt_out) > 1e-9 * (dt_in / dt_out):
        raise RecordError(f"cannot resample from dt={dt_in} s to dt={dt_out} s: the ratio is not rational")
    return ratio.numerator, ratio.denominator


#: anti-aliasing FIR design: pass band to 80 % of the lower Nyquist frequency (40 Hz at 200 -> 100 Hz),
#: stop band from 100 % of it, 80 dB stop-band attenuation (Kaiser window, scipy.signal.kaiserord).
AA_PASS, AA_STOP, AA_ATTEN_DB = 0.8, 1.0, 80.0


def antialias_fir(up: int, down: int) -> np.ndarray:
    """Linear-phase low-pass FIR for ``resample_poly(x, up, down)``, at the upsampled rate.

    Cutoff midway between AA_PASS and AA_STOP of the lower of the input/output Nyquist frequencies;
    odd length, so its delay is an integer number of samples and resample_poly compensates it.
    """
    m = max(up, down)
    return kaiser_lowpass(AA_ATTEN_DB, (AA_STOP - AA_PASS) / m, 0.5 * (AA_PASS + AA_STOP) / m, odd=True)


def kaiser_lowpass(atten_db: float, width: float, cutoff: float, odd: bool = False) -> np.ndarray:
    """Kaiser-window linear-phase low-pass FIR, unit gain at DC.

    ``width`` (transition band) and ``cutoff`` are fractions of the Nyquist frequency. The length
    and β follow Kaiser's formulas (as ``scipy.signal.kaiserord(atten_db, width)``: β = 0.1102·(A −
    8.7) above 50 dB, 0.5842·(A − 21)^0.4 + 0.07886·(A − 21) above 21 dB, else 0; N = ⌈(A − 7.95) /
    (2.285·π·width) + 1⌉, made odd when ``odd``); the taps are the windowed ideal low-pass
    ``cutoff·sinc(cutoff·m)`` scaled to a DC gain of 1 (as ``scipy.signal.firwin``).
    """
    a = abs(float(atten_db))
    if a < 8:
        raise RecordError(f"FIR design: attenuation must be >= 8 dB, got {atten_db}")
    if a > 50:
        beta = 0.1102 * (a - 8.7)
    elif a > 21:
        beta = 0.5842 * (a - 21) ** 0.4 + 0.07886 * (a - 21)
    else:
        beta = 0.0
    numtaps = math.ceil((a - 7.95) / 2.285 / (math.pi * width) + 1)
    if odd:
        numtaps |= 1
    m = np.arange(numtaps) - 0.5 * (numtaps - 1)
    h = cutoff * np.sinc(cutoff * m) * np.kaiser(numtaps, beta)
    return h / h.sum()


def resample_poly(x: np.ndarray, up: int, down: int, h: np.ndarray) -> np.ndarray:
    """``x`` upsampled by ``up``, filtered by the FIR ``h`` (odd length, at the upsampled rate),
    downsampled by ``down``; ``ceil(len(x)·up/down)`` samples, the filter's delay removed.

    The algorithm (and the zero padding around the record) of ``scipy.signal.resample_poly(x, up,
    down, window=h)``: zeros stuffed between the samples, one full convolution (numpy, C), every
    ``down``-th sample kept, starting where the centre tap of ``h`` lines up with sample 0.
    """
    g = math.gcd(up, down)
    up, down = up // g, down // g
    x = np.asarray(x, dtype=float)
    if up == down == 1:
        return x.copy()
    n_out = -(-x.size * up // down)
    half = (h.size - 1) // 2
    pre = down - half % down  # zeros in front of h, so that output samples fall on the centre tap
    start = (half + pre) // down
    hp = np.concatenate([np.zeros(pre), h * up])
    xu = np.zeros(x.size * up)
    xu[::up] = x
    y = np.convolve(xu, hp)[::down][start : start + n_out]
    if y.size < n_out:  # the tail: the convolution of the zero padding that follows the record
        y = np.concatenate([y, np.zeros(n_out - y.size)])
    return y


#: Most samples a resampled record may have (as many as the longest synthetic record).
MAX_RESAMPLED = 1e6


def resample(record: GroundMotion, dt: float = 0.005) -> GroundMotion:
    """The record resampled to ``dt`` (s), band-limited.

    Polyphase filtering (:func:`resample_poly`, rational ratio up/down): the signal is
    upsampled by ``up``, low-pass filtered by :func:`antialias_fir` — pass band flat to 80 % of the
    lower of the two Nyquist frequencies, −80 dB from 100 % of it — and downsampled by ``down``. When
    decimating (e.g. 400 Hz -> 200 Hz) this is the anti-aliasing step; when upsampling
    (100 Hz -> 200 Hz) it is the interpolation filter. The FIR is linear-phase and its delay is
    compensated, so samples stay time-aligned. The record length becomes ceil(n·up/down).
    """
    if not (np.isfinite(dt) and dt > 0):
        raise RecordError(f"resample: dt must be a positive number of seconds, got {dt!r}")
    if abs(record.dt - dt) <= 1e-12 * dt:
        return dataclasses.replace(record, dt=dt)
    n_out = record.accel.size * record.dt / dt
    if n_out > MAX_RESAMPLED:
        # an hour at 200 Hz is 7.2e5 samples: more is a dt in the wrong unit, and would take minutes
        raise RecordError(f"{record.name}: resampling {record.accel.size * record.dt:g} s from dt = "
                          f"{record.dt:g} s to dt = {dt:g} s gives {n_out:.3g} samples; at most "
                          f"{MAX_RESAMPLED:.0e}")
    up, down = _ratio(record.dt, dt)
    h = antialias_fir(up, down)
    accel = resample_poly(record.accel, up, down, h)
    prov = dict(record.provenance)
    step = (
        f"resampled {1 / record.dt:g} Hz -> {1 / dt:g} Hz (resample_poly up={up} down={down}, "
        f"{h.size}-tap Kaiser FIR, flat to {AA_PASS:.0%} of the lower Nyquist, -{AA_ATTEN_DB:g} dB above it)"
    )
    prov["processing"] = [*prov.get("processing", []), step]
    return dataclasses.replace(record, accel=accel, dt=dt, provenance=prov)


def baseline_correct(record: GroundMotion, order: int = 2) -> GroundMotion:
    """Remove the polynomial trend of the velocity (least squares, degree ``order``).

    The velocity v = ∫a dt (trapezoidal) of a raw record drifts because of a small offset and
    instrument tilt; fitting v(t) ≈ Σ c_j t^j (j = 0…order) and subtracting the derivative
    Σ j·c_j t^(j−1) from the acceleration leaves a velocity with no polynomial trend — the
    classical correction (e.g. Boore 2001, BSSA 91(5)). order = 2 corrects a constant-plus-linear
    error in acceleration. With order = 0 nothing changes (a constant velocity has no derivative).
    """
    if order < 0:
        raise RecordError(f"baseline_correct: order must be >= 0, got {order}")
    t = record.t
    a = record.accel
    v = np.concatenate(([0.0], np.cumsum(0.5 * (a[1:] + a[:-1]) * record.dt)))
    # scale time to [0, 1] so the Vandermonde fit is well conditioned
    tau = t / max(t[-1], record.dt)
    coeffs = np.polynomial.polynomial.polyfit(tau, v, order)
    dcoeffs = np.polynomial.polynomial.polyder(coeffs) / max(t[-1], record.dt)
    correction = np.polynomial.polynomial.polyval(tau, dcoeffs) if dcoeffs.size else np.zeros_like(a)
    prov = dict(record.provenance)
    step = f"baseline: removed degree-{order} least-squares polynomial trend of velocity"
    prov["processing"] = [*prov.get("processing", []), step]
    return dataclasses.replace(record, accel=a - correction, provenance=prov)


def taper(record: GroundMotion, seconds: float = 0.5) -> GroundMotion:
    """Cosine (Tukey) taper of ``seconds`` at both ends, so a record starts and ends at rest."""
    n = record.accel.size
    m = min(round(seconds / record.dt), n // 2)
    if m < 1:
        return record
    w = np.ones(n)
    ramp = 0.5 * (1 - np.cos(np.pi * np.arange(m) / m))
    w[:m] = ramp
    w[n - m:] = ramp[::-1]
    return dataclasses.replace(record, accel=record.accel * w)
