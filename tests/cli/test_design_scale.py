"""Design cost that grows as O(n³): the Schur solver of the Lyapunov (Stein) equations of J and its
gradient (Eqs. A9-A11), the generated tall specimens the scale benchmark designs."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from helpers.procs import interrupted_command
from pcatmd_control.config.generated_configs import (
    sadek_atmd_per_floor_parameters,
    uniform_frame_parameters,
)
from pcatmd_control.config.specimen import flatten, load_specimen, read_parameter_file
from pcatmd_control.design.gain_design import NEUTRAL_GAINS, design_problem
from pcatmd_control.design.output_feedback import SchurLoop, solve_stein
from pcatmd_control.model.complete_model import PAPER_GAINS
from scipy.linalg import solve_discrete_lyapunov


def _problem_and_G(config: Path, gains):
    specimen = load_specimen(config)
    problem = design_problem(specimen)
    model = specimen.complete_model()
    return problem, model.phase_gain_matrix(gains)


def test_j_and_gradient_equal_the_kronecker_solve_on_the_paper_specimen(repo_root):
    problem, G = _problem_and_G(repo_root / "config" / "paper_specimen.yaml", PAPER_GAINS)
    ev = problem.evaluate(G)
    Acl = problem.closed_loop(G)
    K = G @ problem.V
    H = solve_discrete_lyapunov(Acl.T, problem.Q + K.T @ problem.R @ K, method="direct")
    L = solve_discrete_lyapunov(Acl, problem.Z0, method="direct")
    J = float(np.trace(H @ problem.Z0))
    assert abs(ev.J - J) <= 1e-10 * abs(J)
    BH = problem.B.T @ H
    V = problem.V
    grad = 2.0 * ((problem.R + BH @ problem.B) @ G @ V @ L @ V.T + BH @ problem.A @ L @ V.T)
    assert np.allclose(ev.grad, grad, rtol=1e-8, atol=1e-10 * np.max(np.abs(grad)))


@pytest.mark.parametrize("config", ["uniform_30storey.yaml", "uniform_60storey.yaml",
                                    "sadek_10storey_3atmd.yaml"])
def test_schur_solutions_have_a_small_residual_on_the_tall_loops(repo_root, config):
    specimen = load_specimen(repo_root / "config" / config)
    model = specimen.complete_model()
    gains = tuple([NEUTRAL_GAINS] * model.n_atmds) if model.n_atmds > 1 else NEUTRAL_GAINS
    Acl = model.closed_loop(gains)
    n = Acl.shape[0]
    assert n >= 40
    rng = np.random.default_rng(0)
    W = rng.normal(size=(3, n))
    Q = model.E @ model.E.T + W.T @ W
    loop = SchurLoop(Acl)
    X = loop.solve(Q)
    Y = loop.solve_adjoint(Q)
    scale = np.linalg.norm(Q)
    assert np.linalg.norm(Acl @ X @ Acl.T - X + Q) < 1e-10 * scale * max(1.0, np.linalg.norm(X) / scale)
    assert np.linalg.norm(Acl.T @ Y @ Acl - Y + Q) < 1e-10 * scale * max(1.0, np.linalg.norm(Y) / scale)
    # A stack of right-hand sides gives each one's own solution.
    stack = loop.solve_adjoint(np.stack([Q, W.T @ W]))
    assert np.allclose(stack[0], Y, rtol=1e-12, atol=1e-12 * np.max(np.abs(Y)))
    assert np.linalg.eigvalsh(X)[0] > -1e-9 * np.linalg.eigvalsh(X)[-1]


def test_schur_solver_keeps_accuracy_with_a_pole_near_minus_one():
    # scipy's bilinear method maps λ = -1 to s = 0; the Schur recursion's diagonal is 1 - λ̄iλj.
    rng = np.random.default_rng(1)
    lam = np.array([-0.99999, 0.5, 0.3 + 0.4j, 0.3 - 0.4j, -0.2])
    T = np.diag(lam) + np.triu(rng.normal(size=(5, 5)), 1)
    Qr = np.linalg.qr(rng.normal(size=(5, 5)))[0]
    A = np.real(Qr @ _real_block(T) @ Qr.T)
    C = np.eye(5)
    X = solve_stein(A, C)
    Xd = solve_discrete_lyapunov(A, C, method="direct")
    assert np.linalg.norm(X - Xd) < 1e-9 * np.linalg.norm(Xd)


def _real_block(T: np.ndarray) -> np.ndarray:
    """A real matrix with the eigenvalues of the upper triangular T (the pair 0.3 ± 0.4i as a 2×2 block)."""
    R = np.real(T).copy()
    R[2, 3], R[3, 2] = 0.4, -0.4
    R[2, 2] = R[3, 3] = 0.3
    return R


def test_no_command_path_uses_the_kronecker_lyapunov_solver(repo_root):
    pattern = re.compile(r"solve_discrete_lyapunov|method\s*=\s*[\"']direct[\"']")
    offenders = []
    for pkg in ("pcatmd_control", "pcatmd_sim"):
        for path in (repo_root / pkg / pkg).rglob("*.py"):
            if path.parent.name == "bench":  # the benchmarks' baselines, not a command's path
                continue
            if pattern.search(path.read_text(encoding="utf-8")):
                offenders.append(str(path.relative_to(repo_root)))
    assert offenders == []


@pytest.mark.parametrize("n", [30, 60])
def test_uniform_frame_configs_hold_what_the_generator_gives(repo_root, n):
    params = read_parameter_file(repo_root / "config" / f"uniform_{n}storey.yaml")
    assert params == flatten(uniform_frame_parameters(n))
    assert params["specimen.building.floor_masses_kg"] == [30.0] * n
    assert params["specimen.building.storey_stiffness_n_per_m"] == [4.0e5] * n
    assert params["specimen.atmd.floor"] == n


def test_ten_atmd_config_holds_what_the_generator_gives(repo_root):
    params = read_parameter_file(repo_root / "config" / "sadek_10storey_10atmd.yaml")
    assert params == flatten(sadek_atmd_per_floor_parameters(10))
    assert sorted(params["specimen.atmds.names"]) == sorted(f"floor{i}" for i in range(1, 11))


def test_a_long_design_prints_its_stage_iteration_and_j_to_the_progress_stream(repo_root, capsys):
    import io

    from pcatmd_control.design.gain_design import design_phase_gains
    from pcatmd_control.design.progress import reporting

    specimen = load_specimen(repo_root / "config" / "paper_specimen.yaml")
    out = io.StringIO()
    with reporting("pcatmd design", out, first_after_s=0.0, every_s=0.0):
        design = design_phase_gains(specimen, robust=False)
    lines = out.getvalue().splitlines()
    bfgs = [ln for ln in lines if ln.startswith("pcatmd design: unconstrained optimum (BFGS): iteration ")]
    assert len(bfgs) >= 3
    last_j = float(bfgs[-1].split("J = ")[1].split()[0])
    assert last_j >= design.cost_J * (1 - 1e-8)
    # Outside a command's reporting block the optimisers print nothing.
    capsys.readouterr()
    design_phase_gains(specimen, robust=False)
    assert "iteration" not in capsys.readouterr().err


def test_ctrl_c_stops_a_long_design_with_one_line_and_exit_130(repo_root, tmp_path):
    import os
    import sys

    env = {**os.environ, "PCATMD_CACHE_DIR": "off", "PYTHONUNBUFFERED": "1"}
    rc, err_lines = interrupted_command(
        [sys.executable, "-m", "pcatmd_sim.cli", "design", "--config",
         str(repo_root / "config" / "uniform_60storey.yaml"), "--nominal", "--no-plots", "--out",
         str(tmp_path / "out")], env, repo_root, lambda ln: ln.startswith("pcatmd design: designing"), 300)
    assert rc == 130
    assert err_lines[-1] == "pcatmd design: interrupted"
    assert sum("interrupted" in ln for ln in err_lines) == 1
    assert not any("Traceback" in ln for ln in err_lines)


def test_every_evaluation_of_j_reports_under_the_enclosing_stage(repo_root):
    """Searches that call evaluate() directly (the decentralised N-ATMD design) report too."""
    import io

    from pcatmd_control.design.progress import reporting, stage

    problem, G = _problem_and_G(repo_root / "config" / "paper_specimen.yaml", PAPER_GAINS)
    out = io.StringIO()
    with reporting("pcatmd design", out, first_after_s=0.0, every_s=0.0), stage("decentralised search"):
        ev = problem.evaluate(G)
    (line,) = out.getvalue().splitlines()
    assert line.startswith(f"pcatmd design: decentralised search: evaluation {problem.n_evaluations}, J = ")
    assert float(line.split("J = ")[1].split()[0]) == pytest.approx(ev.J, rel=1e-7)


def test_schur_recursion_solves_a_defective_loop_the_eigenvectors_cannot():
    # A Jordan block (eigenvectors parallel, cond(W) ~ inf) as in a tall building's near-defective
    # loop: the eigenvector formula is refused and the Schur recursion gives the exact solution.
    rng = np.random.default_rng(2)
    n = 12
    J = 0.9 * np.eye(n) + 0.1 * np.eye(n, k=1)
    Qr = np.linalg.qr(rng.normal(size=(n, n)))[0]
    A = Qr @ J @ Qr.T
    C = np.eye(n)
    loop = SchurLoop(A)
    assert loop._eig is None
    for X, Xd in ((loop.solve(C), solve_discrete_lyapunov(A, C, method="direct")),
                  (loop.solve_adjoint(C), solve_discrete_lyapunov(A.T, C, method="direct"))):
        assert np.linalg.norm(X - Xd) < 1e-9 * np.linalg.norm(Xd)


def test_schur_recursion_and_eigenvector_formula_agree_on_the_tall_loop(repo_root):
    specimen = load_specimen(repo_root / "config" / "uniform_30storey.yaml")
    model = specimen.complete_model()
    Acl = model.closed_loop(NEUTRAL_GAINS)
    Q = model.E @ model.E.T
    forced = SchurLoop(Acl)
    forced._eig = None  # the Schur recursion whatever the eigenvectors
    X = forced.solve(Q)
    assert np.linalg.norm(Acl @ X @ Acl.T - X + Q) < 1e-10 * max(np.linalg.norm(Q), np.linalg.norm(X))
    Y = SchurLoop(Acl).solve(Q)
    assert np.linalg.norm(X - Y) < 1e-9 * np.linalg.norm(Y)


def _three_atmd_problem(repo_root):
    from pcatmd_control.model.complete_model import PhaseGains

    specimen = load_specimen(repo_root / "config" / "sadek_10storey_3atmd.yaml")
    model = specimen.complete_model()
    problem = design_problem(specimen, model)
    gains = tuple(PhaseGains(Ga=1000.0 * (1 + 0.1 * i), ga=0.7 - 0.05 * i) for i in range(model.n_atmds))
    return problem, model.phase_gain_matrix(gains)


def test_rms_limit_gradients_from_the_eigenvector_basis_equal_the_schur_solves(repo_root):
    problem, G = _three_atmd_problem(repo_root)
    assert problem.output_limits
    rms, grads = problem.output_rms_grad(G)
    problem.forget_loops()
    loop = problem.schur_loop(G)
    assert loop._eig is not None
    loop._eig = None  # every P_i by the Schur recursion, as on a defective loop
    loop.eigenvalues = np.diag(loop.T).copy()
    rms_s, grads_s = problem.output_rms_grad(G)
    assert np.allclose(rms, rms_s, rtol=1e-9)
    for g, gs in zip(grads, grads_s, strict=True):
        assert np.allclose(g * problem.free, gs * problem.free, rtol=1e-6, atol=1e-9 * np.max(np.abs(gs)))


def test_margin_derivatives_equal_central_differences_of_the_eigenvalues(repo_root):
    problem, G = _three_atmd_problem(repo_root)
    rng = np.random.default_rng(3)
    dGs = [rng.normal(size=G.shape) * problem.free * np.max(np.abs(G)) for _ in range(4)]
    d_rho, d_zeta = problem.margin_derivatives(G, dGs)
    h = 1e-5
    for k, d in enumerate(dGs):
        (rp, zp), (rm, zm) = problem.margin_values(G + h * d), problem.margin_values(G - h * d)
        assert d_rho[k] == pytest.approx((rp - rm) / (2 * h), rel=1e-3, abs=1e-3 * np.max(np.abs(d_rho)))
        assert d_zeta[k] == pytest.approx((zp - zm) / (2 * h), rel=1e-3, abs=1e-3 * np.max(np.abs(d_zeta)))


def test_decentralised_margin_jacobian_equals_central_differences(repo_root):
    from pcatmd_control.design.decentralised_design import _LogProblem
    from pcatmd_control.design.gain_design import robust_scenarios
    from pcatmd_control.design.robustness import check_models

    specimen = load_specimen(repo_root / "config" / "sadek_10storey_3atmd.yaml")
    model = specimen.complete_model()
    problem = design_problem(specimen, model)
    lp = _LogProblem(model, problem)
    spec = specimen.design.robustness
    scen, _verify = robust_scenarios(model, problem, spec, check_models(specimen, spec))
    lp.scenarios = scen[:4]  # gain scalings: each its own loop
    m = model.n_atmds
    th = np.concatenate([np.log([900.0, 1100.0, 1300.0]), np.log([0.6, 0.7, 0.8])])[: 2 * m]
    jac = lp.margin_jac(th)
    h = 1e-5
    fd = np.column_stack([(lp.margin(th + h * e) - lp.margin(th - h * e)) / (2 * h) for e in np.eye(th.size)])
    scale = np.maximum(np.max(np.abs(fd), axis=1, keepdims=True), 1e-12)
    assert np.max(np.abs(jac - fd) / scale) < 1e-3
