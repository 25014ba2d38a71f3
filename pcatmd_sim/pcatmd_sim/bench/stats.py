"""How every benchmark figure is reported: min / median / max of repeats, beside a baseline measured
in the same invocation, with the ratio; and the machine's state while it was measured.

A figure is a :func:`summary` of its repeats. :func:`compare` puts a project figure beside its
baseline: ``ratio = median(figure) / median(baseline)``, with ``higher_is_better`` saying which
way is good (throughput: higher; time and latency: lower), so a reader never has to guess. Counts
that are often zero (deadline misses) are compared as ``(figure + 1) / (baseline + 1)`` of their
totals over the repeats, said so in ``ratio_kind``, so that zero against zero is 1.0 instead of
undefined.
"""

from __future__ import annotations

import functools
import math
import os
import platform
import sys
import time
from collections.abc import Callable, Sequence
from typing import Any

MIN_REPEATS = 3


def summary(values: Sequence[float], unit: str) -> dict[str, Any]:
    """``{min, median, max, n, unit, values}`` of the repeats of one figure."""
    vals = [float(v) for v in values]
    finite = sorted(v for v in vals if math.isfinite(v))
    if not finite:
        nan = float("nan")
        return {"min": nan, "median": nan, "max": nan, "n": len(vals), "unit": unit, "values": vals}
    m = len(finite)
    med = finite[m // 2] if m % 2 else 0.5 * (finite[m // 2 - 1] + finite[m // 2])
    return {"min": finite[0], "median": med, "max": finite[-1], "n": len(vals), "unit": unit, "values": vals}


def compare(
    figure: Sequence[float],
    baseline: Sequence[float],
    unit: str,
    higher_is_better: bool,
    what: str,
    baseline_what: str,
) -> dict[str, Any]:
    """A project figure beside its same-run baseline; ratio of the medians."""
    f, b = summary(figure, unit), summary(baseline, unit)
    ratio = (
        f["median"] / b["median"] if b["median"] not in (0.0,) and math.isfinite(b["median"]) else math.nan
    )
    return {
        "what": what,
        "figure": f,
        "baseline": b,
        "baseline_is": baseline_what,
        "ratio": ratio,
        "ratio_kind": "median / median",
        "higher_is_better": higher_is_better,
    }


def compare_counts(
    figure: Sequence[int], baseline: Sequence[int], samples_per_run: int, what: str, baseline_what: str
) -> dict[str, Any]:
    """Event counts per run (deadline misses): totals compared add-one, ``(F + 1) / (B + 1)``."""
    out = compare(figure, baseline, "count", False, what, baseline_what)
    tf, tb = int(sum(figure)), int(sum(baseline))
    out.update(
        figure_total=tf,
        baseline_total=tb,
        samples_per_run=samples_per_run,
        ratio=(tf + 1) / (tb + 1),
        ratio_kind="(total + 1) / (baseline total + 1)",
    )
    return out


def _cpuinfo() -> tuple[str | None, bool]:
    """(CPU model name, runs under a hypervisor) from /proc/cpuinfo (Linux; (None, False) elsewhere)."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as f:
            text = f.read()
    except OSError:
        return None, False
    model = None
    flags: list[str] = []
    for line in text.splitlines():
        key, _, value = line.partition(":")
        key = key.strip()
        if key in ("model name", "Model", "Hardware") and model is None and value.strip():
            model = value.strip()
        elif key == "flags" and not flags:
            flags = value.split()
    return model, "hypervisor" in flags


def _hypervisor() -> str | None:
    """The hypervisor's vendor as lscpu reads it from CPUID (KVM, Microsoft, VMware, ...); None when
    lscpu is absent or says none."""
    import shutil
    import subprocess

    exe = shutil.which("lscpu")
    if exe is None:
        return None
    try:
        out = subprocess.run([exe], capture_output=True, text=True, timeout=5,
                             env={"LC_ALL": "C", "PATH": os.environ.get("PATH", "")}).stdout
    except (OSError, subprocess.SubprocessError):
        return None
    for line in out.splitlines():
        key, _, value = line.partition(":")
        if key.strip() == "Hypervisor vendor":
            return value.strip() or None
    return None


@functools.lru_cache(maxsize=1)
def machine() -> dict[str, Any]:
    """Which computer measured the figures: CPU model, core count, kernel, virtualisation (figures
    of two machines are never one comparison)."""
    model, guest = _cpuinfo()
    vendor = _hypervisor() if guest else None
    return {
        "cpu_model": model or platform.processor() or platform.machine(),
        "cpus": os.cpu_count(),
        "kernel": f"{platform.system()} {platform.release()}",
        "virtualisation": ((f"guest of {vendor}" if vendor else "guest (hypervisor flag)") if guest
                           else "none seen"),
        "python": sys.version.split()[0],
    }


def machine_text(m: dict[str, Any]) -> str:
    """``CPU model, N CPUs, kernel, virtualisation`` of :func:`machine` in one phrase."""
    return (f"{m['cpu_model']}, {m['cpus']} CPUs, {m['kernel']}, virtualisation: {m['virtualisation']}, "
            f"Python {m['python']}")


def machine_state() -> dict[str, Any]:
    """What else was going on: the load averages (os.getloadavg: runnable processes averaged over
    1, 5, 15 min), and which machine it was (:func:`machine`: CPU model, CPUs, kernel,
    virtualisation) with the versions that set the figures."""
    try:
        load = list(os.getloadavg())
    except OSError:
        load = [math.nan] * 3
    return {
        "time_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "loadavg_1_5_15": load,
        **machine(),
        "platform": platform.platform(),
    }


def load_text(state: dict[str, Any]) -> str:
    """The load averages and, when ``state`` has them, which machine (CPU model, kernel,
    virtualisation)."""
    one, five, fifteen = state["loadavg_1_5_15"]
    text = f"load average {one:.2f} / {five:.2f} / {fifteen:.2f} (1/5/15 min) on {state['cpus']} CPUs"
    if "cpu_model" in state:
        text += f" ({state['cpu_model']}, {state['kernel']}, virtualisation: {state['virtualisation']})"
    return text


def repeat(fn: Callable[[], float], repeats: int) -> list[float]:
    """``fn()`` ``repeats`` times (at least :data:`MIN_REPEATS`); its return values."""
    return [float(fn()) for _ in range(max(MIN_REPEATS, repeats))]


def timed(fn: Callable[[], object]) -> Callable[[], float]:
    """A callable returning the wall time (s) of one call of ``fn``."""

    def run() -> float:
        t0 = time.perf_counter()
        fn()
        return time.perf_counter() - t0

    return run


def _num(x: float, unit: str) -> str:
    if not math.isfinite(x):
        return "nan"
    if unit == "s":
        return f"{x * 1e3:.3g} ms" if x < 1 else f"{x:.3g} s"
    if unit == "bytes":
        return f"{x / 2**20:.0f} MiB"
    if abs(x) >= 1000:
        return f"{x:,.0f}"
    return f"{x:.3g}"


def triple(s: dict[str, Any]) -> str:
    """``min / median / max unit`` of a :func:`summary`."""
    unit = s["unit"]
    if unit in ("s", "bytes"):
        return f"{_num(s['min'], unit)} / {_num(s['median'], unit)} / {_num(s['max'], unit)}"
    return f"{_num(s['min'], unit)} / {_num(s['median'], unit)} / {_num(s['max'], unit)} {unit}"


def line(c: dict[str, Any]) -> str:
    """``what: figure (baseline, ratio)`` -- how every comparison is printed."""
    better = "higher is better" if c["higher_is_better"] else "lower is better"
    extra = ""
    if "figure_total" in c:
        extra = f"; totals {c['figure_total']} vs {c['baseline_total']}"
    return (
        f"{c['what']}: {triple(c['figure'])} ({c['baseline_is']} {triple(c['baseline'])}, "
        f"ratio {c['ratio']:.2f}, {better}{extra})"
    )
