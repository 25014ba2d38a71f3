"""The tall-building comparison of docs/baselines.md is what `pcatmd simulate --record all`
gives on the three Sadek 10-storey configs: every number of the table, recomputed."""

from __future__ import annotations

import re

import pytest
from pcatmd_sim.plant.tall_comparison import TALL_CONFIGS, comparison_rows, markdown_table, run_config


def _cells(table: str) -> list[list[str]]:
    rows = [line for line in table.strip().splitlines() if line.startswith("| ") and "---" not in line]
    return [[c.strip() for c in row.strip("|").split("|")] for row in rows[1:]]


@pytest.fixture(scope="module")
def rows(repo_root):
    return comparison_rows({c: run_config(repo_root / c) for c in TALL_CONFIGS})


def test_baselines_page_table_is_what_the_simulator_gives(repo_root, rows):
    text = (repo_root / "docs" / "baselines.md").read_text()
    m = re.search(r"<!-- tall-comparison:begin -->\n(.*?)\n<!-- tall-comparison:end -->", text, re.S)
    assert m, "docs/baselines.md has no tall-comparison table"
    ours, page = _cells(markdown_table(rows)), _cells(m.group(1))
    assert len(page) == len(ours) == 9
    # BLAS may sum in another order on another machine: the last printed digit may move by one.
    tol = [None, None, 0.15, 0.15, 0.15, 0.15, 0.015, 2.0]
    for a, b in zip(ours, page, strict=True):
        assert a[:2] == b[:2]
        for x, y, t in zip(a[2:], b[2:], tol[2:], strict=True):
            assert float(x) == pytest.approx(float(y), abs=t), (a, b)


def test_comparison_has_one_two_three_atmds_of_the_same_total_mass(rows, repo_root):
    from pcatmd_control.config.specimen import load_specimen

    assert [r["n_atmds"] for r in rows] == [1] * 3 + [2] * 3 + [3] * 3
    masses = [sum(a.moving_mass for a in load_specimen(repo_root / c).system.atmds)
              for c in TALL_CONFIGS]
    assert masses == pytest.approx([masses[0]] * 3, rel=1e-12)
    assert [r["floors"] for r in rows[::3]] == [[10], [10, 9], [10, 9, 8]]
    # The H2-matched centralised LQR and the decentralised PCA-ATMDs reduce the roof's RMS alike
    # (within a point), the passive devices less; with design.response_limits the PCA-ATMDs stay
    # within their stroke (1 m) and motor force limits (1 g of each ATMD's moving mass) on every
    # record and every ATMD is used (none switched off).
    specimens = [load_specimen(repo_root / c) for c in TALL_CONFIGS]
    for i in range(0, 9, 3):
        passive, pca, lqr = rows[i:i + 3]
        limit = min(lim.motor_force_n for lim in specimens[i // 3].atmd_limits)
        assert pca["RL2_pct"] > passive["RL2_pct"] + 3 and abs(pca["RL2_pct"] - lqr["RL2_pct"]) < 1
        assert pca["max_peak_stroke_m"] <= 1.0 and pca["max_peak_force_N"] <= limit
        assert min(g[0] for g in pca["gains"]) > 100.0  # Ga of every ATMD, N·s/m
