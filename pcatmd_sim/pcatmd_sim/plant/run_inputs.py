"""What a run takes besides the specimen: the record at the controller's Δt, the gains (designed,
the paper's, or a file) and the LQR baseline's K -- shared by ``simulate``, ``experiment`` and
the campaign. Pure (no rclpy)."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import numpy as np
from pcatmd_control.config.specimen import Specimen, load_atmd_gains, load_gains
from pcatmd_control.errors import PcatmdError, UnstableError
from pcatmd_control.model.complete_model import PAPER_GAINS, PhaseGains

from pcatmd_sim.plant.offline import closed_loop


def load_input(specimen: Specimen, name: str, pga_gal: float | None) -> Any:
    """The record at the controller's Δt, scaled to ``pga_gal`` (default: Table 4's PGA for a
    paper case, else unscaled)."""
    from pcatmd_sim.ground_motions import PAPER_CASES, load_record

    if pga_gal is None:
        pga_gal = next((c.pga_gal for c in PAPER_CASES if c.key == name), None)
    return load_record(name, pga_gal=pga_gal, dt=specimen.dt)




#: ``--gains`` of simulate and experiment (docs/simulate.md "Which gains run").
GAINS_HELP = ("gains that run: 'designed' (default: designed for the --config specimen), 'paper' "
              "(Ga 420.7233 N·s/m, ga 0.9026 s), 'config' (the --config file's gains: block, what "
              "hand-started nodes run) or FILE: a YAML file holding gains: {Ga: N·s/m, ga: s}, bare or "
              "as a ROS 2 parameter file /**: ros__parameters: gains: ... (what `pcatmd design` writes)")

GAINS_KEYWORDS = ("designed", "paper", "config")


def resolve_gains(specimen: Specimen, spec: str | None, config: str | Path | None = None
                  ) -> tuple[tuple[PhaseGains, ...], str]:
    """(one ``(Ga, ga)`` per ATMD in N·s/m and s, where they came from) for ``--gains``
    (:data:`GAINS_HELP`), for any number of ATMDs.

    The one rule: the ``gains:`` block of the config file is what the nodes run when a user starts
    them by hand with that file; the commands run what ``--gains`` names, and use the config's
    block only for ``--gains config``. The block is validated in every case (the nodes read it).
    ``designed``: :func:`pcatmd_control.design.gains.design_gains` (one ATMD: the
    one-ATMD design; several: all at once, decentralised), read back from the design cache when
    the specimen and the code are unchanged (the design is most of a run's time)."""
    m = specimen.n_atmds
    if spec is None or spec == "designed":
        from pcatmd_control.design.design_cache import designed_gains

        def stable(gs: tuple[PhaseGains, ...]) -> None:
            try:
                check_stable(specimen, gs)
            except UnstableError as err:
                raise ValueError(str(err)) from None

        decided: list[str] = []

        def design() -> tuple[PhaseGains, ...]:
            # Imported here: a run that reads the gains from the cache loads no optimiser (scipy).
            from pcatmd_control.design.gains import design_gains

            if m > 1:
                print(f"pcatmd: designing the gains of the {m} ATMDs at once (decentralised; --gains "
                      "FILE skips it) ...", file=sys.stderr, flush=True)
            d = design_gains(specimen)
            if m > 1:
                decided.append(d.decided_by)
            return d.all_gains

        gains, cached_in = designed_gains(specimen, design, check=stable)
        src = ("designed for the specimen (pcatmd_control.design.gain_design)" if m == 1
               else f"designed, decentralised, all {m} at once")
        if cached_in is not None:
            return gains, f"{src}, read from the design cache {cached_in}"
        return gains, f"{src} ({decided[0]})" if decided else src
    if spec == "paper":
        if m != 1:
            raise PcatmdError(f"--gains paper: the paper's gains are for one ATMD, this config has {m} "
                              "(use designed, config or a gains file)")
        return (PAPER_GAINS,), "paper (Sec. 4.5)"
    where = config or "the config file"
    if spec == "config":
        if specimen.atmd_gains is None:
            block = "gains: {Ga: ..., ga: ...}" if not specimen.list_form else "gains: {<name>: {Ga, ga}}"
            raise PcatmdError(f"--gains config: {where} has no gains: block ({block})")
        return specimen.atmd_gains, f"the gains: block of {where}"
    keywords = "designed, paper, config" if m == 1 else "designed, config"
    if spec == "":
        raise PcatmdError(f"--gains: must not be empty ({keywords} or a gains file)")
    path = Path(spec)
    if not path.exists():
        raise PcatmdError(f"--gains: no such gains file: {spec} (or use {keywords})")
    if specimen.list_form:
        return load_atmd_gains(path, specimen.names), f"file {spec}"
    return (load_gains(path),), f"file {spec}"


def gains_note(specimen: Specimen, spec: str | None, config: str | Path | None = None) -> str | None:
    """A line saying the config's ``gains:`` block did not run, when it holds other gains."""
    if specimen.gains is None or spec == "config":
        return None
    from pcatmd_sim.text import shown_path

    where = shown_path(config) if config else "the config"
    return (f"(the gains: block of {where} -- Ga = {specimen.gains.Ga}, "
            f"ga = {specimen.gains.ga} -- is what hand-started nodes run; not used here: "
            "--gains config runs it)")


def resolve_lqr(specimen: Specimen, gains: tuple[PhaseGains, ...]) -> tuple[np.ndarray, str]:
    """K (m × n_s) of the LQR baseline ``u = -K z_s``: full state, every ATMD driven, H2-matched to
    the PCA-ATMDs at ``gains`` (:func:`pcatmd_control.design.lqr.matched_lqr`, Sec. 4.6), for any
    number of ATMDs; a plain discrete LQR with Sec. 4.5's Q (structure) and R (stand-in) when the
    LQR module is not in this build.

    The matched design takes seconds (a bisection on H2 norms), so it is a design like the gains:
    in the design cache (:func:`pcatmd_control.design.design_cache.matched_lqr_gain`, keyed on the
    specimen, the gains, the code and the BLAS kernels), the one memo of it. A K read back is
    checked to stabilise the structure (else redesigned, with a warning)."""
    from pcatmd_control.design.design_cache import matched_lqr_gain
    from pcatmd_control.model.blas import one_blas_thread

    gains = tuple(gains)
    m = specimen.n_atmds

    def compute() -> tuple[np.ndarray, float]:
        from pcatmd_control.design.lqr import matched_lqr

        # One BLAS thread (tens of states, pcatmd_control.model.blas): faster beside other work, and the
        # cached K does not depend on the thread count.
        with one_blas_thread():
            design = matched_lqr(specimen, gains)  # type: ignore[arg-type]
        return np.atleast_2d(design.K), float(design.q_scale)

    shape = (m, 2 * specimen.system.n_dof)

    def stabilises(K: np.ndarray) -> None:
        d = specimen.structure_model().discrete
        rho = float(np.max(np.abs(np.linalg.eigvals(d.Ad - d.Bd @ K))))
        if not rho < 1.0:
            raise ValueError(f"K: the structure's loop A - B·K has spectral radius {rho:.6g} >= 1")

    try:
        (K, q_scale), cached_in = matched_lqr_gain(specimen, gains, shape, compute, check=stabilises)
    except ModuleNotFoundError as err:  # the LQR module (or one it needs) is not in this build
        return plain_lqr(specimen), f"plain DLQR, Sec. 4.5 Q and R ({err.name} not available)"
    where = "" if cached_in is None else f", read from the design cache {cached_in}"
    driven = "the ATMD" if m == 1 else f"all {m} ATMDs"
    return np.atleast_2d(K), (f"matched_lqr: full state, driving {driven} (H2 of roof accel. matched to the "
                              f"PCA-ATMD{'' if m == 1 else 's'}, q_scale {q_scale:.3g}{where})")


def plain_lqr(specimen: Specimen) -> np.ndarray:
    from pcatmd_control.design.gain_design import structure_weight_matrix
    from scipy.linalg import solve_discrete_are

    model = specimen.complete_model()
    ns = model.structure.n_states
    d = model.structure.discrete
    Q = structure_weight_matrix(specimen, model)[:ns, :ns]
    R = np.array([[specimen.design.control_weight_R]])
    P = solve_discrete_are(d.Ad, d.Bd, Q, R)
    return np.linalg.solve(R + d.Bd.T @ P @ d.Bd, d.Bd.T @ P @ d.Ad)


def check_stable(specimen: Specimen, gains: tuple[PhaseGains, ...]) -> None:
    """Refuse gains (one pair per ATMD) whose sampled-data loop (what runs) is not Schur-stable."""
    A = closed_loop(specimen, "pca_atmd", gains).A
    rho = float(np.max(np.abs(np.linalg.eigvals(A))))
    if not rho < 1.0:
        if len(gains) == 1:
            shown = f"Ga={gains[0].Ga:g}, ga={gains[0].ga:g}"
        else:
            shown = "(Ga, ga) = " + ", ".join(f"({g.Ga:g}, {g.ga:g})" for g in gains)
        raise UnstableError(f"gains: {shown} make the sampled-data loop unstable "
                            f"(spectral radius {rho:.6f} >= 1)")
