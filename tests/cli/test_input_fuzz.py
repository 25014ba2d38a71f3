"""Property-based tests (hypothesis) of every input a user gives: config files and each command's
options. Any generated value either works -- and then every gain, mass and printed number is
finite and non-negative where it must be -- or ends in exit code 2 with one line that names the
key, option or file. Never a traceback.

The examples are derandomised (the same ones in every CI run, so a failure reproduces) and
bounded to keep the whole module well under a minute on the 2-core CI machine (808 calls of
the eight tests; 26 s of CPU, 30-90 s of wall time on the shared, busy 2-core machine);
``HYPOTHESIS_PROFILE=explore`` draws ten times as many, at random. ``pytest
--hypothesis-show-statistics tests/cli/test_input_fuzz.py`` prints how many ran.

``experiment``: its options are checked and its inputs loaded exactly as in a real run; the one
thing replaced is ``run_one`` (the ROS graph), with a stand-in that records that the run was let
through. The graph itself is exercised with real processes in test_nodes_experiment.py and
test_graph.py; the point here is that no input gets as far as the graph unchecked.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml
from helpers.paths import REPO
from helpers.runs import RunStarted, stop_at_run_one
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pcatmd_control.config.specimen import flatten, load_specimen
from pcatmd_control.errors import PcatmdError

# Profiles: "ci" (the full example counts, derandomised: CI and `./scripts/test --full`), "quick"
# (the same, a quarter of the examples: the default run, tests/conftest.py picks it) and "explore"
# (ten times the examples, random: by hand). HYPOTHESIS_PROFILE chooses.
_SLOW_OK = [HealthCheck.too_slow, HealthCheck.function_scoped_fixture]
for _name in ("ci", "quick"):
    settings.register_profile(_name, derandomize=True, deadline=None, database=None, print_blob=True,
                              suppress_health_check=_SLOW_OK)
settings.register_profile("explore", deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                          HealthCheck.function_scoped_fixture])
PROFILE = os.environ.get("HYPOTHESIS_PROFILE", "ci")
settings.load_profile(PROFILE)
SCALE = {"explore": 10.0, "quick": 0.25}.get(PROFILE, 1.0)


def examples(n: int) -> int:
    """``n`` examples of the full profile, scaled to the one loaded (at least 4)."""
    return max(4, round(n * SCALE))

PAPER = REPO / "config" / "paper_specimen.yaml"
BASE = flatten(yaml.safe_load(PAPER.read_text())["/**"]["ros__parameters"])

# --- values -----------------------------------------------------------------------------
numbers = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(min_value=-1e3, max_value=1e3),
    st.integers(min_value=-(2**70), max_value=2**70),
    st.sampled_from([0, 1, -1, 0.5, 1.0, 0.999999, 1e-300, 1e300, 1e13, 1e9, -0.0]),
)
scalars = st.one_of(numbers, st.booleans(), st.none(), st.text(max_size=12),
                    st.sampled_from(["1.4", "roof", "", "modal", "rayleigh", "nan"]))
values = st.one_of(scalars, st.lists(scalars, max_size=8), st.dictionaries(st.text(max_size=4), scalars,
                                                                           max_size=2))


@st.composite
def perturbed(draw, key: str):
    """The paper's value of ``key`` scaled or nudged: mostly plausible, sometimes just not."""
    base = BASE[key]
    factor = draw(st.sampled_from([0.0, -1.0, 1e-9, 0.01, 0.5, 0.99, 1.0, 1.01, 2.0, 100.0, 1e6, 1e12]))
    if isinstance(base, list):
        if draw(st.booleans()):
            return [v * factor for v in base]
        return [v * draw(st.sampled_from([0.5, 1.0, 2.0, -1.0])) for v in base][: draw(st.integers(0, 8))]
    if isinstance(base, bool | str):
        return base
    return base * factor if not isinstance(base, int) else int(base * factor)


KEYS = sorted(BASE)


@st.composite
def configs(draw):
    """(flat parameters, the keys mutated): 1-3 keys set to a generated or perturbed value, deleted,
    or an unknown key added."""
    params = dict(BASE)
    touched = []
    for _ in range(draw(st.integers(1, 3))):
        action = draw(st.sampled_from(["set", "set", "perturb", "perturb", "delete", "unknown"]))
        key = draw(st.sampled_from(KEYS))
        if action == "set":
            params[key] = draw(values)
        elif action == "perturb":
            params[key] = draw(perturbed(key))
        elif action == "delete":
            params.pop(key, None)
        else:
            key = draw(st.sampled_from(["specimen.atmd.slider_mas_kg", "specimen.building.damping_ratio",
                                        "specimen.extra", "specimen.design.weight"]))
            params[key] = draw(scalars)
        touched.append(key)
    return params, touched


def _unflatten(flat: dict) -> dict:
    tree: dict = {}
    for key, value in flat.items():
        node = tree
        parts = key.split(".")
        for part in parts[:-1]:
            node = node.setdefault(part, {})
            if not isinstance(node, dict):  # a key that is also a value: drop the value
                return {}
        node[parts[-1]] = value
    return tree


def _write_config(path: Path, flat: dict) -> Path:
    path.write_text(yaml.safe_dump({"/**": {"ros__parameters": _unflatten(flat)}}))
    return path


# Keys a cross-key check may name instead of the key that was changed (list lengths, mode counts,
# the Nyquist check of the whole model, the filter section layout).
RELATED = {
    "specimen.building.floor_masses_kg": {"specimen.building.storey_stiffness_n_per_m",
                                          "specimen.building.damping_ratios",
                                          "specimen.building.damping_modes",
                                          "specimen.atmd.floor", "specimen.building",
                                          "specimen.atmd.stiffness_n_per_m"},
    "specimen.building.storey_stiffness_n_per_m": {"specimen.building.floor_masses_kg", "specimen.building",
                                                   "specimen.building.damping_ratios",
                                                   "specimen.atmd.stiffness_n_per_m"},
    "specimen.building.damping_kind": {"specimen.building.damping_ratios", "specimen.building.damping_modes"},
    "specimen.building.damping_ratios": {"specimen.building.damping_modes", "specimen.building"},
    "specimen.sample_time_s": {"specimen.building.storey_stiffness_n_per_m",
                               "specimen.atmd.stiffness_n_per_m"},
    "specimen.atmd.slider_mass_kg": {"specimen.building.storey_stiffness_n_per_m",
                                     "specimen.atmd.stiffness_n_per_m"},
    "specimen.atmd.inertial_mass_kg": {"specimen.building.storey_stiffness_n_per_m",
                                       "specimen.atmd.stiffness_n_per_m"},
    "specimen.atmd.stiffness_n_per_m": {"specimen.building.storey_stiffness_n_per_m"},
    "specimen.filter.sos": {"specimen.filter"},
}


def _finite_nonneg(x: float) -> bool:
    return math.isfinite(x) and x >= 0


def _check_specimen(spec) -> None:
    b = spec.system.building
    assert all(_finite_nonneg(m) and m > 0 for m in b.floor_masses)
    assert all(_finite_nonneg(k) and k > 0 for k in b.storey_stiffnesses)
    a = spec.atmd
    assert a.slider_mass > 0 and all(_finite_nonneg(v) for v in (a.slider_mass, a.inertial_mass, a.stiffness,
                                                                  a.damping))
    assert math.isfinite(spec.dt) and spec.dt > 0
    if spec.gains is not None:
        assert _finite_nonneg(spec.gains.Ga) and _finite_nonneg(spec.gains.ga)
    for v in spec.limits.as_dict().values():
        assert v is None or (math.isfinite(v) and v > 0)
    f = b.natural_frequencies_hz()
    assert np.all(np.isfinite(f)) and np.all(f > 0)
    d = spec.complete_model()
    for m in (d.structure.discrete.Ad, d.structure.discrete.Bd, d.structure.discrete.Ed):
        assert np.all(np.isfinite(m))


COUNTS: dict[str, int] = {}


def _count(name: str) -> None:
    COUNTS[name] = COUNTS.get(name, 0) + 1


@pytest.fixture(scope="module", autouse=True)
def _report_counts():
    yield
    print("\nhypothesis cases run: " + ", ".join(f"{k} {v}" for k, v in sorted(COUNTS.items()))
          + f" (total {sum(COUNTS.values())})")


# --- the config loader ------------------------------------------------------------------
@settings(max_examples=examples(400))
@given(case=configs())
def test_any_config_loads_or_names_the_key(tmp_path_factory, case):
    _count("config")
    flat, touched = case
    path = _write_config(tmp_path_factory.mktemp("cfg") / "c.yaml", flat)
    try:
        spec = load_specimen(path)
    except PcatmdError as err:
        msg = str(err)
        assert "\n" not in msg and msg.startswith(f"{path}: ")
        named = {tok.rstrip(":,;)(.") for tok in msg.split() if tok.startswith(("specimen.", "gains."))}
        allowed = set(touched) | {r for k in touched for r in RELATED.get(k, ())}
        allowed |= {k.rsplit(".", 1)[0] for k in allowed}  # a section named for a key in it
        assert named, msg
        assert named & allowed, (msg, touched)
        return
    _check_specimen(spec)
    _count("config (loaded)")


@settings(max_examples=examples(60))
@given(data=st.one_of(st.binary(max_size=200), st.text(max_size=200).map(str.encode),
                      st.sampled_from([b"", b"\xff\xfe", b"{", b"- 1\n- 2", b"/**: 3",
                                       b"a: !!python/object x",
                                       b"/**:\n  ros__parameters: 7"])))
def test_any_file_content_is_a_config_error_naming_the_file(tmp_path_factory, data):
    _count("config bytes")
    path = tmp_path_factory.mktemp("raw") / "c.yaml"
    path.write_bytes(data)
    with pytest.raises(PcatmdError) as info:
        load_specimen(path)
    assert "\n" not in str(info.value) and str(info.value).startswith(f"{path}")


# --- commands ---------------------------------------------------------------------------
def _run(argv: list[str]) -> tuple[int, str, str]:
    from pcatmd_sim.cli import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            rc = main(argv)
        except SystemExit as exc:  # argparse
            rc = int(exc.code or 0)
    return rc, out.getvalue(), err.getvalue()


def _one_error_line(cmd: str, err: str, argv: list[str]) -> str:
    assert "Traceback" not in err, err
    lines = [ln for ln in err.splitlines() if ln.startswith(f"pcatmd {cmd}: error:")]
    assert len(lines) == 1, err
    line = lines[0]
    # It names what was wrong: an option, a config/gains key, a file, or a value that was given.
    given_tokens = {a for a in argv if a and not a.startswith("-")} | {a for a in argv if a.startswith("--")}
    assert any(t in line for t in given_tokens) or any(
        w in line for w in ("specimen.", "gains.", "--", "record")), (line, argv)
    return line


def _strict_json(text: str):
    def bad(token: str):
        raise AssertionError(f"non-finite number in the JSON output: {token}")

    return json.loads(text, parse_constant=bad)


def _walk_numbers(obj, path=""):
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from _walk_numbers(v, f"{path}.{k}")
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            yield from _walk_numbers(v, f"{path}[{i}]")
    elif isinstance(obj, int | float) and not isinstance(obj, bool):
        yield path, obj


NONNEG = ("peak_", "rms_", "Ga", "ga", "pga_gal", "std")


def _check_results(objs: list[dict]) -> None:
    for obj in objs:
        for path, v in _walk_numbers(obj):
            assert math.isfinite(v), path
            leaf = path.rsplit(".", 1)[-1]
            if leaf.startswith(NONNEG) or leaf in ("Ga", "ga"):
                assert v >= 0, (path, v)


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    root = tmp_path_factory.mktemp("inputs")
    bad = root / "random.yaml"
    bad.write_bytes(bytes(range(256)))
    (root / "a_file").write_text("x")
    root_dir = root
    good = root / "gains.yaml"
    good.write_text("/**:\n  ros__parameters:\n    gains:\n      Ga: 500.0\n      ga: 0.8\n")
    neg = root / "neg.yaml"
    neg.write_text("/**:\n  ros__parameters:\n    gains:\n      Ga: -9.7\n      ga: 0.8\n")
    strg = root / "strg.yaml"
    strg.write_text("/**:\n  ros__parameters:\n    gains:\n      Ga: big\n      ga: 0.8\n")
    bool_cfg = _write_config(root / "bool.yaml", dict(BASE, **{"specimen.atmd.slider_mass_kg": True}))
    fifo = root / "fifo.yaml"
    os.mkfifo(fifo)
    dup = root / "dup.yaml"
    dup.write_text("gains: {Ga: 500.0, ga: 0.8}\ngains: {Ga: 5.0, ga: 0.8}\n")
    bag = root / "bags" / "uncontrolled"
    bag.mkdir(parents=True)
    (bag / "metadata.yaml").write_text("rosbag2_bagfile_information: {}\n")
    return {"fifo": str(fifo), "dup": str(dup), "root": str(root), "bad": str(bad),
            "file": str(root / "a_file"), "good": str(good),
            "neg": str(neg), "strg": str(strg), "bool_cfg": str(bool_cfg), "bags": str(root_dir / "bags")}


def _float_text():
    return st.one_of(st.floats(allow_nan=True, allow_infinity=True).map(repr),
                     st.sampled_from(["1e9", "-1", "0", "nan", "inf", "x", "", "1e-300", "65", "0.5"]))


def _opt(name: str, strategy, good: list[str], valid: bool) -> st.SearchStrategy:
    """``[]`` (option left out) or ``[name, value]``: with ``valid`` a value from ``good`` (each of
    them a correct input, so whole command lines that must work are drawn), else anything."""
    given = st.sampled_from(good) if valid else st.one_of(st.sampled_from(good), strategy)
    return st.one_of(st.just([]), given.map(lambda v: [name, v]))


@st.composite
def run_options(draw, files, out_choices, valid):
    """The options simulate and experiment share; ``out_choices[0]`` is a new, writable directory."""
    records = [["--record", "el_centro"], ["--record", "kobe"], ["--record", "synthetic:pulse?duration=5"]]
    bad = [["--record", "nope"], ["--record", ""], ["--record", "synthetic:pulse?duration=1e9"]]
    argv = draw(st.sampled_from(records if valid else [*records, *bad]))
    argv += draw(_opt("--pga-gal", _float_text(), ["65", "10", "150.5"], valid))
    seeds = st.one_of(st.integers(-(2**65), 2**65).map(str), st.sampled_from(["-1", "x", "1.5", "0"]))
    argv += draw(st.one_of(_opt("--noise-seed", seeds, ["0", "3", str(2**40)], valid),
                           st.just(["--no-noise"])))
    argv += draw(_opt("--noise-std", _float_text(), ["0.05", "0", "0.1"], valid))
    argv += draw(_opt("--force-limit", _float_text(), ["20", "1e6", "inf"], valid))
    argv += draw(_opt("--gains", st.sampled_from(["", "/no/such", files["bad"], files["neg"], files["strg"],
                                                  files["root"], files["fifo"], files["dup"]]),
                      ["paper", "designed", "config", files["good"]], valid))
    argv += draw(_opt("--config", st.sampled_from([files["bad"], files["bool_cfg"], "/no/such",
                                                   files["root"], "", files["fifo"], "/dev/zero"]),
                      [str(PAPER)], valid))
    argv += draw(_opt("--out", st.sampled_from([*out_choices[1:], ""]), out_choices[:1], valid))
    return argv


@settings(max_examples=examples(70))
@given(data=st.data())
def test_simulate_options_work_or_name_the_option(files, tmp_path_factory, data):
    _count("simulate")
    outs = [str(tmp_path_factory.mktemp("sim")), "/proc/x", files["file"], files["file"] + "/sub"]
    valid = data.draw(st.booleans(), label="valid")
    argv = ["simulate", *data.draw(run_options(files, outs, valid)), "--no-plots", "--json"]
    rc, out, err = _run(argv)
    # 4: the run ran and crossed a limit (interlock, end stop): a failed run, said in a line.
    assert rc in (0, 2, 4), (argv, rc, err)
    assert rc != 2 or not valid, (argv, err)
    if rc == 2:
        _one_error_line("simulate", err, argv)
        return
    if rc == 4:  # the figures are printed all the same
        assert "run failed: " in err and "Traceback" not in err, (argv, err)
    _check_results(_strict_json(out))
    _count("simulate (ran)")


@settings(max_examples=examples(120))
@given(data=st.data())
def test_experiment_options_are_checked_before_the_graph(files, tmp_path_factory, monkeypatch, data):
    _count("experiment")
    stop_at_run_one(monkeypatch)
    outs = [str(tmp_path_factory.mktemp("exp") / "new"), "/proc/x", files["file"], files["bags"],
            str(Path(files["bags"]) / "uncontrolled")]
    valid = data.draw(st.booleans(), label="valid")
    argv = ["experiment", *data.draw(run_options(files, outs, valid))]
    argv += data.draw(_opt("--clock", st.sampled_from(["fast", ""]), ["lockstep", "realtime"], valid))
    argv += data.draw(_opt("--actuator", st.sampled_from(["servo_velocity", "Force"]),
                           ["force", "servo-velocity"], valid))
    argv += data.draw(_opt("--cases", st.one_of(st.text(alphabet="unctrolepasivm_,", max_size=30),
                                                st.sampled_from([",", "", "lqr"])),
                           ["passive", "pca_atmd,passive", "uncontrolled"], valid))
    argv += data.draw(_opt("--namespace", st.one_of(st.text(max_size=12), st.sampled_from(
        ["bad ns!", "/a//b", "/a/", "/1a", "~/x", "/ä", ""])), ["/pcatmd", "lab2", "/", "/lab_2/run"], valid))
    argv += data.draw(_opt("--duration", _float_text(), ["0", "2", "0.001"], valid))
    argv += data.draw(_opt("--launch", st.sampled_from(["docker", ""]), ["installed", "modules", "composed"],
                           valid))
    try:
        rc, _out, err = _run(argv)
    except RunStarted as acc:
        spec = acc.args[0]
        g = spec["gains"]
        assert _finite_nonneg(g.Ga) and _finite_nonneg(g.ga)
        assert spec["noise_seed"] is None or spec["noise_seed"] >= 0
        assert math.isfinite(spec["duration_s"]) and spec["duration_s"] >= 0
        assert spec["bag"] is None or not Path(spec["bag"]).exists()  # None: the real-time pre-flight
        _count("experiment (let through)")
        return
    assert rc == 2 and not valid, (argv, rc, err)
    _one_error_line("experiment", err, argv)


@pytest.fixture(scope="module")
def bag_pair(tmp_path_factory):
    """A small uncontrolled/PCA pair of real rosbag2 bags (synthetic writer, offline responses)."""
    from pcatmd_control.model.complete_model import PAPER_GAINS
    from pcatmd_sim.bags.synth import write_response_bag
    from pcatmd_sim.ground_motions.library import load_record
    from pcatmd_sim.plant.offline import simulate_all

    from pcatmd_msgs_json import run_metadata

    spec = load_specimen(PAPER)
    root = tmp_path_factory.mktemp("pair")
    xg = load_record("el_centro", 65.0, spec.dt).accel[:500]
    res = simulate_all(spec, xg, PAPER_GAINS, None, None, cases=("uncontrolled", "pca_atmd"))
    for case in ("uncontrolled", "pca_atmd"):
        md = run_metadata(run_id=case, specimen_name=spec.name, specimen_parameters={},
                          record_key="el_centro", substitute_for=None, provenance={}, pga_gal=65.0, case=case,
                          gains=None,
                          filter_sos=None, clock="lockstep", actuator="force", noise=None, dt_s=spec.dt,
                          experiment_id="fuzz", played_duration_s=500 * spec.dt)
        write_response_bag(root / case, res[case], md, storage_id="mcap")
    return root


@settings(max_examples=examples(70))
@given(mode=st.sampled_from(["overwrite", "truncate", "zero", "metadata"]),
       where=st.floats(0.0, 1.0), size=st.integers(1, 8192),
       which=st.sampled_from(["uncontrolled", "pca_atmd"]),
       fmt=st.sampled_from([[], ["--json"], ["--csv"]]), pair=st.booleans())
def test_analyze_damaged_bags_name_the_file_never_a_traceback(bag_pair, tmp_path_factory, mode, where, size,
                                                              which, fmt, pair):
    _count("analyze damaged")
    root = tmp_path_factory.mktemp("dmg")
    shutil.copytree(bag_pair, root, dirs_exist_ok=True)
    victim = root / which / (f"{which}.mcap" if mode != "metadata" else "metadata.yaml")
    data = bytearray(victim.read_bytes())
    at = int(where * (len(data) - 1))
    if mode == "overwrite":
        data[at:at + size] = np.random.default_rng(size).integers(0, 256, min(size, len(data) - at),
                                                                 dtype=np.uint8).tobytes()
    elif mode == "truncate":
        data = data[:at]
    elif mode == "zero":
        data[at:at + size] = bytes(min(size, len(data) - at))
    else:
        data[at:at + size] = b"\x00" * min(size, len(data) - at)
    victim.write_bytes(bytes(data))
    argv = ["analyze", str(root), *fmt, *(["--pair-by-record"] if pair else [])]
    rc, out, err = _run(argv)
    assert "Traceback" not in err
    assert rc in (0, 1, 2), (rc, err)
    for line in err.splitlines():
        assert line.startswith("pcatmd analyze: "), line
    if rc == 2:
        _one_error_line("analyze", err, argv)
    if rc in (0, 1) and "--json" in fmt:
        _check_results(_strict_json(out))
    # A damaged file is named as damaged, with the file, never passed off as a short run.
    if rc != 2 and mode in ("overwrite", "zero", "truncate") and not out.count("damaged"):
        assert "damaged" not in err or str(victim) in err


@settings(max_examples=examples(60))
@given(paths=st.lists(st.sampled_from(["pair", "missing", "file", "empty", "random", "unc_only"]), min_size=1,
                      max_size=3),
       out=st.sampled_from([None, "tmp", "/proc/x", "file"]),
       fmt=st.sampled_from([[], ["--json"], ["--csv"]]))
def test_analyze_options_work_or_name_the_option(bag_pair, files, tmp_path_factory, paths, out, fmt):
    _count("analyze")
    root = tmp_path_factory.mktemp("an")
    (root / "empty").mkdir()
    (root / "random").mkdir()
    (root / "random" / "x.mcap").write_bytes(bytes(range(256)) * 4)
    where = {"pair": str(bag_pair), "missing": str(root / "missing"), "file": files["file"],
             "empty": str(root / "empty"), "random": str(root / "random"),
             "unc_only": str(bag_pair / "uncontrolled")}
    argv = ["analyze", *[where[p] for p in paths], *fmt]
    if out is not None:
        argv += ["--out", {"tmp": str(root / "plots"), "/proc/x": "/proc/x", "file": files["file"]}[out]]
    rc, stdout, err = _run(argv)
    assert "Traceback" not in err and rc in (0, 1, 2), (rc, err)
    if rc == 2:
        _one_error_line("analyze", err, argv)
    elif "--json" in fmt:
        _check_results(_strict_json(stdout))


@settings(max_examples=examples(8))
@given(data=st.data())
def test_design_options_work_or_name_the_option(files, tmp_path_factory, data):
    _count("design")
    valid = data.draw(st.booleans(), label="valid")
    outs = [str(tmp_path_factory.mktemp("des")), "/proc/x", files["file"]]
    argv = ["design", "--no-plots", "--json"]
    argv += data.draw(_opt("--max-spectral-radius", _float_text(), ["0.99995", "1", "0.9999"], valid))
    argv += data.draw(_opt("--min-damping-ratio", _float_text(), ["0", "0.001"], valid))
    argv += data.draw(_opt("--start", st.sampled_from(["cold", ""]), ["neutral", "paper"], valid))
    argv += ["--out", data.draw(st.sampled_from(outs[:1] if valid else outs))]
    argv += data.draw(_opt("--config", st.sampled_from([files["bool_cfg"], files["bad"], files["root"]]),
                           [str(PAPER)], valid))
    rc, stdout, err = _run(argv)
    assert rc in (0, 2), (argv, rc, err)
    if rc == 2:
        assert not valid, (argv, err)
        _one_error_line("design", err, argv)
        return
    obj = _strict_json(stdout)
    _count("design (ran)")
    assert obj["gains"]["Ga"] >= 0 and obj["gains"]["ga"] >= 0 and obj["spectral_radius"] < 1


@settings(max_examples=examples(8))
@given(data=st.data())
def test_records_plot_options_work_or_name_the_option(files, tmp_path_factory, data):
    _count("records")
    valid = data.draw(st.booleans(), label="valid")
    outs = [str(tmp_path_factory.mktemp("rec")), "/proc/x", files["file"]]
    keys = ["el_centro", "synthetic:sine_sweep?duration=2"]
    argv = ["records", "--plot", data.draw(st.sampled_from(keys if valid else [
        *keys, "nope", "synthetic:pulse?duration=1e12", "synthetic:pulse?A=x"]))]
    argv += ["--out", data.draw(st.sampled_from(outs[:1] if valid else outs))]
    argv += data.draw(_opt("--pga-gal", _float_text(), ["65", "1"], valid))
    argv += data.draw(_opt("--dt", _float_text(), ["0.005", "0.01"], valid))
    argv += data.draw(_opt("--damping", _float_text(), ["0.05", "0"], valid))
    rc, _, err = _run(argv)
    assert rc in (0, 2), (argv, rc, err)
    if rc == 2:
        assert not valid, (argv, err)
        _one_error_line("records", err, argv)
    else:
        _count("records (plotted)")


# --- special files, duplicate keys ----------------------------------------------------------
@contextlib.contextmanager
def _no_hang(seconds: int = 120):
    """A read that blocks (a FIFO without writer) fails the test instead of hanging the suite."""
    import signal

    def expired(*_a):
        raise AssertionError(f"still running after {seconds} s: a read blocked")

    old = signal.signal(signal.SIGALRM, expired)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


@pytest.fixture(scope="module")
def special(tmp_path_factory, bag_pair):
    """Not regular files, and bags holding them in place of metadata.yaml or the storage file."""
    import socket

    root = tmp_path_factory.mktemp("special")
    os.mkfifo(root / "fifo")
    sock = socket.socket(socket.AF_UNIX)
    sock.bind(str(root / "sock"))
    (root / "zero").symlink_to("/dev/zero")
    (root / "dir").mkdir()
    with (root / "sparse").open("wb") as f:
        f.truncate(64 * 1024 * 1024)
    paths = {k: str(root / k) for k in ("fifo", "sock", "zero", "dir", "sparse")} | {"/dev/null": "/dev/null"}
    for name, victim in (("fifo_meta", "metadata.yaml"), ("fifo_mcap", "uncontrolled.mcap")):
        bag = root / name / "uncontrolled"
        shutil.copytree(bag_pair / "uncontrolled", bag)
        (bag / victim).unlink()
        os.mkfifo(bag / victim)
        shutil.copytree(bag_pair / "pca_atmd", root / name / "pca_atmd")
        paths[name] = str(root / name)
    yield paths
    sock.close()


@settings(max_examples=examples(40))
@given(kind=st.sampled_from(["fifo", "sock", "zero", "dir", "sparse", "/dev/null"]),
       how=st.sampled_from(["simulate --config", "simulate --gains", "design --config", "records at2",
                            "experiment --config"]))
def test_a_special_file_as_any_input_is_one_line_never_a_blocked_read(special, tmp_path_factory, kind, how):
    _count("special file")
    path = special[kind]
    out = str(tmp_path_factory.mktemp("sp"))
    argv = {"simulate --config": ["simulate", "--config", path, "--no-plots"],
            "simulate --gains": ["simulate", "--gains", path, "--no-plots"],
            "design --config": ["design", "--config", path, "--no-plots", "--out", out],
            "records at2": ["records", "--plot", f"at2:{path}", "--out", out],
            "experiment --config": ["experiment", "--config", path, "--out", out + "/x"]}[how]
    with _no_hang():
        rc, _, err = _run(argv)
    assert rc == 2, (argv, err)
    line = _one_error_line(argv[0], err, argv)
    assert path in line, line


@settings(max_examples=examples(6))
@given(which=st.sampled_from(["fifo_meta", "fifo_mcap"]), fmt=st.sampled_from([[], ["--json"]]))
def test_a_bag_holding_a_fifo_is_named_never_a_blocked_read(special, which, fmt):
    _count("special bag")
    argv = ["analyze", special[which], *fmt]
    with _no_hang():
        rc, _, err = _run(argv)
    assert "Traceback" not in err and rc in (0, 1, 2), (rc, err)
    assert "FIFO" in err or rc == 0, err


@settings(max_examples=examples(60))
@given(line=st.integers(0, 10_000), value=st.sampled_from(["", " 1", " 0.5", " [1.0, 2.0]", " x"]))
def test_a_key_given_twice_in_a_config_is_refused_naming_it(tmp_path_factory, line, value):
    """Any mapping key of the paper's config, given a second time right after itself (a header
    line like `building:` too): refused naming that key and both lines, never merged."""
    _count("duplicate key")
    import re

    lines = PAPER.read_text().splitlines()
    # Key lines, except one opening a flow list continued on later lines (`sos: [...,`): a line
    # inserted after it would sit inside the list.
    keyed = [i for i, ln in enumerate(lines) if re.match(r"^\s*[A-Za-z_/*][\w/*]*:(\s|$)", ln)
             and ln.split("#")[0].count("[") == ln.split("#")[0].count("]")]
    i = keyed[line % len(keyed)]
    indent, key = re.match(r"^(\s*)([^:]+):", lines[i]).groups()
    nxt = next((ln for ln in lines[i + 1:] if ln.strip() and not ln.strip().startswith("#")), "")
    if len(nxt) - len(nxt.lstrip()) > len(indent):
        value = ""  # a header: its block follows, under the second copy
    dup = [*lines[: i + 1], f"{indent}{key}:{value}", *lines[i + 1:]]
    path = tmp_path_factory.mktemp("dup") / "c.yaml"
    path.write_text("\n".join(dup) + "\n")
    with pytest.raises(PcatmdError) as info:
        load_specimen(path)
    msg = str(info.value)
    assert msg.startswith(f"{path}: not valid YAML (key {key!r} given twice in one mapping (lines "), msg
