"""The three packages are registered in the ament index and their executables sit where
ros2run looks for them (<prefix>/lib/<pkg>/<exe>, prefix from get_package_prefix)."""

from __future__ import annotations

import os
import stat
from pathlib import Path

import pytest
from ament_index_python.packages import get_package_prefix, get_package_share_directory

EXECUTABLES = {
    "pcatmd_msgs_json": [],
    "pcatmd_control": ["filter_node", "phase_controller_node", "velocity_predictor_node", "atmd_node_set"],
    "pcatmd_sim": ["plant_node", "bag_recorder_node"],
}


@pytest.mark.parametrize("package", sorted(EXECUTABLES))
def test_package_is_registered_in_the_ament_index(package: str) -> None:
    prefix = Path(get_package_prefix(package))
    marker = prefix / "share" / "ament_index" / "resource_index" / "packages" / package
    assert marker.is_file()
    assert (Path(get_package_share_directory(package)) / "package.xml").is_file()


@pytest.mark.parametrize(
    ("package", "exe"), [(p, e) for p, exes in EXECUTABLES.items() for e in exes]
)
def test_executable_is_where_ros2_run_finds_it(package: str, exe: str) -> None:
    path = Path(get_package_prefix(package)) / "lib" / package / exe
    assert path.is_file(), f"ros2 run {package} {exe} would not find {path}"
    assert path.stat().st_mode & stat.S_IXUSR, f"{path} is not executable"
    assert path.read_text().startswith("#!/usr/bin/env python3")


def test_package_xml_is_format_3_with_ament_python(repo_root: Path) -> None:
    for package in EXECUTABLES:
        text = (repo_root / package / "package.xml").read_text()
        assert '<package format="3">' in text
        assert "<build_type>ament_python</build_type>" in text
        assert f"<name>{package}</name>" in text


def test_loopback_only_dds_is_set_for_this_run() -> None:
    assert os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
