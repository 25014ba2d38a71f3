"""``pcatmd study tall``: the tall-building page, its JSON and figures come from one command, and the
published numbers (docs/tall_building.md, the README's tall table) are that command's."""

from __future__ import annotations

import csv
import json

import pytest
from conftest import run_pcatmd
from helpers.paths import REPO
from pcatmd_sim.plant import tall_study

PUBLISHED = REPO / "docs" / "tall_building.json"
PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def published() -> dict:
    return json.loads(PUBLISHED.read_text())


@pytest.fixture(scope="module")
def reduced(tmp_path_factory) -> tuple[int, str, dict, object]:
    out = tmp_path_factory.mktemp("study")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("PCATMD_ROOT", str(REPO))
        rc, _stdout, err = run_pcatmd("study", "tall", "--records", "1", "--out", str(out))
    assert rc in (0, 4), err
    return rc, err, json.loads((out / "tall_building.json").read_text()), out


def test_a_reduced_study_writes_the_page_its_json_and_every_figure(reduced) -> None:
    rc, err, data, out = reduced
    assert data["reduced"] and data["records_per_set"] == 1
    for f in data["files"]:
        assert (out / f).is_file(), f
    pngs = [f for f in data["files"] if f.endswith(".png")]
    assert len(pngs) == 3 and all((out / f).read_bytes()[:8] == PNG for f in pngs)
    # The page is made from the JSON alone: what the test of the published page relies on.
    assert (out / "tall_building.md").read_text() == tall_study.render(data)
    with open(out / "img" / "tall_tradeoff_3atmd.csv") as f:
        fams = {p["family"] for p in csv.DictReader(f)}
    assert fams == {"passive TMD (same device)", "PCA-ATMD", "LQR full state", "local-sensor output feedback"}
    # Exit 1 exactly when a row is marked over the configs' limits, and the page marks it.
    over = tall_study.limits_exceeded(data)
    assert rc == (4 if over else 0) and ("exceed" in err) == bool(over)
    if over:
        assert "| ! " in (out / "tall_building.md").read_text()


def test_a_reduced_study_has_the_published_structure(reduced, published) -> None:
    _rc, _err, data, _out = reduced
    assert set(data["sets"]) == set(published["sets"]) == {"paper", "farfield"}
    for s, by in data["sets"].items():
        assert set(by) == {"1atmd", "3atmd"}
        for key, rep in by.items():
            got = [r["variant"] for r in rep["rows"]]
            assert got == [r["variant"] for r in published["sets"][s][key]["rows"]]
            assert {"sof_equal_peak", "sof_equal_rms", "lqr_equal_peak", "md_only_limited"} <= set(got)
            assert all(len(r["records"]) == 1 and "beta" in r["stats"]["roof_rl2_pct"] for r in rep["rows"])
            against = {p["than"] for p in rep["paired"] if p["better"] == "pca_atmd"}
            assert against == set(got) - {"pca_atmd"}
        assert {p["better"] for p in data["one_vs_three"][s]} >= {"pca_atmd, 3 ATMDs"}
    assert data["readme_table"] is None  # a reduced study leaves the README's rows alone


def test_the_published_page_is_the_published_json(published) -> None:
    assert not published["reduced"]
    assert (REPO / "docs" / "tall_building.md").read_text() == tall_study.render(published)
    for f in published["files"]:
        assert (REPO / "docs" / f).is_file(), f
    n = {s: {len(r["records"]) for rep in v.values() for r in rep["rows"]}
         for s, v in published["sets"].items()}
    assert n == {"paper": {7}, "farfield": {44}}


def test_the_readmes_tall_table_is_the_published_json(published) -> None:
    assert tall_study.readme_block((REPO / "README.md").read_text()) == tall_study.readme_table(published)


def test_the_check_of_the_published_numbers_flags_a_figure_moved_past_its_tolerance(published) -> None:
    import copy

    moved = copy.deepcopy(published)
    stats = moved["sets"]["paper"]["1atmd"]["rows"][0]["stats"]
    stats["roof_rl2_pct"]["median"] += 0.5 * tall_study.TOLERANCE_POINTS
    assert tall_study.check_published(moved, published) == []
    stats["roof_rl2_pct"]["median"] += 2.0 * tall_study.TOLERANCE_POINTS
    stats["peak_stroke_m"]["mean"] *= 1.0 + 2.0 * tall_study.TOLERANCE_REL
    bad = tall_study.check_published(moved, published)
    assert len(bad) == 2 and all("paper/1atmd/configured/" in b for b in bad)


#: What CI re-computes from scratch against the published JSON: every row of the paper set (its
#: seven records) on each config, and the README's tall rows. The FEMA P695 suite's rows (44
#: records per config, four fifths of the study's time) are the same code on other records: `pcatmd
#: study tall` regenerates them, and the published page and JSON are held to each other above.
FRESH_SUBSET = (*(f"paper/{key}" for key in tall_study.CONFIGS), "readme")


def _fresh(part: str) -> dict:
    """The study's JSON restricted to ``part`` (``paper/<config>`` or ``readme``), computed now
    exactly as :func:`tall_study.run_study` computes it (without the trade-off figure's points,
    which no published number depends on)."""
    if part == "readme":
        from pcatmd_sim.plant.tall_comparison import TALL_CONFIGS, comparison_rows, run_config

        return {"sets": {}, "readme_table": comparison_rows({c: run_config(REPO / c) for c in TALL_CONFIGS})}
    from pcatmd_control.config.specimen import load_specimen
    from pcatmd_sim.plant.baseline_report import baseline_report

    set_name, key = part.split("/")
    config = REPO / tall_study.CONFIGS[key]
    specimen = load_specimen(config)
    rep = baseline_report(specimen, config, tall_study.record_sets(specimen, None)[set_name])
    rep.pop("tradeoff")
    return {"sets": {set_name: {key: rep}}, "readme_table": None}


def _published_part(published: dict, part: str) -> dict:
    if part == "readme":
        return {"sets": {}, "readme_table": published["readme_table"]}
    set_name, key = part.split("/")
    return {"sets": {set_name: {key: published["sets"][set_name][key]}}, "readme_table": None}


@pytest.mark.full
@pytest.mark.parametrize("part", FRESH_SUBSET)
def test_a_fresh_study_reproduces_the_published_numbers(part, published) -> None:
    # Every mean and median of every row of the part, and the README rows' averages, within
    # tall_study.TOLERANCE_POINTS (RL, points) or TOLERANCE_REL (strokes, forces).
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("PCATMD_ROOT", str(REPO))
        fresh = _fresh(part)
    want = _published_part(published, part)
    assert tall_study.flat_numbers(want), part  # the part is published: the check compares something
    assert tall_study.check_published(fresh, want) == []


@pytest.mark.parametrize("argv, names", [(("--records", "0"), "--records"), (("--records", "x"), "--records"),
                                         (("--out", "/proc/nope"), "--out")])
def test_bad_input_is_one_line_naming_it(argv: tuple[str, ...], names: str) -> None:
    rc, _out, err = run_pcatmd("study", "tall", *argv)
    assert rc == 2 and names in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
