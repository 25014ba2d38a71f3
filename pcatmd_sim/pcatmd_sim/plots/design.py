"""PNG plots for ``pcatmd design`` (matplotlib, Agg backend, no display needed)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from pcatmd_control.design.stability import StabilityMap, StableRange
from pcatmd_control.filter.iir_filter import IirFilter
from pcatmd_control.model.complete_model import PhaseGains
from pcatmd_control.model.frequency_response import CASE_LABELS, LoopCase, atmd_phase_deg, frf


def _save(fig: plt.Figure, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_frfs(cases: dict[str, LoopCase], out_dir: Path, f_max: float = 10.0) -> list[Path]:
    """Figs. 10-11: |FRF| of roof displacement (m per m/s²) and roof absolute acceleration."""
    f = np.geomspace(0.3, f_max, 1500)
    paths = []
    for output, ylabel, fname in (
        ("disp", "roof displacement / ground accel. (s²)", "frf_displacement.png"),
        ("acc", "roof abs. acceleration / ground accel. (-)", "frf_acceleration.png"),
    ):
        fig, ax = plt.subplots(figsize=(7, 4))
        for name, case in cases.items():
            ax.semilogy(f, np.abs(frf(case, f, output)), label=CASE_LABELS.get(name, name))
        ax.set_xlabel("frequency (Hz)")
        ax.set_ylabel(ylabel)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend()
        paths.append(_save(fig, out_dir / fname))
    return paths


# --- one figure per kind, one panel (or one line) per ATMD (one ATMD: one panel) ---------------
def plot_atmd_phases(per_atmd: list[tuple[str, dict[str, LoopCase]]], out_dir: Path, f1_hz: float) -> Path:
    """Fig. 12 for every ATMD: one panel each, the phase of its stroke relative to its floor's
    absolute displacement."""
    f = np.linspace(0.3, 8.0, 800)
    fig, axes = plt.subplots(len(per_atmd), 1, figsize=(7, 2.6 * len(per_atmd)), sharex=True, squeeze=False)
    for ax, (label, cases) in zip(axes[:, 0], per_atmd, strict=True):
        for name, case in cases.items():
            ax.plot(f, atmd_phase_deg(case, f), label=CASE_LABELS.get(name, name))
        ax.axvline(f1_hz, color="k", lw=0.8, ls=":")
        ax.axhline(-90, color="k", lw=0.8, ls="--")
        ax.set_ylim(-180, 180)
        ax.set_ylabel("phase (deg)")
        ax.set_title(f"{label}: stroke relative to its floor", fontsize=9)
        ax.grid(True, alpha=0.3)
    axes[0, 0].legend(fontsize=7)
    axes[-1, 0].set_xlabel("frequency (Hz)")
    return _save(fig, out_dir / "atmd_phase.png")


def plot_stability(ranges: list[dict[str, StableRange]], labels: list[str], out_dir: Path) -> list[Path]:
    """Figs. 13-14: the spectral radius of A + BGV while one gain of one ATMD is swept (% of its
    designed value, every other gain fixed): ``stability_Ga.png`` and ``stability_ga.png``, one
    panel per ATMD."""
    paths = []
    for which in ("Ga", "ga"):
        fig, axes = plt.subplots(len(ranges), 1, figsize=(6, 1.0 + 3.0 * len(ranges)), squeeze=False)
        for ax, rr, label in zip(axes[:, 0], ranges, labels, strict=True):
            r = rr[which]
            ax.plot(r.pct, r.rho)
            ax.axhline(1.0, color="r", lw=0.8)
            if np.isfinite(r.hi_pct):
                ax.axvline(r.hi_pct, color="k", lw=0.8, ls="--", label=f"stable to {r.hi_pct:.1f} %")
                ax.legend(fontsize=7)
            ax.set_xlabel(f"{which} of {label} (% of designed)", fontsize=8)
            ax.set_ylabel("spectral radius of A+BGV", fontsize=8)
            ax.grid(True, alpha=0.3)
        paths.append(_save(fig, out_dir / f"stability_{which}.png"))
    return paths


def plot_stability_maps(smaps: list[StabilityMap], points: list[dict[str, PhaseGains]], labels: list[str],
                        out_dir: Path, scales: tuple[float, float] | None = None) -> Path:
    """The spectral radius of A + BGV over each ATMD's own (Ga, ga), the others at their gains, one
    panel each: colour = log10(1 - ρ) where stable, grey where not, the line ρ = 1; the design
    points; with ``scales = (k_Ga, k_ga)`` the robustness segments Ga x [0, k_Ga] and ga x [0, k_ga]
    from the designed point."""
    n = len(smaps)
    fig, axes = plt.subplots(1, n, figsize=(4.6 * n, 4.2), squeeze=False)
    for ax, smap, pts, label in zip(axes[0], smaps, points, labels, strict=True):
        rho = np.where(np.isfinite(smap.rho), smap.rho, 2.0)
        gap = np.ma.masked_where(rho >= 1.0, np.log10(np.maximum(1.0 - rho, 1e-7)))
        ax.set_facecolor("0.6")
        mesh = ax.pcolormesh(smap.Ga, smap.ga, gap, shading="auto", cmap="viridis")
        if np.any(rho >= 1.0) and np.any(rho < 1.0):
            ax.contour(smap.Ga, smap.ga, rho, levels=[1.0], colors="k", linewidths=1.4)
        for key, g in pts.items():
            marker = {"paper": "s", "nominal_optimum": "^", "designed": "o"}.get(key, "x")
            ax.plot([g.Ga], [g.ga], marker, color="k", mfc="w", ms=7, label=f"{key} ({g.Ga:.4g}, {g.ga:.4g})")
        if scales and "designed" in pts:
            g = pts["designed"]
            ax.plot([0, scales[0] * g.Ga], [g.ga, g.ga], "w--", lw=1, label=f"Ga x [0, {scales[0]:g}]")
            ax.plot([g.Ga, g.Ga], [0, scales[1] * g.ga], "w:", lw=1.2, label=f"ga x [0, {scales[1]:g}]")
        ax.set_xlabel(f"Ga of {label} (N·s/m)", fontsize=8)
        ax.set_ylabel("ga (s)", fontsize=8)
        ax.legend(loc="upper right", fontsize=6)
        fig.colorbar(mesh, ax=ax, label="log10(1 - ρ)")
    fig.suptitle("stability maps of A+BGV, one ATMD's gains at a time (grey: unstable)", fontsize=9)
    return _save(fig, out_dir / "stability_map.png")


def plot_filter_bodes(filters: list[IirFilter], labels: list[str], dt: float, out_dir: Path) -> Path:
    """Fig. 9: every ATMD's accelerometer filter, gain and phase, one line each."""
    f = np.geomspace(0.05, 0.5 / dt * 0.999, 1500)
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    for filt, label in zip(filters, labels, strict=True):
        h = filt.frequency_response(f, dt)
        a1.semilogx(f, 20 * np.log10(np.maximum(np.abs(h), 1e-12)), label=label)
        a2.semilogx(f, np.degrees(np.unwrap(np.angle(h))), label=label)
    a1.set_ylabel("gain (dB)")
    a2.set_ylabel("phase (deg)")
    a2.set_xlabel("frequency (Hz)")
    a1.legend(fontsize=7)
    for a in (a1, a2):
        a.grid(True, which="both", alpha=0.3)
    return _save(fig, out_dir / "filter_bode.png")
