"""The seven-record table of docs/simulate.md is what `pcatmd simulate --record all --gains paper` gives today
(scripts/seven_records_table.py writes it): every number recomputed, and a record whose run
failed marked as such."""

from __future__ import annotations

import importlib.util

import pytest


@pytest.fixture(scope="module")
def tool(repo_root):
    spec = importlib.util.spec_from_file_location("seven_records_table",
                                                  repo_root / "scripts" / "seven_records_table.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def records(tool):
    return tool.run_command()


def test_seven_record_table_of_the_docs_is_what_simulate_prints_today(repo_root, tool, records):
    page = tool.cells(tool.page_block((repo_root / "docs" / "simulate.md").read_text(encoding="utf-8")))
    ours = tool.cells(tool.markdown_table(records))
    stale = "docs/simulate.md's seven-record table is stale: run scripts/seven_records_table.py"
    assert len(page) == len(ours) == 8, stale
    # BLAS may sum in another order on another machine: the last printed digit may move by one.
    for a, b in zip(ours, page, strict=True):
        assert a[0] == b[0] and a[-1] == b[-1], (a, b)
        for x, y in zip(a[1:-1], b[1:-1], strict=True):
            if x or y:
                assert float(x) == pytest.approx(float(y), abs=0.15), (a, b)


def test_a_run_that_tripped_the_interlock_is_marked_tripped_in_the_table(tool, records):
    table = tool.markdown_table(records)
    for rec in records:
        row = next(ln for ln in table.splitlines() if ln.startswith(f"| {tool.LABELS[rec['record']]} |"))
        failed = [f for f in rec["failures"] if f.startswith(f"{rec['record']} pca_atmd: ")]
        tripped = any("interlock tripped" in f for f in failed)
        assert ("**tripped**: stroke interlock at t = " in row) == tripped, row
        assert row.endswith("| ok |") == (not failed), row
