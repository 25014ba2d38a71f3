"""Synthetic ground motions: filtered white noise, a near-fault pulse, a sine sweep.

Entry point :func:`synthetic_record` (also reachable through ``load_record("synthetic:<kind>?k=v&...")``):

``kanai_tajimi``
    White noise through the Kanai–Tajimi soil filter (Kanai 1957; Tajimi 1960)
    ``H(s) = (2ζg ωg s + ωg²) / (s² + 2ζg ωg s + ωg²)``; one-sided PSD of the output
    ``S(ω) = S0·|H(jω)|²``. Defaults ωg = 15 rad/s, ζg = 0.6 (firm soil, Der Kiureghian &
    Neuenhofer 1992, EESD 21(8), Table of soil parameters; medium soil 10 / 0.4, soft 5 / 0.2 —
    choose with ``site=firm|medium|soft``).
``clough_penzien``
    Kanai–Tajimi followed by the Clough–Penzien high-pass ``s² / (s² + 2ζf ωf s + ωf²)``
    (Clough & Penzien, Dynamics of Structures, 1975/1993) which removes the unbounded
    low-frequency displacement of the Kanai–Tajimi model; defaults ωf = 1.5 rad/s, ζf = 0.6
    (firm soil, same source; medium 1.0 / 0.6, soft 0.5 / 0.6).
    Both accept ``envelope=none`` (stationary) or ``envelope=jennings`` (default): the
    Jennings, Housner & Tsai (1968) envelope — (t/t1)² rise, flat to t2, then exp(−c(t − t2)) — with
    t1 = 0.1·duration, t2 = 0.5·duration and c chosen so the envelope ends at 0.05.
``pulse``
    Mavroeidis & Papageorgiou (2003, BSSA 93(3)) near-fault velocity pulse
    ``v(t) = A/2·[1 + cos(2π fp (t−t0)/γ)]·cos(2π fp (t−t0) + ν)`` for |t − t0| ≤ γ/(2 fp), 0 otherwise;
    the acceleration is its exact derivative. Parameters A (m/s), fp (Hz), gamma (> 1), nu (rad), t0 (s).
``sine_sweep``
    Constant-acceleration-amplitude sweep (scipy.signal.chirp) from f0 to f1 Hz, ``method=logarithmic``
    (default) or ``linear``, with a 0.5 s cosine taper at each end: the input for FRF identification.

The white noise comes from ``numpy.random.default_rng(seed)`` so a seed repeats bit for bit.
"""

from __future__ import annotations

import math
from urllib.parse import parse_qsl

import numpy as np
from scipy import signal

from .records import GroundMotion, RecordError

SYNTHETIC_KINDS = {
    "kanai_tajimi": "Kanai-Tajimi filtered white noise (seed; envelope=jennings|none; site=firm|medium|soft)",
    "clough_penzien": "Clough-Penzien filtered white noise (seed; envelope=jennings|none; site=...)",
    "pulse": "Mavroeidis-Papageorgiou near-fault velocity pulse (A m/s, fp Hz, gamma, nu rad, t0 s)",
    "sine_sweep": "sine sweep for FRF identification (f0, f1 Hz, amplitude m/s2, method=logarithmic|linear)",
}

#: Der Kiureghian & Neuenhofer (1992): (ωg rad/s, ζg, ωf rad/s, ζf)
SITES = {"firm": (15.0, 0.6, 1.5, 0.6), "medium": (10.0, 0.4, 1.0, 0.6), "soft": (5.0, 0.2, 0.5, 0.6)}

#: Longest synthetic record (samples): far beyond any earthquake (the paper's run 30-90 s), small
#: enough to stay in memory (8 MB per array).
MAX_SAMPLES = 1e6

_FLOAT_PARAMS = {"duration", "S0", "wg", "zg", "wf", "zf", "A", "fp", "gamma", "nu", "t0", "f0", "f1",
                 "amplitude", "taper"}
_INT_PARAMS = {"seed"}
_STR_PARAMS = {"envelope", "site", "method"}
#: A seed is what numpy's SeedSequence takes and a ROS int64 parameter carries: 0 .. 2**63 - 1.
MAX_SEED = 2**63 - 1


def parse_synthetic_spec(spec: str) -> tuple[str, dict]:
    """``"synthetic:kanai_tajimi?seed=1&duration=30"`` -> ("kanai_tajimi", {"seed": 1, "duration": 30.0})."""
    body = spec.split(":", 1)[1] if spec.startswith("synthetic:") else spec
    kind, _, query = body.partition("?")
    params: dict = {}
    for key, value in parse_qsl(query, keep_blank_values=True, strict_parsing=False):
        if key in params:  # the last one would win silently, as a duplicated YAML key would
            raise RecordError(f"{spec}: parameter {key!r} given twice; give each parameter once")
        if key in _INT_PARAMS or key in _FLOAT_PARAMS:
            whole = key in _INT_PARAMS
            try:
                params[key] = (int if whole else float)(value)
            except ValueError:
                raise RecordError(f"{spec}: parameter {key}={value!r} is not "
                                  f"{'an integer' if whole else 'a number'}") from None
            if whole and not 0 <= params[key] <= MAX_SEED:
                raise RecordError(f"{spec}: parameter {key}={value} must be a whole number in 0..{MAX_SEED}")
            if not whole and not math.isfinite(params[key]):  # nan/inf: a record of NaN, or none
                raise RecordError(f"{spec}: parameter {key}={value!r} must be a finite number")
        elif key in _STR_PARAMS:
            params[key] = value
        else:
            raise RecordError(f"{spec}: unknown parameter {key!r}")
    return kind, params


def _positive(name: str, value: float) -> float:
    if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
        raise RecordError(f"synthetic: {name} must be a positive number, got {value!r}")
    return float(value)


def _below_nyquist(kind: str, name: str, w: float, dt: float) -> float:
    """A filter frequency ``w`` (rad/s) below the Nyquist frequency π/dt (the bilinear map is only
    defined there; a huge one overflowed)."""
    if not w < math.pi / dt:
        raise RecordError(f"synthetic {kind}: {name} = {w:g} rad/s must be below the Nyquist frequency "
                          f"{math.pi / dt:g} rad/s of dt = {dt:g} s")
    return w


def _damping(kind: str, name: str, z: float) -> float:
    if not z <= 10:
        raise RecordError(f"synthetic {kind}: {name} = {z:g} is a damping ratio: at most 10")
    return z


def kanai_tajimi_psd(omega: np.ndarray, S0: float = 1.0, wg: float = 15.0, zg: float = 0.6) -> np.ndarray:
    """Kanai–Tajimi PSD S0·(ωg⁴ + 4ζg²ωg²ω²) / ((ωg² − ω²)² + 4ζg²ωg²ω²), units of S0."""
    w2 = np.asarray(omega, dtype=float) ** 2
    num = wg**4 + 4 * zg**2 * wg**2 * w2
    return S0 * num / ((wg**2 - w2) ** 2 + 4 * zg**2 * wg**2 * w2)


def clough_penzien_psd(omega, S0=1.0, wg=15.0, zg=0.6, wf=1.5, zf=0.6) -> np.ndarray:
    """Kanai–Tajimi PSD times the Clough–Penzien high-pass ω⁴ / ((ωf² − ω²)² + 4ζf²ωf²ω²)."""
    w2 = np.asarray(omega, dtype=float) ** 2
    hp = w2**2 / ((wf**2 - w2) ** 2 + 4 * zf**2 * wf**2 * w2)
    return kanai_tajimi_psd(omega, S0, wg, zg) * hp


def jennings_envelope(t: np.ndarray, t1: float, t2: float, c: float) -> np.ndarray:
    """Jennings, Housner & Tsai (1968) envelope: (t/t1)² for t < t1, 1 to t2, exp(−c(t − t2)) after."""
    e = np.ones_like(t)
    e[t < t1] = (t[t < t1] / t1) ** 2
    e[t > t2] = np.exp(-c * (t[t > t2] - t2))
    return e


def _filtered_noise(kind: str, dt: float, duration: float, seed: int, S0: float, site: str,
                    wg: float | None, zg: float | None, wf: float | None, zf: float | None,
                    envelope: str) -> tuple[np.ndarray, dict]:
    if site not in SITES:
        raise RecordError(f"synthetic {kind}: site must be one of {', '.join(SITES)}, got {site!r}")
    d_wg, d_zg, d_wf, d_zf = SITES[site]
    wg = _below_nyquist(kind, "wg", _positive("wg", d_wg if wg is None else wg), dt)
    zg = _damping(kind, "zg", _positive("zg", d_zg if zg is None else zg))
    n = round(duration / dt) + 1
    rng = np.random.default_rng(seed)
    # Discrete white noise whose one-sided PSD is S0 over 0 … π/dt rad/s: variance S0·π/dt
    # (σ² = ∫₀^{ωN} S0 dω, ωN = π/dt).
    if S0 > 10:  # (m/s²)²·s/rad: the default 1e-3 gives a strong-motion record; 10 is 100 times stronger
        raise RecordError(f"synthetic {kind}: S0 = {S0:g} (m/s²)²·s/rad must be at most 10 (default 1e-3)")
    w = rng.standard_normal(n) * math.sqrt(S0 * math.pi / dt)
    num, den = [2 * zg * wg, wg**2], [1.0, 2 * zg * wg, wg**2]
    params = {"S0": S0, "wg_rad_s": wg, "zg": zg, "site": site}
    if kind == "clough_penzien":
        wf = _below_nyquist(kind, "wf", _positive("wf", d_wf if wf is None else wf), dt)
        zf = _damping(kind, "zf", _positive("zf", d_zf if zf is None else zf))
        num = np.polymul(num, [1.0, 0.0, 0.0])
        den = np.polymul(den, [1.0, 2 * zf * wf, wf**2])
        params.update({"wf_rad_s": wf, "zf": zf})
    # Bilinear (Tustin) discretisation: frequency warping tan(ωdt/2)·2/dt is 0.05 % at ωg = 15 rad/s
    # and 200 Hz, so the shaped PSD sits where the continuous model puts it.
    b, a = signal.bilinear(num, den, fs=1 / dt)
    x = signal.lfilter(b, a, w)
    t = np.arange(n) * dt
    if envelope == "jennings":
        t1, t2 = 0.1 * duration, 0.5 * duration
        c = math.log(1 / 0.05) / max(duration - t2, dt)
        x = x * jennings_envelope(t, t1, t2, c)
        params["envelope"] = {"model": "Jennings, Housner & Tsai 1968", "t1_s": t1, "t2_s": t2, "c_1_s": c}
    elif envelope == "none":
        params["envelope"] = "none (stationary)"
    else:
        raise RecordError(f"synthetic {kind}: envelope must be 'jennings' or 'none', got {envelope!r}")
    return x, params


def mavroeidis_pulse(t: np.ndarray, A: float, fp: float, gamma: float, nu: float, t0: float):
    """(acceleration m/s², velocity m/s) of the Mavroeidis–Papageorgiou (2003) pulse at times t."""
    tau = t - t0
    inside = np.abs(tau) <= gamma / (2 * fp)
    w = 2 * math.pi * fp
    env = 1 + np.cos(w * tau / gamma)
    vel = np.where(inside, 0.5 * A * env * np.cos(w * tau + nu), 0.0)
    acc = np.where(
        inside,
        -0.5 * A * ((w / gamma) * np.sin(w * tau / gamma) * np.cos(w * tau + nu)
                    + env * w * np.sin(w * tau + nu)),
        0.0,
    )
    return acc, vel


def synthetic_record(
    kind: str, dt: float = 0.005, duration: float = 30.0, seed: int = 0, **params
) -> GroundMotion:
    """Generate a synthetic ground motion (m/s², sampled at ``dt`` s, ``duration`` s long).

    kanai_tajimi / clough_penzien: ``seed``, ``S0`` (one-sided PSD of the input white noise,
    (m/s²)²·s/rad, default 1e-3), ``site`` (firm|medium|soft), ``wg``, ``zg``, ``wf``, ``zf`` override
    the site values, ``envelope`` (jennings|none). pulse: ``A`` = 0.3 m/s, ``fp`` = 1.0 Hz, ``gamma`` = 2.0,
    ``nu`` = 0 rad, ``t0`` = duration/3 s. sine_sweep: ``f0`` = 0.5 Hz, ``f1`` = 20 Hz,
    ``amplitude`` = 0.5 m/s², ``method`` = logarithmic|linear, ``taper`` = 0.5 s.
    """
    dt = _positive("dt", dt)
    duration = _positive("duration", duration)
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed <= MAX_SEED:
        raise RecordError(f"synthetic {kind}: seed must be a whole number in 0..{MAX_SEED}, got {seed!r}")
    for key, value in params.items():
        if key in _FLOAT_PARAMS and not (isinstance(value, int | float) and math.isfinite(value)):
            raise RecordError(f"synthetic {kind}: {key} must be a finite number, got {value!r}")
    if duration / dt > MAX_SAMPLES:
        raise RecordError(f"synthetic {kind}: duration {duration:g} s at dt {dt:g} s is {duration / dt:.3g} "
                          f"samples; at most {MAX_SAMPLES:.0e} (an hour at 200 Hz is 7.2e5)")
    n = round(duration / dt) + 1
    t = np.arange(n) * dt
    allowed = {
        "kanai_tajimi": {"S0", "site", "wg", "zg", "envelope"},
        "clough_penzien": {"S0", "site", "wg", "zg", "wf", "zf", "envelope"},
        "pulse": {"A", "fp", "gamma", "nu", "t0"},
        "sine_sweep": {"f0", "f1", "amplitude", "method", "taper"},
    }
    if kind not in allowed:
        raise RecordError(f"unknown synthetic kind {kind!r}; one of {', '.join(allowed)}")
    extra = set(params) - allowed[kind]
    if extra:
        raise RecordError(f"synthetic {kind}: unknown parameter(s) {', '.join(sorted(extra))}")
    prov: dict = {"source": "synthetic", "model": kind, "dt_s": dt, "duration_s": duration,
                  "licence": "generated by pcatmd (no third-party data)"}
    if kind in ("kanai_tajimi", "clough_penzien"):
        accel, p = _filtered_noise(
            kind, dt, duration, int(seed), _positive("S0", params.get("S0", 1e-3)),
            params.get("site", "firm"),
            params.get("wg"), params.get("zg"), params.get("wf"), params.get("zf"),
            params.get("envelope", "jennings"),
        )
        prov.update(p, seed=int(seed), noise="numpy.random.default_rng(seed).standard_normal",
                    reference="Kanai 1957; Tajimi 1960; Clough & Penzien 1975; parameters Der Kiureghian & "
                              "Neuenhofer 1992")
    elif kind == "pulse":
        A = float(params.get("A", 0.3))
        if A == 0:
            raise RecordError("synthetic pulse: A must not be 0 m/s (a pulse of zero velocity is no "
                              "ground motion)")
        fp = _positive("fp", params.get("fp", 1.0))
        if fp >= 0.5 / dt:
            raise RecordError(f"synthetic pulse: fp = {fp:g} Hz must be below the Nyquist frequency "
                              f"{0.5 / dt:g} Hz")
        if abs(A) > 100:
            raise RecordError(f"synthetic pulse: A = {A:g} m/s must be at most 100 m/s in size (default 0.3)")
        gamma = float(params.get("gamma", 2.0))
        if not gamma > 1:
            raise RecordError(f"synthetic pulse: gamma must be > 1, got {gamma}")
        nu = float(params.get("nu", 0.0))
        t0 = float(params.get("t0", duration / 3))
        accel, _ = mavroeidis_pulse(t, A, fp, gamma, nu, t0)
        prov.update(A_m_s=A, fp_hz=fp, gamma=gamma, nu_rad=nu, t0_s=t0,
                    reference="Mavroeidis & Papageorgiou 2003, BSSA 93(3):1099-1131")
    else:
        f0 = _positive("f0", params.get("f0", 0.5))
        f1 = _positive("f1", params.get("f1", 20.0))
        if f1 >= 0.5 / dt:
            raise RecordError(
                f"synthetic sine_sweep: f1 = {f1} Hz must be below the Nyquist frequency {0.5 / dt} Hz"
            )
        amp = _positive("amplitude", params.get("amplitude", 0.5))
        if amp > 1000:
            raise RecordError(f"synthetic sine_sweep: amplitude = {amp:g} m/s² must be at most 1000 "
                              "(default 0.5)")
        method = params.get("method", "logarithmic")
        if method not in ("logarithmic", "linear"):
            raise RecordError(f"synthetic sine_sweep: method must be logarithmic or linear, got {method!r}")
        accel = amp * signal.chirp(t, f0=f0, t1=t[-1], f1=f1, method=method, phi=-90)
        taper = float(params.get("taper", 0.5))
        if taper < 0:
            raise RecordError(f"synthetic sine_sweep: taper must be >= 0 s, got {taper}")
        m = min(round(taper / dt), n // 2)
        if m > 0:
            ramp = 0.5 * (1 - np.cos(np.pi * np.arange(m) / m))
            accel[:m] *= ramp
            accel[n - m:] *= ramp[::-1]
        prov.update(f0_hz=f0, f1_hz=f1, amplitude_m_s2=amp, method=method, taper_s=m * dt)
    name = f"synthetic:{kind}"
    return GroundMotion(name=name, accel=accel, dt=dt, substitute_for=None, provenance=prov)
