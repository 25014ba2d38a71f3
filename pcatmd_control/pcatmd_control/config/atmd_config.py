"""The multi-ATMD config form: a list of named ATMDs, each on its own floor with its own filter.

ROS parameters hold scalars and 1-D arrays only, so the list is a ``names`` array plus one block
per name (the shape ros2_control uses for joints)::

    specimen:
      atmds:
        names: ["floor10", "floor9"]
        floor10:
          floor: 10                  # 1 = first floor, N = roof
          target_mode: 1             # mode it is tuned to (its filter is designed for it)
          slider_mass_kg: ...        # md
          inertial_mass_kg: ...      # mi
          stiffness_n_per_m: ...     # kd (virtual spring)
          damping_n_s_per_m: ...     # cd (virtual damper)
          filter:
            sos: [...]               # absent: designed (keys filter.design.*, filter_config)
        floor9: {...}

The one-ATMD form (``specimen.atmd`` + ``specimen.filter``, ``config/paper_specimen.yaml``) stays
as it is; this module reads and writes the list form so that the N-ATMD loader, design, simulator
and nodes can take it. Pure (no rclpy).
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from pcatmd_control.config.filter_config import designed_filter_from_parameters
from pcatmd_control.errors import ConfigError, PcatmdError
from pcatmd_control.filter.iir_filter import IirFilter
from pcatmd_control.model.building import Atmd, ShearBuilding

PREFIX = "specimen.atmds"
_NAME = re.compile(r"^[A-Za-z][A-Za-z0-9_]*$")


@dataclass(frozen=True)
class AtmdEntry:
    """One ATMD of the list form, with the filter its controller runs.

    Attributes:
        name: its key in the config (a ROS name token, e.g. ``floor10``).
        atmd: floor, masses, virtual spring and damper.
        target_mode: mode it is tuned to and its filter is designed for (1-based).
        filter: the sections its filter node runs (given in the config, or designed).
        filter_designed: True when the config gave no ``filter.sos`` and it was designed.
    """

    name: str
    atmd: Atmd
    target_mode: int
    filter: IirFilter
    filter_designed: bool


def _key(name: str, key: str) -> str:
    return f"{PREFIX}.{name}.{key}"


def _number(params: Mapping[str, Any], key: str) -> float:
    if key not in params:
        raise ConfigError(f"{key}: missing key")
    value = params[key]
    if isinstance(value, bool):
        raise ConfigError(f"{key}: expected a number, got {value!r}")
    try:
        out = float(value)
    except (TypeError, ValueError):
        raise ConfigError(f"{key}: expected a number, got {value!r}") from None
    if not np.isfinite(out):
        raise ConfigError(f"{key}: expected a finite number, got {value!r}")
    return out


def _whole(params: Mapping[str, Any], key: str, default: int | None = None) -> int:
    if key not in params and default is not None:
        return default
    value = _number(params, key)
    if not value.is_integer():
        raise ConfigError(f"{key}: expected a whole number, got {params[key]!r}")
    return int(value)


def atmd_names(params: Mapping[str, Any]) -> tuple[str, ...]:
    """``specimen.atmds.names``, checked (non-empty, unique ROS name tokens)."""
    key = f"{PREFIX}.names"
    if key not in params:
        raise ConfigError(f"{key}: missing key (the list of ATMD names)")
    names = params[key]
    if isinstance(names, str | bytes) or not isinstance(names, Sequence) or not names:
        raise ConfigError(f"{key}: expected a non-empty list of names, got {names!r}")
    out = tuple(str(n) for n in names)
    for n in out:
        if not _NAME.match(n):
            raise ConfigError(f"{key}: {n!r} is not a valid name (letters, digits, '_'; letter first)")
    if len(set(out)) != len(out):
        raise ConfigError(f"{key}: names must be unique, got {list(out)}")
    return out


def atmd_entries_from_parameters(params: Mapping[str, Any], building: ShearBuilding,
                                 dt: float) -> tuple[AtmdEntry, ...]:
    """Every ATMD of the list form, each with its filter (designed where the config gives none).

    Raises:
        ConfigError: a missing or bad key (named in full), two ATMDs on one floor, or a floor
            outside 1..N; FilterDesignError when a filter has to be designed and cannot be.
    """
    entries = []
    floors: dict[int, str] = {}
    n = building.n_floors
    for name in atmd_names(params):
        floor = _whole(params, _key(name, "floor"))
        if not 1 <= floor <= n:
            raise ConfigError(f"{_key(name, 'floor')}: must be in 1..{n}, got {floor}")
        if floor in floors:
            raise ConfigError(f"{_key(name, 'floor')}: floor {floor} already carries ATMD {floors[floor]!r}")
        floors[floor] = name
        target = _whole(params, _key(name, "target_mode"), default=1)
        if not 1 <= target <= n:
            raise ConfigError(f"{_key(name, 'target_mode')}: must be in 1..{n}, got {target}")
        try:
            atmd = Atmd(
                floor=floor,
                slider_mass=_number(params, _key(name, "slider_mass_kg")),
                inertial_mass=_number(params, _key(name, "inertial_mass_kg")),
                stiffness=_number(params, _key(name, "stiffness_n_per_m")),
                damping=_number(params, _key(name, "damping_n_s_per_m")),
            )
        except ConfigError as err:
            # Name the config's key: "specimen.atmds.floor10: atmd.slider_mass: must be > 0 kg"
            # named a key the config does not have.
            text = str(err)
            for attr, key in (("slider_mass", "slider_mass_kg"), ("inertial_mass", "inertial_mass_kg"),
                              ("stiffness", "stiffness_n_per_m"), ("damping", "damping_n_s_per_m")):
                if text.startswith(f"atmd.{attr}: "):
                    raise ConfigError(f"{_key(name, key)}: {text[len(attr) + 7:]}") from None
            raise ConfigError(f"{PREFIX}.{name}: {err}") from None
        sos_key = _key(name, "filter.sos")
        if sos_key in params:
            sos = params[sos_key]
            if isinstance(sos, str | bytes) or not hasattr(sos, "__iter__"):
                raise ConfigError(f"{sos_key}: expected a list of numbers, got {sos!r}")
            try:
                values = [float(v) for v in sos]
            except (TypeError, ValueError):
                raise ConfigError(f"{sos_key}: expected a list of numbers, got {sos!r}") from None
            try:
                filt = IirFilter(values)
            except PcatmdError as err:  # malformed (ConfigError) or unstable (UnstableError)
                raise type(err)(f"{sos_key}: {err}") from None
            designed = False
        else:
            filt = designed_filter_from_parameters(params, building, dt, _key(name, "filter.design"),
                                                   target_mode=target).filter
            designed = True
        entries.append(AtmdEntry(name, atmd, target, filt, designed))
    return tuple(entries)


def atmds_parameter_tree(entries: Sequence[AtmdEntry]) -> dict[str, Any]:
    """The ``atmds:`` block (nested, YAML-ready) for ``entries``: what :func:`atmd_entries_from_parameters`
    reads back. Numbers are written with full precision (``repr``)."""
    tree: dict[str, Any] = {"names": [e.name for e in entries]}
    for e in entries:
        a = e.atmd
        tree[e.name] = {
            "floor": int(a.floor),
            "target_mode": int(e.target_mode),
            "slider_mass_kg": float(a.slider_mass),
            "inertial_mass_kg": float(a.inertial_mass),
            "stiffness_n_per_m": float(a.stiffness),
            "damping_n_s_per_m": float(a.damping),
            "filter": {"sos": [float(v) for v in e.filter.sos.reshape(-1)]},
        }
    return tree
