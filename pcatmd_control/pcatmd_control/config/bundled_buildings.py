"""Published shear-building models shipped with pcatmd, each with a provenance note.

``data/buildings/<name>/building.json`` holds the numbers in the source's units and in SI;
``provenance.json`` beside it says where they are printed, how they were converted and how they
were checked (computed natural frequencies). The ``config/<name>*.yaml`` files carry the same SI
numbers (a test holds them equal). Units: kg, N/m.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from importlib import resources
from typing import Any

from pcatmd_control.errors import ConfigError
from pcatmd_control.model.building import Damping, ShearBuilding

_DATA = "data/buildings"


@dataclass(frozen=True)
class BundledBuilding:
    """A shipped building: the model and the notes it came with."""

    name: str
    building: ShearBuilding
    data: dict[str, Any]
    provenance: dict[str, Any]


def _folder(name: str) -> Any:
    return resources.files("pcatmd_control").joinpath(_DATA).joinpath(name)


def bundled_building_names() -> list[str]:
    """Names of the shipped buildings (sorted)."""
    root = resources.files("pcatmd_control").joinpath(_DATA)
    return sorted(p.name for p in root.iterdir() if p.joinpath("building.json").is_file())


def load_bundled_building(name: str) -> BundledBuilding:
    """The shipped building ``name`` (see :func:`bundled_building_names`).

    Raises:
        ConfigError: no such building, or its files are unreadable (names the file).
    """
    folder = _folder(name)
    if not folder.joinpath("building.json").is_file():
        known = ", ".join(bundled_building_names()) or "none"
        raise ConfigError(f"building {name!r}: not bundled (known: {known})")
    docs = {}
    for part in ("building", "provenance"):
        path = folder.joinpath(f"{part}.json")
        try:
            docs[part] = json.loads(path.read_text())
        except (OSError, ValueError) as err:
            raise ConfigError(f"{_DATA}/{name}/{part}.json: unreadable ({err})") from err
    data = docs["building"]
    try:
        si = data["si"]
        damping = data["damping"]
        building = ShearBuilding(
            floor_masses=tuple(float(x) for x in si["floor_masses_kg"]),
            storey_stiffnesses=tuple(float(x) for x in si["storey_stiffness_n_per_m"]),
            damping=Damping(kind=damping["kind"], ratios=(float(damping["ratio_each_mode"]),)),
        )
    except (KeyError, TypeError, ValueError) as err:
        raise ConfigError(f"{_DATA}/{name}/building.json: missing or bad field ({err})") from err
    return BundledBuilding(name, building, data, docs["provenance"])
