"""`pcatmd bag repair` (issue 8, point 8): a bag whose writer was SIGKILLed mid-run opens in no
third-party reader (rosbags' AnyReader: no metadata.yaml; the ``mcap`` reader: no footer, a cut
record); `pcatmd analyze` reads it anyway, and the repaired bag opens in both readers with every
recovered message, byte for byte."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from helpers.paths import REPO, sources_first_on_pythonpath
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from pcatmd_sim.bags.reader import load_bag
from pcatmd_sim.bags.repair import DAMAGED_SUFFIX, REPAIRED_KEY
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

N, KILL_AT = 400, 300

#: A writer process that is SIGKILLed after KILL_AT of N samples (durable up to its last flush),
#: optionally after a partial record went to disk (a kill in the middle of a write).
KILLED_WRITER = r"""
import os, signal, sys
from pcatmd_control.model.complete_model import PAPER_GAINS
from pcatmd_control.config.specimen import default_config_path, load_specimen
from pcatmd_msgs_json import run_metadata
from pcatmd_sim.bags.synth import write_response_bag
from pcatmd_sim.ground_motions import load_record
from pcatmd_sim.plant.offline import simulate

out, case, storage, cut = sys.argv[1], sys.argv[2], sys.argv[3], sys.argv[4] == "cut"
spec = load_specimen(default_config_path())
xg = load_record("el_centro", pga_gal=65, dt=spec.dt).accel[:N_SAMPLES]
md = run_metadata(run_id=f"repair-{case}", specimen_name="paper", specimen_parameters={},
                  record_key="el_centro", substitute_for=None, provenance=None, pga_gal=65.0, case=case,
                  gains=None if case == "uncontrolled" else {"Ga": PAPER_GAINS.Ga, "ga": PAPER_GAINS.ga},
                  filter_sos=None, clock="lockstep", actuator="force", noise=None, dt_s=spec.dt)
resp = simulate(spec, xg, case, PAPER_GAINS)
if case == "uncontrolled":
    write_response_bag(out, resp, md, storage_id=storage)
    sys.exit(0)
write_response_bag(out, resp, md, storage_id=storage, stop_after=KILL_AT)
if cut:  # half a record after the last flushed chunk: the writer died while writing it
    (f,) = [p for p in os.listdir(out) if p.endswith(".mcap")]
    with open(os.path.join(out, f), "ab") as fh:
        fh.write(bytes([0x06]) + (5000).to_bytes(8, "little") + b"\x00" * 100)
os.kill(os.getpid(), signal.SIGKILL)
""".replace("N_SAMPLES", str(N)).replace("KILL_AT", str(KILL_AT))


def _env() -> dict[str, str]:
    env = dict(os.environ)
    sources_first_on_pythonpath(env)
    return env


def _killed_bag(root: Path, name: str, storage: str = "mcap", cut: bool = False) -> Path:
    out = root / name
    p = subprocess.run([sys.executable, "-c", KILLED_WRITER, str(out), "pca_atmd", storage,
                        "cut" if cut else "clean"], env=_env(), capture_output=True, text=True, timeout=120)
    assert p.returncode == -9, p.stderr[-2000:]
    assert not (out / "metadata.yaml").exists()
    return out


def _pcatmd(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "pcatmd_sim.cli", *args], cwd=REPO, env=_env(),
                          capture_output=True, text=True, timeout=120)


@pytest.fixture(scope="module")
def bags(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("repair")
    p = subprocess.run([sys.executable, "-c", KILLED_WRITER, str(root / "uncontrolled"), "uncontrolled",
                        "mcap", "clean"], env=_env(), capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr[-2000:]
    _killed_bag(root, "pca_atmd", cut=True)
    return root


def _anyreader_messages(bag: Path) -> dict[str, list[bytes]]:
    out: dict[str, list[bytes]] = {}
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        for conn, _t, raw in reader.messages():
            out.setdefault(conn.topic, []).append(bytes(raw))
    return out


def _mcap_decoded(bag: Path) -> dict[str, int]:
    (f,) = bag.glob("*.mcap")
    counts: dict[str, int] = {}
    with f.open("rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        for _s, channel, _m, _msg in reader.iter_decoded_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
    return counts


def test_a_killed_writers_bag_opens_in_no_third_party_reader_but_analyze_reads_it(bags):
    bag = bags / "pca_atmd"
    with pytest.raises(FileNotFoundError, match="metadata"):
        _anyreader_messages(bag)
    with pytest.raises(Exception) as mcap_err:
        _mcap_decoded(bag)
    assert type(mcap_err.value).__name__ in ("RecordLengthLimitExceeded", "EndOfFile")
    p = _pcatmd("analyze", str(bags), "--json")
    assert p.returncode == 0, p.stderr
    assert "not closed cleanly" in p.stdout or "not closed cleanly" in p.stderr


def test_repair_writes_a_bag_both_readers_open_with_every_recovered_message(bags, tmp_path):
    bag = bags / "pca_atmd"
    recovered = load_bag(bag)
    # Repair a copy to --out first (the original stays as it is), then in place.
    p = _pcatmd("bag", "repair", str(bag), "--out", str(tmp_path / "copy"))
    assert p.returncode == 0, p.stderr
    assert not (bag / "metadata.yaml").exists()
    p = _pcatmd("bag", "repair", str(bag))
    assert p.returncode == 0, p.stderr
    lines = p.stdout.strip().splitlines()
    assert len(lines) == 1 and "repaired" in lines[0] and DAMAGED_SUFFIX in lines[0]
    for repaired in (bag, tmp_path / "copy"):
        assert (repaired / "metadata.yaml").is_file()
        got = _anyreader_messages(repaired)
        want = {t: len(x) for t, x in recovered.topics.items() if len(x)}
        assert {t: len(m) for t, m in got.items() if m} == want
        for name, topic in recovered.topics.items():
            assert got.get(name, []) == topic.data, name  # the same CDR bytes, in the same order
        assert _mcap_decoded(repaired) == want
        finished = load_bag(repaired)
        assert finished.complete and REPAIRED_KEY in finished.custom_data
        assert "pcatmd.run_metadata" in finished.custom_data
    structure = next(t for t in recovered.topics if t.endswith("/structure/response"))
    assert KILL_AT - 100 <= len(recovered.topics[structure]) <= KILL_AT  # durable up to the last flush
    assert list(bag.glob("*" + DAMAGED_SUFFIX))  # the original is kept
    p = _pcatmd("analyze", str(bag), str(bags / "uncontrolled"), "--json")
    assert p.returncode == 0, p.stderr
    assert "bag repaired" in p.stdout


def test_repair_of_a_sqlite3_bag(tmp_path):
    bag = _killed_bag(tmp_path, "pca_atmd", storage="sqlite3")
    recovered = load_bag(bag)
    p = _pcatmd("bag", "repair", str(bag))
    assert p.returncode == 0, p.stderr
    got = _anyreader_messages(bag)
    for name, topic in recovered.topics.items():
        assert got.get(name, []) == topic.data, name


def test_repair_refuses_a_bag_that_was_closed_cleanly(bags):
    p = _pcatmd("bag", "repair", str(bags / "uncontrolled"))
    assert p.returncode == 2
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "nothing to repair" in lines[0] and "Traceback" not in p.stderr
    assert np.all([f.suffix != DAMAGED_SUFFIX for f in (bags / "uncontrolled").iterdir()])


def _closed_bag_of_many_chunks(path: Path, monkeypatch) -> Path:
    """A finished uncontrolled bag whose every message is its own chunk (so half a file is half
    the messages, as in a long real run)."""
    from pcatmd_control.config.specimen import default_config_path, load_specimen
    from pcatmd_control.model.complete_model import PAPER_GAINS
    from pcatmd_sim.bags import synth
    from pcatmd_sim.ground_motions import load_record
    from pcatmd_sim.plant.offline import simulate

    from pcatmd_msgs_json import run_metadata

    class EveryWrite(synth.BagWriter):
        def __init__(self, p, storage_id="mcap", flush_interval_s=1.0):
            super().__init__(p, storage_id, 0.0)

    monkeypatch.setattr(synth, "BagWriter", EveryWrite)
    spec = load_specimen(default_config_path())
    xg = load_record("el_centro", pga_gal=65, dt=spec.dt).accel[:200]
    md = run_metadata(run_id="trunc", specimen_name="paper", specimen_parameters={}, record_key="el_centro",
                      substitute_for=None, provenance=None, pga_gal=65.0, case="uncontrolled", gains=None,
                      filter_sos=None, clock="lockstep", actuator="force", noise=None, dt_s=spec.dt)
    synth.write_response_bag(path, simulate(spec, xg, "uncontrolled", PAPER_GAINS), md, storage_id="mcap")
    (f,) = path.glob("*.mcap")
    data = f.read_bytes()
    f.write_bytes(data[: len(data) // 2])
    return path


def test_a_truncated_storage_file_under_an_intact_metadata_yaml_is_repaired_and_named(tmp_path, monkeypatch):
    """The recorder closed the bag (metadata.yaml reads), then its .mcap lost its second half: not
    "closed cleanly; nothing to repair", and analyze names the storage file, not metadata.yaml."""
    from pcatmd_sim.bags.analysis import load_run

    bag = _closed_bag_of_many_chunks(tmp_path / "uncontrolled", monkeypatch)
    loaded = load_bag(bag)
    assert not loaded.complete and loaded.expected_counts and loaded.message_count > 0
    warnings = load_run(bag).warnings
    (store,) = bag.glob("*.mcap")
    assert any(w.startswith(f"the storage file {store} is damaged") for w in warnings), warnings
    assert not any("metadata.yaml does not read" in w for w in warnings), warnings
    p = _pcatmd("bag", "repair", str(bag))
    assert p.returncode == 0, p.stderr
    assert (bag / ("metadata.yaml" + DAMAGED_SUFFIX)).is_file()
    repaired = load_bag(bag)
    assert repaired.complete and repaired.message_count == loaded.message_count
