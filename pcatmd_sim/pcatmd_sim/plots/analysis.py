"""PNG plots of an evaluation read from bags (the paper's Figs. 15, 17/19, 18, 20a)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pcatmd_sim.bags.analysis import Evaluation


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_evaluation(ev: Evaluation, out_dir: str | Path) -> list[Path]:
    """Write the plots of one record into ``out_dir``; returns the paths written.

    - ``roof_accel.png``: roof absolute acceleration with and without control (Figs. 17/19);
    - ``stroke_force.png``: ATMD stroke (cm) and control force (N) (Fig. 18);
    - ``hysteresis.png``: force vs stroke loop (Fig. 20a);
    - ``velocity_tracking.png``: reference vs measured slider velocity, servo-velocity runs (Fig. 15).

    Runs of a list-form config (``ev.per_floor``): the per-floor figures of
    :func:`pcatmd_sim.plots.simulation.plot_per_floor` instead (per-floor peak/RMS acceleration
    profile, per-ATMD stroke and commanded/applied/motor force).
    """
    if ev.per_floor:
        return _plot_per_floor_evaluation(ev, out_dir)
    plt = _plt()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    sub = f" (substitute for {ev.substitute_for})" if ev.substitute_for else ""
    title = f"{ev.record} at {ev.pga_gal:g} gal{sub} — from bags"
    ctrl_case = "pca_atmd" if "pca_atmd" in ev.runs else "passive"
    unc, ctrl = ev.runs["uncontrolled"].response, ev.runs[ctrl_case].response
    label = {"pca_atmd": "PCA-ATMD", "passive": "passive TMD"}[ctrl_case]
    paths = []

    fig, ax = plt.subplots(figsize=(9, 3.4), layout="constrained")
    ax.plot(unc.t, unc.roof_abs_accel, color="0.55", lw=0.8, label="w/o control")
    ax.plot(ctrl.t, ctrl.roof_abs_accel, color="tab:red", lw=0.9, label=label)
    ax.set(xlabel="time (s)", ylabel="roof absolute acceleration (m/s²)", title=title)
    ax.title.set_fontsize(9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper right")
    paths.append(out / "roof_accel.png")
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)

    run = ev.runs[ctrl_case]
    # The first ATMD's histories (the paper specimen's one ATMD).
    stroke, u, v_rel = ctrl.stroke[:, 0], ctrl.force[:, 0], ctrl.rel_velocity[:, 0]
    motor = None if ctrl.motor_force is None else ctrl.motor_force[:, 0]
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(9, 5), sharex=True, layout="constrained")
    a1.plot(ctrl.t, stroke * 100, color="tab:red", lw=0.8)
    a1.set(ylabel="stroke (cm)", title=title)
    a1.title.set_fontsize(9)
    if np.any(np.isfinite(u)):
        a2.plot(ctrl.t, u, color="tab:blue", lw=0.8, label="commanded u")
    if motor is not None and np.any(np.isfinite(motor)):
        a2.plot(ctrl.t, motor, color="tab:orange", lw=0.6, alpha=0.8, label="motor (delivered)")
    a2.set(xlabel="time (s)", ylabel="force (N)")
    a2.legend(fontsize=8, loc="upper right")
    for a in (a1, a2):
        a.grid(alpha=0.3)
    paths.append(out / "stroke_force.png")
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(5, 4.5), layout="constrained")
    use_motor = motor is not None and np.all(np.isfinite(motor))
    force = motor if use_motor else u
    ax.plot(stroke * 100, force, color="tab:purple", lw=0.6)
    ax.set(xlabel="stroke (cm)", ylabel="motor force (N)" if use_motor else "commanded u (N)",
           title=f"hysteresis loop — {ev.record}")
    ax.title.set_fontsize(9)
    ax.grid(alpha=0.3)
    paths.append(out / "hysteresis.png")
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)

    vref = run.velocity_reference
    if vref is not None and run.metadata.get("actuator") == "servo_velocity":
        t_ref, v_ref = vref
        err = v_ref - np.interp(t_ref, ctrl.t, v_rel)
        fig, (a1, a2) = plt.subplots(2, 1, figsize=(9, 5), sharex=True, layout="constrained")
        a1.plot(t_ref, v_ref, color="tab:blue", lw=0.8, label="reference v_ref")
        a1.plot(ctrl.t, v_rel, color="tab:red", lw=0.6, label="measured")
        a1.set(ylabel="slider velocity (m/s)", title=title)
        a1.title.set_fontsize(9)
        a1.legend(fontsize=8, loc="upper right")
        a2.plot(t_ref, err, color="0.3", lw=0.6)
        a2.set(xlabel="time (s)", ylabel=f"error (m/s), max {np.max(np.abs(err)):.4f}")
        for a in (a1, a2):
            a.grid(alpha=0.3)
        paths.append(out / "velocity_tracking.png")
        fig.savefig(paths[-1], dpi=110)
        plt.close(fig)
    return paths


def _plot_per_floor_evaluation(ev: Evaluation, out_dir: str | Path) -> list[Path]:
    """:func:`pcatmd_sim.plots.simulation.plot_per_floor` of one record's bags: the runs' whole responses,
    the applied force from each ATMD's ``atmd/joint_states``, the motor force with the k_d, c_d
    of the specimen the run metadata carries."""
    from pcatmd_sim.bags.analysis import run_specimen
    from pcatmd_sim.plots.simulation import plot_per_floor

    sub = f" (substitute for {ev.substitute_for})" if ev.substitute_for else ""
    title = f"{ev.record} at {ev.pga_gal:g} gal{sub} — from bags"
    ctrl = ev.runs.get("pca_atmd") or ev.runs.get("passive") or ev.runs["uncontrolled"]
    md = ctrl.metadata
    names = [a["name"] for a in md["atmds"]]
    specimen = run_specimen(md)
    atmds = None if getattr(specimen, "names", None) != tuple(names) else specimen.system.atmds
    return plot_per_floor({c: r.response for c, r in ev.runs.items()}, names, out_dir, title, atmds,
                      str(md.get("actuator") or "force"), "the plant (atmd/joint_states)")


def _rl(m, key: str) -> float:
    """RL of a case's metrics (a CaseMetrics: the roof's); NaN = none."""
    v = getattr(m, key)
    return float("nan") if v is None else float(v)


def plot_summary(evaluations: list[Evaluation], out_dir: str | Path) -> Path | None:
    """``rl_summary.png``: RL1 and RL2 per record (bars), for a campaign of several records."""
    if not evaluations:
        return None
    plt = _plt()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    names = [ev.record for ev in evaluations]
    case = lambda ev: ev.metrics.get("pca_atmd") or ev.metrics["passive"]  # noqa: E731
    x = np.arange(len(names))
    fig, ax = plt.subplots(figsize=(max(5, 1.2 * len(names) + 2), 3.6), layout="constrained")
    # RL not computed (no uncontrolled response to reduce): NaN, no bar
    ax.bar(x - 0.2, [_rl(case(ev), "RL1_pct") for ev in evaluations], 0.4, label="RL1 (peak, Eq. 19)")
    ax.bar(x + 0.2, [_rl(case(ev), "RL2_pct") for ev in evaluations], 0.4, label="RL2 (L2 norm, Eq. 20)")
    ax.set_xticks(x, names, rotation=20)
    ax.set(ylabel="reduction (%)", title="roof absolute acceleration reduction — from bags")
    ax.grid(alpha=0.3, axis="y")
    ax.legend(fontsize=8)
    path = out / "rl_summary.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
