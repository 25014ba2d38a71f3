"""The shared file reader and YAML loader (pcatmd_control.config.input_files): every file a command reads
is read only if it is a regular file and only up to a size cap, and a YAML mapping that gives one
key twice is refused at its lines, for configs, gains files and bag metadata alike."""

from __future__ import annotations

import os
import socket
import textwrap
from pathlib import Path

import pytest
from conftest import run_pcatmd
from helpers.paths import REPO
from pcatmd_control.config.input_files import TEXT_CAP_BYTES, load_yaml, read_capped_bytes, read_text
from pcatmd_control.config.specimen import load_gains, load_specimen
from pcatmd_control.errors import ConfigError

PAPER = REPO / "config" / "paper_specimen.yaml"


@pytest.fixture
def special_files(tmp_path):
    """Paths that are not regular files: a FIFO with no writer, a directory, a socket, two
    devices and a symlink to one."""
    fifo = tmp_path / "fifo.yaml"
    os.mkfifo(fifo)
    sock_path = tmp_path / "sock.yaml"
    sock = socket.socket(socket.AF_UNIX)
    sock.bind(str(sock_path))
    link = tmp_path / "zero.yaml"
    link.symlink_to("/dev/zero")
    (tmp_path / "dir.yaml").mkdir()
    yield {"fifo": fifo, "socket": sock_path, "link to /dev/zero": link, "/dev/zero": Path("/dev/zero"),
           "/dev/null": Path("/dev/null"), "directory": tmp_path / "dir.yaml"}
    sock.close()


def test_special_files_are_refused_without_reading_them(special_files):
    # A FIFO with no writer would block a plain read forever, /dev/zero would fill memory.
    words = {"fifo": "FIFO", "socket": "socket", "link to /dev/zero": "device", "/dev/zero": "device",
             "/dev/null": "device", "directory": "directory"}
    for kind, path in special_files.items():
        with pytest.raises(ConfigError) as info:
            read_text(path, "config file")
        msg = str(info.value)
        assert msg.startswith(f"{path}: is ") and words[kind] in msg and "\n" not in msg, (kind, msg)


def test_a_file_over_the_cap_is_refused_before_it_is_read(tmp_path):
    big = tmp_path / "big.yaml"
    with big.open("wb") as f:  # sparse: no disk used
        f.truncate(TEXT_CAP_BYTES + 1)
    want = rf"{TEXT_CAP_BYTES + 1} bytes, larger than the {TEXT_CAP_BYTES} bytes"
    with pytest.raises(ConfigError, match=want):
        read_text(big, "config file")
    small = tmp_path / "small"
    small.write_bytes(b"x" * 10)
    assert read_capped_bytes(small, "file", cap=10) == b"x" * 10
    with pytest.raises(ConfigError, match="larger than the 9 bytes"):
        read_capped_bytes(small, "file", cap=9)


def test_every_command_refuses_a_special_config_or_gains_file_in_one_line(special_files):
    for path in (special_files["/dev/zero"], special_files["fifo"], special_files["link to /dev/zero"]):
        for argv in (["simulate", "--config", str(path)], ["simulate", "--gains", str(path)],
                     ["design", "--config", str(path), "--no-plots", "--json"],
                     ["records", "--plot", f"at2:{path}"]):
            rc, _, err = run_pcatmd(*argv)
            lines = [ln for ln in err.splitlines() if ln.strip()]
            assert rc == 2 and len(lines) == 1 and str(path) in lines[0], (argv, err)


def test_a_key_given_twice_is_refused_at_both_lines():
    with pytest.raises(Exception) as info:
        load_yaml("a:\n  floor: 3\n  floor: 1\n")
    assert "key 'floor' given twice in one mapping (lines 2 and 3)" in str(info.value)
    # Merge keys stay allowed, and a merged key may be overridden: that is not a duplicate.
    assert load_yaml("base: &b {x: 1, y: 2}\nother:\n  <<: *b\n  y: 3\n")["other"] == {"x": 1, "y": 3}
    # Numbers as ROS 2 reads them.
    assert load_yaml("a: 3e-4\nb: 1e5\nc: '1e5'\n") == {"a": 3e-4, "b": 1e5, "c": "1e5"}


def _paper_with(tmp_path: Path, old: str, new: str, name: str) -> Path:
    text = PAPER.read_text()
    assert old in text
    path = tmp_path / name
    path.write_text(text.replace(old, new, 1))
    return path


def test_duplicate_atmd_floor_or_building_block_in_a_config_is_refused(tmp_path):
    # A second floor: used to win silently (floor 1 ran; the design then blamed the damping).
    floor = _paper_with(tmp_path, "        floor: 3\n", "        floor: 3\n        floor: 1\n", "floor.yaml")
    with pytest.raises(ConfigError) as info:
        load_specimen(floor)
    assert str(info.value).startswith(f"{floor}: not valid YAML (key 'floor' given twice in one mapping")
    block = _paper_with(tmp_path, "      atmd:\n", textwrap.indent(
        "building:\n  floor_masses_kg: [1.0, 1.0, 1.0]\n  storey_stiffness_n_per_m: [1.0, 1.0, 1.0]\n",
        "      ") + "      atmd:\n", "building.yaml")
    with pytest.raises(ConfigError, match="key 'building' given twice"):
        load_specimen(block)
    rc, _, err = run_pcatmd("simulate", "--config", str(floor))
    assert rc == 2 and "key 'floor' given twice" in err and len(err.strip().splitlines()) == 1


def test_a_gains_file_may_be_bare_or_a_parameter_file(tmp_path):
    forms = {"ros": "/**:\n  ros__parameters:\n    gains:\n      Ga: 500.0\n      ga: 0.8\n",
             "bare block": "gains: {Ga: 500.0, ga: 0.8}\n",
             "bare pair": "Ga: 500.0\nga: 0.8\n"}
    for name, text in forms.items():
        path = tmp_path / f"{name.replace(' ', '_')}.yaml"
        path.write_text(text)
        g = load_gains(path)
        assert (g.Ga, g.ga) == (500.0, 0.8), name
    dup = tmp_path / "dup.yaml"
    dup.write_text("gains: {Ga: 500.0, ga: 0.8, Ga: 5.0}\n")
    with pytest.raises(ConfigError, match="key 'Ga' given twice"):
        load_gains(dup)
    none = tmp_path / "none.yaml"
    none.write_text("gain: {Ga: 500.0, ga: 0.8}\n")
    with pytest.raises(ConfigError, match=r"gains\.Ga: missing key"):
        load_gains(none)


def test_a_yaml_alias_bomb_is_refused_not_expanded(tmp_path):
    text = "/**:\n  ros__parameters:\n    a: &a {x: 1, y: 1}\n"
    prev = "a"
    for i in range(1, 30):  # 2**30 leaves once flattened, from 1 kB of YAML
        text += f"    b{i}: &b{i} {{p: *{prev}, q: *{prev}}}\n"
        prev = f"b{i}"
    bomb = tmp_path / "bomb.yaml"
    bomb.write_text(text)
    with pytest.raises(ConfigError, match=r"bomb\.yaml: more than 100000 parameters"):
        load_specimen(bomb)


def test_a_bag_whose_metadata_yaml_is_a_device_is_named(tmp_path):
    from pcatmd_sim.bags.reader import BagError, load_bag

    bag = tmp_path / "bag"
    bag.mkdir()
    (bag / "metadata.yaml").symlink_to("/dev/zero")
    (bag / "bag.mcap").write_bytes(b"")
    with pytest.raises(BagError, match=r"metadata\.yaml: is a device, expected a bag metadata file"):
        load_bag(bag)
