"""The on-disk design cache (pcatmd_control.design.design_cache): what invalidates it, that a corrupt file
is ignored with a warning, and that `simulate` gives the same numbers from it."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from pcatmd_control.config.specimen import load_specimen
from pcatmd_control.design import design_cache
from pcatmd_control.filter.iir_filter import IirFilter
from pcatmd_control.model.complete_model import PhaseGains


@pytest.fixture
def cache(tmp_path, monkeypatch):
    d = tmp_path / "cache"
    monkeypatch.setenv("PCATMD_CACHE_DIR", str(d))
    return d / design_cache.SUBDIR


def test_fingerprint_follows_every_part_of_the_specimen(specimen, paper_config) -> None:
    fp = design_cache.fingerprint(specimen)
    assert fp == design_cache.fingerprint(load_specimen(paper_config))  # same content, same key
    b = specimen.system.building
    masses = list(b.floor_masses)
    masses[0] = np.nextafter(masses[0], np.inf)  # one ulp on one floor mass
    heavier = dataclasses.replace(specimen, system=dataclasses.replace(
        specimen.system, building=dataclasses.replace(b, floor_masses=tuple(masses))))
    assert design_cache.fingerprint(heavier) != fp
    sos = specimen.filter.sos.copy()
    sos[0, 0] *= 1 + 1e-15
    assert design_cache.fingerprint(dataclasses.replace(specimen, filter=IirFilter(sos))) != fp
    tighter = dataclasses.replace(specimen.design, robustness=dataclasses.replace(
        specimen.design.robustness, Ga_scale=specimen.design.robustness.Ga_scale + 0.5))
    assert design_cache.fingerprint(dataclasses.replace(specimen, design=tighter)) != fp
    # The filter's running registers are not design input.
    running = IirFilter(specimen.filter.sos)
    running.step(1.0)
    assert design_cache.fingerprint(dataclasses.replace(specimen, filter=running)) == fp
    # Types are tagged: 1 (int) and 1.0 (float), a tuple of two and two values differ.
    assert design_cache.fingerprint(1) != design_cache.fingerprint(1.0)
    assert design_cache.fingerprint((1.0, 2.0)) != design_cache.fingerprint(1.0, 2.0)
    with pytest.raises(design_cache.FingerprintError):
        design_cache.fingerprint(object())


def _counting(value):
    calls = []

    def compute():
        calls.append(1)
        return value

    return compute, calls


def _cached(compute, warn=None, parts=("x",)):
    return design_cache.cached("test", parts, compute, lambda v: {"v": v},
                               lambda d: design_cache.finite_float(d["v"], "v"),
                               warn or (lambda m: None))


def test_second_call_reads_the_file_and_code_change_misses(cache, monkeypatch) -> None:
    compute, calls = _counting(2.5)
    assert _cached(compute) == (2.5, None) and len(calls) == 1
    value, path = _cached(compute)
    assert value == 2.5 and path is not None and path.parent == cache and len(calls) == 1
    assert _cached(compute, parts=("y",))[1] is None and len(calls) == 2  # other inputs, other key
    monkeypatch.setattr(design_cache, "_CODE_VERSION", "another version of the code")
    assert _cached(compute)[1] is None and len(calls) == 3


def test_an_entry_written_under_another_blas_kernel_is_not_read(cache, monkeypatch) -> None:
    compute, calls = _counting(2.5)
    monkeypatch.setattr(design_cache, "_blas", lambda: "openblas 0.3.30 SkylakeX")
    assert _cached(compute)[1] is None and len(calls) == 1
    assert _cached(compute)[1] is not None and len(calls) == 1
    monkeypatch.setattr(design_cache, "_blas", lambda: "openblas 0.3.30 Haswell")
    assert _cached(compute)[1] is None and len(calls) == 2  # its own entry, not SkylakeX's digits
    assert len(list(cache.glob("test-*.json"))) == 2


def test_the_blas_configuration_names_the_kernel_openblas_coretype_selects(tmp_path) -> None:
    import subprocess
    import sys

    code = "from pcatmd_control.model.blas import blas_configuration; print(blas_configuration())"
    lines = [subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                            env={"PATH": "/usr/bin:/bin", "OPENBLAS_CORETYPE": core}).stdout.strip()
             for core in ("Haswell", "Prescott")]
    assert lines[0] != lines[1]
    assert "Haswell" in lines[0] or "OPENBLAS_CORETYPE=Haswell" in lines[0]


def test_every_design_runs_on_one_blas_thread(specimen, monkeypatch) -> None:
    from pcatmd_control.design import gain_design
    from pcatmd_control.model.blas import blas_controller

    ctl = blas_controller()
    if ctl is None:
        pytest.skip("threadpoolctl is not installed: nothing to pin")
    seen = []
    inner = gain_design._design_phase_gains

    def spy(*args, **kwargs):
        seen.append({i["num_threads"] for i in ctl.info() if i.get("user_api") == "blas"})
        return inner(*args, **kwargs)

    monkeypatch.setattr(gain_design, "_design_phase_gains", spy)
    with ctl.limit(limits=2, user_api="blas"):
        gain_design.design_phase_gains(specimen, robust=False)
    assert seen == [{1}]


@pytest.mark.parametrize("content", ["{not json", json.dumps({"format": design_cache.FORMAT, "key": "other",
                                                               "value": {"v": 1.0}}),
                                     "KEY_OK_BAD_VALUE", ""])
def test_corrupt_file_is_ignored_with_a_warning_and_replaced(cache, content) -> None:
    compute, calls = _counting(7.0)
    _cached(compute)
    (path,) = cache.glob("test-*.json")
    if content == "KEY_OK_BAD_VALUE":
        doc = json.loads(path.read_text())
        doc["value"] = {"v": float("nan")}
        content = json.dumps(doc)
    path.write_text(content)
    warnings: list[str] = []
    assert _cached(compute, warnings.append) == (7.0, None) and len(calls) == 2
    assert len(warnings) == 1 and "ignoring the unreadable design cache file" in warnings[0]
    assert str(path) in warnings[0]
    assert _cached(compute, warnings.append)[1] == path and len(warnings) == 1  # rewritten, valid


def test_off_and_unwritable(tmp_path, monkeypatch) -> None:
    monkeypatch.setenv("PCATMD_CACHE_DIR", "off")
    compute, calls = _counting(1.0)
    assert _cached(compute) == (1.0, None) and _cached(compute) == (1.0, None) and len(calls) == 2
    blocker = tmp_path / "file"
    blocker.write_text("a file, not a directory")
    monkeypatch.setenv("PCATMD_CACHE_DIR", str(blocker))
    warnings: list[str] = []
    assert _cached(compute, warnings.append) == (1.0, None)
    assert len(warnings) == 1 and "could not write the design cache" in warnings[0]


def test_designed_gains_from_the_cache_equal_the_design(specimen, cache) -> None:
    from pcatmd_control.design.gain_design import design_phase_gains

    want = design_phase_gains(specimen).all_gains
    cold, path0 = design_cache.designed_gains(specimen)
    warm, path1 = design_cache.designed_gains(specimen, design=lambda: pytest.fail("designed again"))
    assert path0 is None and path1 is not None
    assert cold == warm == want  # exact: JSON keeps every bit of a float
    # A cached entry for another number of ATMDs (or a non-positive gain) is refused.
    doc = json.loads(path1.read_text())
    doc["value"] = doc["value"] * 2
    path1.write_text(json.dumps(doc))
    warnings: list[str] = []
    again, _ = design_cache.designed_gains(specimen, design=lambda: want, warn=warnings.append)
    assert again == want and "expected a list of 1" in warnings[0]
    doc["value"] = [{"Ga": -1.0, "ga": 0.5}]
    path1.write_text(json.dumps(doc))
    warnings.clear()
    design_cache.designed_gains(specimen, design=lambda: (PhaseGains(1.0, 1.0),), warn=warnings.append)
    assert "not positive" in warnings[0]


def test_simulate_reads_the_cache_and_prints_the_same(cache, capsys, monkeypatch) -> None:
    from pcatmd_sim.cli import main

    args = ["simulate", "--record", "el_centro", "--json"]
    assert main(args) == 0
    cold = capsys.readouterr()
    assert main(args) == 0
    warm = capsys.readouterr()
    assert "read from the design cache" not in cold.err
    assert warm.err.count("read from the design cache") == 2  # gains and the LQR, in the one cache
    a, b = json.loads(cold.out), json.loads(warm.out)
    assert b[0]["gains"]["source"].startswith("designed for the specimen")
    for obj in (a, b):  # where the gains and K came from (designed, or the cache file) apart
        obj[0]["gains"].pop("source")
        obj[0].pop("lqr_design")
    assert a == b
    for path in cache.glob("*.json"):
        path.write_text("garbage")
    assert main(args) == 0
    bad = capsys.readouterr()
    assert bad.err.count("ignoring the unreadable design cache file") == 2  # gains and LQR
    assert json.loads(bad.out)[0]["pca_atmd"] == a[0]["pca_atmd"]


def test_a_cached_simulate_imports_no_scipy(tmp_path) -> None:
    """With the design read from the cache, `simulate` runs on numpy alone: loading the specimen
    imports neither scipy.optimize (filter designer) nor scipy.linalg (Nyquist check), and the gain
    design (scipy.optimize) is not imported at all (issue 12: two thirds of --record all)."""
    import os
    import subprocess
    import sys

    env = {**os.environ, "PCATMD_CACHE_DIR": str(tmp_path / "cache")}
    code = ("import sys; from pcatmd_sim.cli import main; main(['simulate', '--record', 'el_centro']); "
            "print(sorted(m for m in sys.modules if m == 'scipy' or m.startswith('scipy.') "
            "or m == 'pcatmd_control.design.gain_design'), file=sys.stderr)")
    first = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True)
    assert "pcatmd_control.design.gain_design" in first.stderr.splitlines()[-1]  # cold: designed here
    warm = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True)
    assert "read from the design cache" in warm.stderr
    assert warm.stderr.splitlines()[-1] == "[]"
    assert warm.stdout == first.stdout


def test_a_cached_lqr_gain_that_does_not_stabilise_the_structure_is_redesigned(specimen, cache, capsys,
                                                                              monkeypatch) -> None:
    """A finite K of the right shape is not enough: one that makes A - B·K unstable would run as
    "the LQR" baseline without a word."""
    from pcatmd_control.design.gain_design import design_phase_gains
    from pcatmd_sim.plant import run_inputs

    gains = design_phase_gains(specimen).gains
    K, _ = run_inputs.resolve_lqr(specimen, (gains,))
    (path,) = cache.glob("matched_lqr-*.json")
    doc = json.loads(path.read_text())
    d = specimen.structure_model().discrete
    doc["value"]["K"] = (-1e3 * d.Bd.T / float(np.linalg.norm(d.Bd)) ** 2).tolist()  # positive feedback
    path.write_text(json.dumps(doc))
    capsys.readouterr()
    again, _ = run_inputs.resolve_lqr(specimen, (gains,))
    err = capsys.readouterr().err
    assert "ignoring the unreadable design cache file" in err and "spectral radius" in err
    np.testing.assert_array_equal(again, K)


def test_a_second_list_form_simulate_reads_the_n_atmd_design_from_the_cache(cache, capsys, monkeypatch,
                                                                            repo_root) -> None:
    """The decentralised design of a list-form config (and its centralised LQR) is cached as the
    one-ATMD design is: the second `simulate` of the same config designs nothing."""
    from types import SimpleNamespace

    from pcatmd_control.design import gains as design_entry
    from pcatmd_sim.cli import main

    calls = []

    def design(specimen, *args, **kwargs):
        calls.append(specimen.n_atmds)
        # Small stable gains stand in for the design (minutes under load; not what is tested).
        gains = (PhaseGains(100.0, 1.0),) * specimen.n_atmds
        return SimpleNamespace(gains=gains, all_gains=gains, decided_by="stand-in")

    monkeypatch.setattr(design_entry, "design_gains", design)
    args = ["simulate", "--config", str(repo_root / "config" / "sadek_10storey_3atmd.yaml"),
            "--record", "el_centro", "--json"]
    assert main(args) == 0
    cold = capsys.readouterr()
    assert main(args) == 0
    warm = capsys.readouterr()
    assert calls == [3]
    assert "read from the design cache" not in cold.err
    assert warm.err.count("read from the design cache") == 2  # gains and the full-state LQR
    assert {p.name.split("-")[0] for p in cache.glob("*.json")} == {"decentralised_gains", "matched_lqr"}
    a, b = json.loads(cold.out), json.loads(warm.out)
    assert a[0]["pca_atmd"] == b[0]["pca_atmd"]


def _cached_entry(tmp_path, monkeypatch, specimen):
    import json

    from pcatmd_sim.plant.run_inputs import resolve_gains

    monkeypatch.setenv("PCATMD_CACHE_DIR", str(tmp_path / "cache"))
    designed, _ = resolve_gains(specimen, "designed")
    (entry,) = (tmp_path / "cache").rglob("phase_gains-*.json")
    return designed, entry, json.loads(entry.read_text())


def test_a_cache_entry_with_unstable_gains_is_designed_afresh(tmp_path, monkeypatch, specimen, capsys):
    """A cache file holding gains that make the loop unstable (another code's, hand-edited) stopped
    every later `simulate` with "gains ... make the sampled-data loop unstable" -- blaming the
    gains, not the cache -- and was never replaced."""
    import json

    from pcatmd_sim.plant.run_inputs import resolve_gains

    designed, entry, doc = _cached_entry(tmp_path, monkeypatch, specimen)
    doc["value"] = [{"Ga": 1e6, "ga": 50.0}]
    entry.write_text(json.dumps(doc))
    capsys.readouterr()
    gains, source = resolve_gains(specimen, "designed")
    assert gains == designed and "read from the design cache" not in source
    err = capsys.readouterr().err
    assert f"ignoring the unreadable design cache file {entry}" in err and "unstable" in err
    assert json.loads(entry.read_text())["value"] == [{"Ga": g.Ga, "ga": g.ga} for g in designed]
    assert "read from the design cache" in resolve_gains(specimen, "designed")[1]


def test_a_cache_file_of_nested_brackets_is_not_a_traceback(tmp_path, monkeypatch, specimen, capsys):
    from pcatmd_sim.plant.run_inputs import resolve_gains

    designed, entry, _ = _cached_entry(tmp_path, monkeypatch, specimen)
    entry.write_text("[" * 100_000)
    capsys.readouterr()
    assert resolve_gains(specimen, "designed")[0] == designed  # RecursionError escaped before
    assert "ignoring the unreadable design cache file" in capsys.readouterr().err


def test_a_second_list_form_simulate_reads_every_design_and_writes_no_cache_file(cache, repo_root) -> None:
    """`simulate` of a list-form config, run twice: the second run starts from the cache -- it
    says it read both designs (the gains and the LQR) from it, rewrites no cache file and adds
    none, imports no optimiser, and prints the same tables."""
    import os
    import subprocess
    import sys

    cfg = str(repo_root / "config" / "sadek_10storey_3atmd.yaml")
    # The gains entry seeded with small stable stand-in gains: the real 3-ATMD design takes
    # minutes under load, and what is counted here is what the runs read and write.
    specimen = load_specimen(cfg)
    design_cache.designed_gains(specimen, design=lambda: (PhaseGains(100.0, 1.0),) * specimen.n_atmds)
    (seeded,) = cache.glob("decentralised_gains-*.json")
    code = ("import sys; from pcatmd_sim.cli import main; "
            f"main(['simulate', '--config', {cfg!r}, '--record', 'el_centro', '--no-plots']); "
            "print(sorted(m for m in sys.modules if m.startswith('scipy.optimize') "
            "or m.startswith('pcatmd_control.design.') and m.endswith(('_design', 'gains', 'lqr'))), "
            "file=sys.stderr)")
    env = {**os.environ, "PCATMD_CACHE_DIR": str(cache.parent)}

    def run() -> subprocess.CompletedProcess:
        return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                              check=True, timeout=600)

    first = run()
    assert first.stderr.count("read from the design cache") == 1  # the gains; the LQR designed here
    files = {p.name: (p.stat().st_mtime_ns, p.stat().st_size) for p in cache.glob("*.json")}
    assert seeded.name in files and len(files) == 2  # the gains and the LQR, one entry each
    second = run()
    assert second.stderr.count("read from the design cache") == 2  # the gains and the LQR
    assert {p.name: (p.stat().st_mtime_ns, p.stat().st_size) for p in cache.glob("*.json")} == files
    assert second.stderr.splitlines()[-1] == "[]"  # no optimiser, no design module imported
    assert second.stdout == first.stdout
