"""PNG plots of a run (matplotlib, Agg backend: no display needed), offline or from bags, for any
number of ATMDs: the roof time histories of the Table 5 view (:func:`plot_responses`, one ATMD),
and the per-floor view (:func:`plot_per_floor`, ``simulate --per-floor`` or a list-form config,
``analyze``, the campaign's report):


* ``floor_profile.png`` -- per floor (1 = first storey, N = roof), the peak and the RMS absolute
  acceleration of every case (m/s²), the ATMDs' floors marked: where along the height the control
  acts, which the roof trace alone does not show on a tall building;
* ``atmd_<name>.png`` per ATMD -- its stroke (cm; every case with a moving slider) and its forces
  (kN): the **commanded** u_i (Eq. 12, what its phase controller sent; LQR: row i of -K z), the
  force the plant **applied** over each step (bags: ``<ns>/atmd/joint_states`` effort -- u_i, or 0
  while that ATMD was on the passive fallback, or u_i clipped by a force limit), and the force its
  **motor delivered** (:func:`pcatmd_sim.plant.metrics.motor_force`: the applied force plus the
  virtual spring k_d·stroke and damper c_d·v_rel of Sec. 4.2, force mode).

Pure plotting (matplotlib, Agg backend); SI inputs.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from pcatmd_sim.plant.offline import Response

_STYLE = {
    "uncontrolled": dict(color="0.55", lw=0.8, label="w/o control (slider locked)"),
    "passive": dict(color="tab:green", lw=0.8, label="passive TMD"),
    "pca_atmd": dict(color="tab:red", lw=0.9, label="PCA-ATMD"),
    "lqr": dict(color="tab:blue", lw=0.8, label="LQR ATMD"),
}


def plot_responses(responses: Mapping[str, Response], out_dir: str | Path, title: str) -> list[Path]:
    """Write roof_accel.png (roof absolute acceleration, every case), stroke.png and force.png
    (controlled cases) into ``out_dir``; returns the paths written."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    panels = [
        ("roof_accel.png", "roof_abs_accel", 1.0, "roof absolute acceleration (m/s²)", tuple(responses)),
        ("stroke.png", "stroke", 100.0, "ATMD stroke (cm)", ("passive", "pca_atmd", "lqr")),
        ("force.png", "force", 1.0, "control force u (N)", ("pca_atmd", "lqr")),
    ]
    for fname, field, scale, ylabel, cases in panels:
        fig, ax = plt.subplots(figsize=(9, 3.4), layout="constrained")
        # Uncontrolled first so the controlled traces are drawn on top of it.
        for case in ("uncontrolled", "passive", "lqr", "pca_atmd"):
            if case in responses and case in cases:
                r = responses[case]
                ax.plot(r.t, getattr(r, field) * scale, **_STYLE[case])
        ax.set_xlabel("time (s)")
        ax.set_ylabel(ylabel)
        ax.set_title(title, fontsize=9)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="upper right")
        path = out / fname
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)
    return paths


# --- the per-floor view ---------------------------------------------------------------------
_CASE_STYLE = {
    "uncontrolled": dict(color="0.55", label="w/o control (sliders locked)"),
    "passive": dict(color="tab:green", label="passive TMDs"),
    "pca_atmd": dict(color="tab:red", label="PCA-ATMDs (decentralised)"),
    "lqr": dict(color="tab:blue", label="centralised LQR"),
}
_ORDER = ("uncontrolled", "passive", "lqr", "pca_atmd")  # controlled traces drawn on top


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _safe(name: str) -> str:
    """A file-name part from an ATMD name (letters, digits, '_' and '-' kept)."""
    return "".join(ch if ch.isalnum() or ch in "_-" else "_" for ch in name) or "atmd"


def plot_floor_profile(responses: Mapping[str, Response], out_dir: str | Path, title: str) -> Path:
    """``floor_profile.png``: peak and RMS absolute acceleration per floor, every case."""
    plt = _plt()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    any_resp = next(iter(responses.values()))
    n_floors = any_resp.floor_abs_accel.shape[1]
    levels = np.arange(1, n_floors + 1)
    fig, axes = plt.subplots(1, 2, figsize=(9, 0.32 * n_floors + 3.2), sharey=True, layout="constrained")
    for case in _ORDER:
        r = responses.get(case)
        if r is None:
            continue
        acc = np.asarray(r.floor_abs_accel)
        style = _CASE_STYLE.get(case, dict(color="k", label=case))
        axes[0].plot(np.max(np.abs(acc), axis=0), levels, marker="o", ms=3.5, lw=1.1, **style)
        axes[1].plot(np.sqrt(np.mean(acc ** 2, axis=0)), levels, marker="o", ms=3.5, lw=1.1, **style)
    for floor in sorted(set(any_resp.floors)):
        for ax in axes:
            ax.axhline(floor, color="tab:purple", lw=0.6, ls=":", alpha=0.7)
    axes[0].set(xlabel="peak absolute acceleration (m/s²)", ylabel="floor (dotted: an ATMD)")
    axes[1].set(xlabel="RMS absolute acceleration (m/s²)")
    axes[0].set_yticks(levels)
    for ax in axes:
        ax.set_xlim(left=0.0)
        ax.grid(alpha=0.3)
    axes[1].legend(fontsize=8, loc="lower right")
    fig.suptitle(title, fontsize=9)
    path = out / "floor_profile.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def atmd_figure(responses: Mapping[str, Response], i: int, name: str, title: str,
                atmds: Sequence[Any] | None = None, actuator: str = "force",
                applied_source: str = "the plant") -> Any:
    """The matplotlib figure of ATMD ``i`` (``name``): stroke, and commanded / applied / motor
    force (module docstring); the caller saves and closes it. ``atmds``: the specimen's ATMDs
    (k_d, c_d) for the motor force (None: not drawn); a response's ``applied_force`` (bags) is
    drawn as applied, else the motor force is computed from the command (offline: the simulator
    applies u_i as computed, after any force limit)."""
    from pcatmd_sim.plant.metrics import motor_force

    plt = _plt()
    moving = [c for c in _ORDER if c in responses and c != "uncontrolled"]
    floor = next(iter(responses.values())).floors[i]
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(9, 5.2), sharex=True, layout="constrained")
    for case in moving:
        r = responses[case]
        a1.plot(r.t, np.asarray(r.stroke)[:, i] * 100.0, lw=0.8, **_CASE_STYLE[case])
    a1.set(ylabel="stroke (cm)", title=f"{title} — ATMD {name} (floor {floor})")
    a1.title.set_fontsize(9)
    if moving:
        a1.legend(fontsize=8, loc="upper right")
    lqr = responses.get("lqr")
    if lqr is not None:  # the centralised baseline: its command only
        a2.plot(lqr.t, np.asarray(lqr.force)[:, i] / 1e3, color="tab:blue", lw=0.7, alpha=0.8,
                label="LQR: commanded u = -K z (row i)")
    r = responses.get("pca_atmd")
    if r is not None:
        u = np.asarray(r.force)[:, i]
        if np.any(np.isfinite(u)):
            a2.plot(r.t, u / 1e3, color="tab:red", lw=0.8, label="PCA-ATMD: commanded u (Eq. 12)")
        applied = getattr(r, "applied_force", None)
        app = None if applied is None else np.asarray(applied)[:, i]
        if app is not None and np.any(np.isfinite(app)):
            a2.plot(r.t, app / 1e3, color="k", lw=0.6, ls="--",
                    label=f"PCA-ATMD: applied by {applied_source}")
        base = app if app is not None else u
        if atmds is not None and np.any(np.isfinite(base)):
            motor = motor_force(np.asarray(r.stroke)[:, i], np.asarray(r.rel_velocity)[:, i], base,
                                atmds[i], actuator)
            a2.plot(r.t, motor / 1e3, color="tab:orange", lw=0.6, alpha=0.8,
                    label="PCA-ATMD: motor delivered (applied + k_d·stroke + c_d·v_rel)"
                    if actuator == "force" else "PCA-ATMD: motor delivered")
    a2.set(xlabel="time (s)", ylabel="force (kN)")
    if a2.lines:
        a2.legend(fontsize=7, loc="upper right")
    else:  # passive / uncontrolled only: no force acts (u = 0)
        a2.text(0.5, 0.5, "no controller in these runs (u = 0)", transform=a2.transAxes,
                ha="center", va="center", fontsize=9, color="0.4")
    for a in (a1, a2):
        a.grid(alpha=0.3)
    return fig


def plot_atmd_histories(responses: Mapping[str, Response], names: Sequence[str], out_dir: str | Path,
                        title: str, atmds: Sequence[Any] | None = None, actuator: str = "force",
                        applied_source: str = "the plant") -> list[Path]:
    """``atmd_<name>.png`` per ATMD (:func:`atmd_figure`); returns the paths written."""
    plt = _plt()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for i, name in enumerate(names):
        fig = atmd_figure(responses, i, name, title, atmds, actuator, applied_source)
        path = out / f"atmd_{_safe(name)}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)
    return paths


def plot_per_floor(responses: Mapping[str, Response], names: Sequence[str], out_dir: str | Path,
               title: str, atmds: Sequence[Any] | None = None, actuator: str = "force",
               applied_source: str = "the plant") -> list[Path]:
    """Every plot of the module docstring for one record; returns the paths written."""
    return [plot_floor_profile(responses, out_dir, title),
            *plot_atmd_histories(responses, names, out_dir, title, atmds, actuator, applied_source)]
