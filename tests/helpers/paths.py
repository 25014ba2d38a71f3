"""Paths of this checkout, and the environment a test's child process needs to import its
packages from the sources (not from an installed copy)."""

from __future__ import annotations

import os
from pathlib import Path

#: The repository root (tests/helpers/paths.py is two folders below it).
REPO = Path(__file__).resolve().parents[2]
CONFIG = REPO / "config"
#: The three ROS packages' source folders, first on a child's PYTHONPATH.
SOURCE_DIRS = tuple(REPO / sub for sub in ("pcatmd_msgs_json", "pcatmd_control", "pcatmd_sim"))


def sources_first_on_pythonpath(env: dict[str, str] | None = None) -> dict[str, str]:
    """``env`` (default: ``os.environ``, changed in place) with this checkout's package sources
    at the front of PYTHONPATH, each once."""
    env = os.environ if env is None else env
    have = [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p]
    env["PYTHONPATH"] = os.pathsep.join([*(str(d) for d in SOURCE_DIRS if str(d) not in have), *have])
    return env

#: The configs tests run most: the paper's 3-storey specimen and the Sadek 10-storey building
#: with one, two and three ATMDs.
PAPER = CONFIG / "paper_specimen.yaml"
TALL1 = CONFIG / "sadek_10storey.yaml"
TALL2 = CONFIG / "sadek_10storey_2atmd.yaml"
TALL3 = CONFIG / "sadek_10storey_3atmd.yaml"
#: The 3-ATMD building with the devices before the building-scale ones and no hardware limits: for
#: the tests that hold a ROS run equal to the linear offline simulator (a motor at its limit
#: saturates in the ROS plant) and the numerics pins.
TALL3_NO_LIMITS = REPO / "tests" / "helpers" / "configs" / "sadek_10storey_3atmd_table2_device.yaml"
