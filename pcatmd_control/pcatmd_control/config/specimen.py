"""A specimen: building, ATMD(s), filter, sample time, design weights and hardware limits, from a
ROS 2 parameter file (``config/*.yaml``) or from flat ROS parameters.

The file is the ``--params-file`` the nodes load: ``<node or /**>: ros__parameters: specimen:
...``. ROS parameters hold only scalars and 1-D arrays, so nested keys flatten to dotted names
(``specimen.building.floor_masses_kg``); :func:`flatten` and :func:`specimen_from_parameters`
go between the two shapes, so a node and the ``pcatmd`` commands read exactly the same thing.

Every value is checked here, before any model is built, and a bad one is a :class:`ConfigError`
whose message starts with the key as it is spelled in the file (``specimen.atmd.floor: ...``) and
shows the value as written: one line, never a traceback from deep in the model. Numbers are
numbers: ``true`` or ``"1.4"`` is refused, not taken as 1 and 1.4. A ``specimen.*`` key that no
parser reads is refused with a suggestion (a misspelt optional key would otherwise silently fall
back to its default).

Layout: one ``_parse_<section>(reader)`` per section; each reads its keys through
:class:`ParameterReader`, which remembers what was read so unknown keys can be named. A new
section (say ``design.robustness``) is one more function called from
:func:`specimen_from_parameters`.

The ``gains:`` block (``gains.Ga``, ``gains.ga``, outside ``specimen``) is what the nodes run when
started by hand with this file. It is validated with the rest; the ``pcatmd`` commands use it only
when asked (``--gains config``), see docs/simulate.md "Which gains run".
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from pcatmd_control.config.atmd_config import PREFIX as ATMDS_PREFIX
from pcatmd_control.config.atmd_config import AtmdEntry, atmd_entries_from_parameters
from pcatmd_control.config.input_files import load_yaml, read_text, yaml_error_line
from pcatmd_control.config.key_hints import closest, did_you_mean
from pcatmd_control.config.robustness_config import RobustnessSpec, robustness_from_parameters
from pcatmd_control.design.response_limits import SECTION as LIMITS_SECTION
from pcatmd_control.design.response_limits import ResponseLimits, response_limits_from_parameters
from pcatmd_control.errors import ConfigError, PcatmdError
from pcatmd_control.filter.iir_filter import IirFilter
from pcatmd_control.model.building import Atmd, BuildingWithAtmds, Damping, ShearBuilding
from pcatmd_control.model.complete_model import CompleteModel, PhaseGains
from pcatmd_control.model.state_space import StructureModel

PREFIX = "specimen"

# Plausibility bounds. They lie far outside any shaking-table specimen or real building (a lab
# frame floor is ~10 kg, a building floor ~1e6 kg; storeys 1e3..1e10 N/m) and keep every matrix the
# model builds (M⁻¹K, the ZOH exponential, the cost Q = 0.5·ks) well inside floating-point range,
# so a typo such as 1e300 is named here instead of failing as "A: every entry must be finite".
MASS_RANGE_KG = (1e-3, 1e9)
STIFFNESS_MAX_N_PER_M = 1e13
ATMD_MASS_RANGE_KG = (1e-4, 1e8)
ATMD_COEFF_MAX = 1e12  # kd (N/m) and cd (N·s/m)
FILTER_COEFF_MAX = 1e6  # numerator coefficients; stable sections bound the denominators
SAMPLE_TIME_RANGE_S = (1e-5, 1.0)


@dataclass(frozen=True)
class DesignWeights:
    """Sec. 4.5's cost: ``Q = w·blockdiag(ks, ms)`` on the structure's states, R on u."""

    control_weight_R: float = 1.5e-4
    structure_weight: float = 0.5
    max_spectral_radius: float = 0.99995
    min_damping_ratio: float = 0.0
    #: ``design.robustness``: margins of the default (robust) design, parsed on its own by
    #: :func:`pcatmd_control.config.robustness_config.robustness_from_parameters`.
    robustness: RobustnessSpec = field(default_factory=RobustnessSpec)
    #: ``design.response_limits``: peak stroke / force every ATMD keeps under a stated design
    #: excitation (:mod:`pcatmd_control.design.response_limits`); None = no limit (the design as before).
    response_limits: ResponseLimits | None = None

    def __post_init__(self) -> None:
        if not (np.isfinite(self.control_weight_R) and self.control_weight_R > 0):
            raise ConfigError(f"design.control_weight_R: must be > 0, got {self.control_weight_R}")
        if not (np.isfinite(self.structure_weight) and self.structure_weight > 0):
            raise ConfigError(f"design.structure_weight: must be > 0, got {self.structure_weight}")
        if not 0 < self.max_spectral_radius <= 1:
            raise ConfigError(
                f"design.max_spectral_radius: must be in (0, 1], got {self.max_spectral_radius}"
            )
        if not 0 <= self.min_damping_ratio < 1:
            raise ConfigError(f"design.min_damping_ratio: must be in [0, 1), got {self.min_damping_ratio}")


@dataclass(frozen=True)
class SpecimenLimits:
    """What one ATMD's hardware can do (``specimen.atmd.limits``, or ``specimen.atmds.<name>.limits``
    for each ATMD of the list form). A run beyond them is flagged in every report (``!`` on its row,
    exit status 4); it is not stopped unless asked (``--saturate``): the simulation stays linear, the
    lab would not.

    The motor's whole force follows from Eq. 2's slider row. With ``s = x_d - x_j`` the stroke,
    ``M_s = mi·dᵀd + diag(md, m_s)`` gives ``md·(ẍ_d + ẍ_g) + mi·s̈ + cd·ṡ + kd·s = -u``: the motor
    (the only element between slider and floor: no physical spring or dashpot, Sec. 4.2) makes
    ``F = -(u + kd·s + cd·ṡ)``, of which ``mi·s̈`` accelerates its own rotating parts (screw,
    coupling, rotor) and ``F - mi·s̈ = md·(ẍ_d + ẍ_g)`` reaches the slider through the nut. So the
    motor's force is ``|u + kd·s + cd·ṡ|`` where the model carries mi in the mass matrix (every
    model here); the inertia term ``mi·s̈`` is added only to a force measured at the nut (the
    slider's ``md·ẍ_d,abs``), :func:`pcatmd_sim.plant.metrics.motor_force`.

    Attributes:
        stroke_m: largest |stroke| of the slider on its guide (m); None = not given.
        motor_force_n: largest |force| the motor makes, ``|u + kd·s + cd·ṡ|`` (N, above); None = not
            given.
        velocity_m_s: largest |ṡ|, the slider's speed relative to its floor (m/s; the motor's speed
            times the screw lead / 2π); None = not given.
        power_w: largest mechanical power of the motor ``|F·ṡ|`` (W); None = not given.
    """

    stroke_m: float | None = None
    motor_force_n: float | None = None
    velocity_m_s: float | None = None
    power_w: float | None = None

    def as_dict(self) -> dict[str, float | None]:
        return {"stroke_m": self.stroke_m, "motor_force_n": self.motor_force_n,
                "velocity_m_s": self.velocity_m_s, "power_w": self.power_w}


#: The keys of a ``limits`` block, with their units (SpecimenLimits' attributes).
LIMIT_KEYS = (("stroke_m", "m"), ("motor_force_n", "N"), ("velocity_m_s", "m/s"), ("power_w", "W"))


@dataclass(frozen=True)
class Specimen:
    """Everything the model needs about one test set-up: a building with m >= 1 ATMDs, each on its
    own floor with its own filter (Eqs. 8-10 with m blocks) and its own gains (Eq. 12).

    The config gives the ATMDs in one of two forms, read into this one class: one ``specimen.atmd``
    + ``specimen.filter`` (an ATMD named ``floor<j>``, tuned to mode 1, its gains ``gains: {Ga,
    ga}``), or the list ``specimen.atmds`` (:mod:`pcatmd_control.config.atmd_config`; gains per ATMD name,
    ``gains: {<name>: {Ga, ga}}``). Every function takes either; ``list_form`` only says which form
    the file used (the commands print the per-floor table for the list form).

    Attributes:
        filter: the first ATMD's filter (the one-ATMD form's ``specimen.filter``).
        gains: the one-ATMD form's ``gains: {Ga, ga}`` block (N·s/m, s), or None.
        listed: the list form's ATMDs, each with its name, target mode and filter; () for the
            one-ATMD form (then :attr:`entries` is made from ``system`` and ``filter``).
        listed_gains: the list form's ``gains.<name>`` pairs, one per ATMD, or None.
    """

    name: str
    system: BuildingWithAtmds
    dt: float
    filter: IirFilter
    design: DesignWeights
    gains: PhaseGains | None
    limits: SpecimenLimits = field(default_factory=SpecimenLimits)
    listed: tuple[AtmdEntry, ...] = ()
    listed_gains: tuple[PhaseGains, ...] | None = None
    #: The list form's ``specimen.atmds.<name>.limits`` per ATMD (() for the one-ATMD form, whose
    #: ``limits`` is its ATMD's): read through :attr:`atmd_limits`.
    listed_limits: tuple[SpecimenLimits, ...] = ()

    def __post_init__(self) -> None:
        if not self.listed:
            return
        # Floors, not every parameter: a perturbed copy (dataclasses.replace with another
        # system, as the robustness checks make) keeps its entries' names, filters and modes.
        if tuple(e.atmd.floor for e in self.listed) != tuple(a.floor for a in self.system.atmds):
            raise ConfigError(f"{ATMDS_PREFIX}: the ATMDs of the system and of the entries stand on "
                              "different floors")
        if self.listed_gains is not None and len(self.listed_gains) != len(self.listed):
            raise ConfigError(f"gains: expected one (Ga, ga) per ATMD ({len(self.listed)}), "
                              f"got {len(self.listed_gains)}")

    @property
    def atmd_limits(self) -> tuple[SpecimenLimits, ...]:
        """Each ATMD's hardware limits, in the model's order (one code path for either form)."""
        if self.listed:
            return self.listed_limits or (SpecimenLimits(),) * len(self.listed)
        return (self.limits,) * self.system.n_atmds

    @property
    def list_form(self) -> bool:
        """Did the config list its ATMDs (``specimen.atmds``)?"""
        return bool(self.listed)

    @property
    def entries(self) -> tuple[AtmdEntry, ...]:
        """The ATMDs in the model's order, each with its name, target mode and filter."""
        if self.listed:
            return self.listed
        return tuple(AtmdEntry(f"floor{a.floor}", a, 1, self.filter, False) for a in self.system.atmds)

    @property
    def atmd_gains(self) -> tuple[PhaseGains, ...] | None:
        """Eq. 12's ``(Ga, ga)`` per ATMD from the config's gains block, or None."""
        if self.listed:
            return self.listed_gains
        return None if self.gains is None else (self.gains,)

    @property
    def n_atmds(self) -> int:
        return self.system.n_atmds

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(e.name for e in self.entries)

    @property
    def floors(self) -> tuple[int, ...]:
        return tuple(a.floor for a in self.system.atmds)

    @property
    def filters(self) -> tuple[IirFilter, ...]:
        return tuple(e.filter for e in self.entries)

    def structure_model(self) -> StructureModel:
        return StructureModel.build(self.system, self.dt)

    def complete_model(self) -> CompleteModel:
        """Eqs. 8-10 with each ATMD's own filter on its own floor's acceleration."""
        return CompleteModel.build(self.structure_model(), self.filters)

    @property
    def atmd(self) -> Atmd:
        return self.system.atmds[0]

    def index(self, name: str) -> int:
        """Position of ATMD ``name`` in the specimen's order (ConfigError naming the ATMDs)."""
        if name not in self.names:
            raise ConfigError(f"atmd: {name!r} is not an ATMD of this config "
                              f"(ATMDs: {', '.join(self.names)})")
        return self.names.index(name)

    def atmd_view(self, name: str) -> Specimen:
        """ATMD ``name`` alone on the building, as a one-ATMD specimen: what that ATMD's node set
        (filter, controller, predictor) knows. Decentralised: its own floor, ATMD, filter and gains
        (``gains.<name>`` of the config, if any), nothing of the other ATMDs -- so its controller
        checks its gains on this model (Eq. 12 alone on the building)."""
        i = self.index(name)
        if not self.listed:
            return self
        system = BuildingWithAtmds(self.system.building, (self.listed[i].atmd,))
        gains = None if self.listed_gains is None else self.listed_gains[i]
        return Specimen(name=f"{self.name} [{name}]", system=system, dt=self.dt,
                        filter=self.listed[i].filter, design=self.design, gains=gains,
                        limits=self.atmd_limits[i])


def with_gains(specimen: Specimen, gains: Sequence[PhaseGains]) -> Specimen:
    """The same specimen carrying ``gains`` (one pair per ATMD) as its config's gains block."""
    from dataclasses import replace

    if specimen.listed:
        return replace(specimen, listed_gains=tuple(gains))
    if len(gains) != 1:
        raise ConfigError(f"gains: {len(gains)} pairs for 1 ATMD")
    return replace(specimen, gains=gains[0])


#: Most parameters a file may flatten to: YAML aliases of aliases (``b: {p: *a, q: *a}`` nested)
#: expand exponentially in a few hundred bytes; a real parameter file has a few hundred.
MAX_PARAMETERS = 100_000


def flatten(tree: Mapping[str, Any], prefix: str = "", _budget: list[int] | None = None) -> dict[str, Any]:
    """``{'a': {'b': 1}}`` -> ``{'a.b': 1}`` (ROS parameter names); more than
    :data:`MAX_PARAMETERS` keys visited (an alias bomb) is a :class:`ConfigError`."""
    budget = [MAX_PARAMETERS] if _budget is None else _budget
    out: dict[str, Any] = {}
    for key, value in tree.items():
        budget[0] -= 1
        if budget[0] < 0:
            raise ConfigError(f"more than {MAX_PARAMETERS} parameters (YAML aliases expanding?)")
        name = f"{prefix}.{key}" if prefix else str(key)
        if isinstance(value, Mapping):
            out.update(flatten(value, name, budget))
        else:
            out[name] = value
    return out


def read_text_file(path: str | Path, what: str = "config file") -> str:
    """The UTF-8 text of ``path`` (:func:`pcatmd_control.config.input_files.read_text`: a regular file,
    size-capped); a directory, special, missing, unreadable, oversized or binary file is one
    :class:`ConfigError` line naming the file."""
    return read_text(path, what, hint="a ROS 2 parameter .yaml file")


def parse_yaml(text: str) -> Any:
    """``text`` as YAML, numbers read as ROS 2 reads them, a duplicated key refused
    (:func:`pcatmd_control.config.input_files.load_yaml`)."""
    return load_yaml(text)


def _flatten_file(tree: Mapping[str, Any], p: Path) -> dict[str, Any]:
    try:
        return flatten(tree)
    except ConfigError as err:
        raise ConfigError(f"{p}: {err}") from None


def read_parameter_file(path: str | Path, what: str = "config file", bare: bool = False) -> dict[str, Any]:
    """Flat ROS parameters from a params file (the ``/**`` entry, else the first node entry).

    ``bare``: a file without the ``<node>: ros__parameters:`` wrapper (``gains: {Ga, ga}`` as
    written by hand) is read as the parameters themselves -- for gains files, which the commands
    read, not the nodes."""
    p = Path(path)
    text = read_text_file(p, what)
    try:
        doc = parse_yaml(text)
    except (yaml.YAMLError, ValueError, TypeError, RecursionError, OverflowError) as err:
        # PyYAML's constructors raise the non-YAMLError ones for a few malformed scalars (dates,
        # huge nesting).
        raise ConfigError(f"{p}: not valid YAML ({yaml_error_line(err)})") from None
    if not isinstance(doc, Mapping) or not doc:
        raise ConfigError(f"{p}: expected a ROS 2 parameter file '<node>: ros__parameters: ...'")
    entry = doc.get("/**", next(iter(doc.values())))
    if bare and not (isinstance(entry, Mapping) and "ros__parameters" in entry):
        return _flatten_file(doc, p)
    if not isinstance(entry, Mapping) or "ros__parameters" not in entry:
        raise ConfigError(f"{p}: missing key 'ros__parameters' under the node entry")
    params = entry["ros__parameters"]
    if not isinstance(params, Mapping):
        raise ConfigError(f"{p}: 'ros__parameters' must be a mapping")
    return _flatten_file(params, p)


# --- values ---------------------------------------------------------------------------------------
def is_number(value: Any) -> bool:
    """A real number as YAML or ROS gives one: int or float (numpy scalars too), never a bool or
    a string."""
    if isinstance(value, bool | np.bool_):
        return False
    return isinstance(value, int | float | np.integer | np.floating)


def show(value: Any) -> str:
    """A value as the user wrote it: plain numbers (no ``np.float64(...)``), strings quoted."""
    if isinstance(value, bool | np.bool_):
        return "true" if value else "false"
    if isinstance(value, np.integer):
        return str(int(value))
    if isinstance(value, float | np.floating):
        return format(float(value), ".10g")
    if isinstance(value, list | tuple | np.ndarray) or (
            hasattr(value, "__iter__") and not isinstance(value, str | bytes | Mapping)):
        items = list(value)
        body = ", ".join(show(v) for v in items[:8])
        return f"[{body}{', ...' if len(items) > 8 else ''}]"
    if isinstance(value, str):
        return repr(value if len(value) <= 40 else value[:40] + "...")
    return repr(value)


def _type_word(value: Any) -> str:
    if isinstance(value, bool | np.bool_):
        return "a boolean"
    if isinstance(value, str):
        return "a string"
    if value is None:
        return "empty (null)"
    if isinstance(value, Mapping):
        return "a mapping"
    return f"a {type(value).__name__}"


class ParameterReader:
    """Reads ``<prefix>.<key>`` values from flat parameters and remembers which keys were read.

    Every error message starts with the full key (``specimen.atmd.floor``) and shows the value
    as written."""

    def __init__(self, params: Mapping[str, Any], prefix: str = PREFIX) -> None:
        self.params = params
        self.prefix = prefix
        self.read: set[str] = set()

    def full(self, key: str) -> str:
        return f"{self.prefix}.{key}" if self.prefix else key

    def has(self, key: str) -> bool:
        return self.full(key) in self.params

    def raw(self, key: str, default: Any = ...) -> Any:
        full = self.full(key)
        self.read.add(full)
        if full in self.params:
            return self.params[full]
        nested = sorted(k for k in self.params if k.startswith(full + "."))
        if nested:  # `key: {...}` flattened away: the value is a mapping, not what the key needs
            raise ConfigError(f"{full}: expected a value, got a mapping ({nested[0]} ...)")
        if default is ...:
            raise ConfigError(f"{full}: missing key")
        return default

    def number(self, key: str, default: Any = ..., *, unit: str = "", lo: float | None = None,
               lo_open: bool = False, hi: float | None = None, hi_open: bool = False) -> float:
        """A finite real number in ``[lo, hi]`` (``lo_open``/``hi_open``: exclusive)."""
        value = self.raw(key, default)
        return check_number(self.full(key), value, unit=unit, lo=lo, lo_open=lo_open, hi=hi,
                            hi_open=hi_open)

    def numbers(self, key: str, default: Any = ..., *, unit: str = "", lo: float | None = None,
                lo_open: bool = False, hi: float | None = None, hi_open: bool = False,
                count: Iterable[int] | None = None) -> tuple[float, ...]:
        """A non-empty list of finite real numbers, each in ``[lo, hi]``."""
        full = self.full(key)
        value = self.raw(key, default)
        if isinstance(value, str | bytes | Mapping) or not hasattr(value, "__iter__"):
            raise ConfigError(f"{full}: expected a list of numbers, got {_type_word(value)} {show(value)}")
        items = list(value)
        if not items:
            raise ConfigError(f"{full}: expected a list of numbers, got an empty list")
        for item in items:
            if not is_number(item):
                raise ConfigError(f"{full}: expected a list of numbers, got {_type_word(item)} "
                                  f"{show(item)} in {show(items)}")
        whole = [v for v in items if isinstance(v, int | np.integer)]
        if whole and len(whole) < len(items):
            # rcl_yaml_param_parser types an array by its items and refuses a mix ("Sequence
            # should be of same type"): the nodes could not start with this file.
            raise ConfigError(f"{full}: mixes whole numbers and decimals in {show(items)}; a ROS 2 "
                              f"parameter array holds one type: write {show(whole[0])}.0 for "
                              f"{show(whole[0])}")
        out = tuple(float(v) for v in items)
        allowed = None if count is None else sorted(set(count))
        if allowed is not None and len(out) not in allowed:
            want = " or ".join(str(n) for n in allowed)
            raise ConfigError(f"{full}: expected {want} values, got {len(out)}: {show(items)}")
        for v in out:
            _check_range(full, v, items, unit, lo, lo_open, hi, hi_open)
        return out

    def integer(self, key: str, default: Any = ..., *, lo: int | None = None, hi: int | None = None,
                what: str = "a whole number") -> int:
        full = self.full(key)
        value = self.raw(key, default)
        if not is_number(value) or not math.isfinite(float(value)) or not float(value).is_integer():
            raise ConfigError(f"{full}: expected {what}, got {_type_word(value)} {show(value)}"
                              if not is_number(value) else f"{full}: expected {what}, got {show(value)}")
        n = int(value)
        if (lo is not None and n < lo) or (hi is not None and n > hi):
            raise ConfigError(f"{full}: must be in {lo}..{hi}, got {n}")
        return n

    def string(self, key: str, default: Any = ..., *, choices: Iterable[str] | None = None) -> str:
        full = self.full(key)
        value = self.raw(key, default)
        if not isinstance(value, str):
            raise ConfigError(f"{full}: expected a string, got {_type_word(value)} {show(value)}")
        if choices is not None and value not in (opts := tuple(choices)):
            raise ConfigError(f"{full}: must be one of {', '.join(repr(c) for c in opts)}, got {show(value)}")
        return value

    def unread(self) -> list[str]:
        """Keys under the prefix that no parser read (misspellings, keys of another version)."""
        head = self.prefix + "." if self.prefix else ""
        return sorted(k for k in self.params if k.startswith(head) and k not in self.read)


def check_number(name: str, value: Any, *, unit: str = "", lo: float | None = None,
                 lo_open: bool = False, hi: float | None = None, hi_open: bool = False) -> float:
    """``value`` as a float if it is a finite real number in range; else a ConfigError naming
    ``name``. Shared by the loader and the command-line options."""
    if not is_number(value):
        raise ConfigError(f"{name}: expected a number, got {_type_word(value)} {show(value)}")
    out = float(value)
    if not math.isfinite(out):
        raise ConfigError(f"{name}: expected a finite number, got {show(value)}")
    _check_range(name, out, None, unit, lo, lo_open, hi, hi_open)
    return out


def _check_range(name: str, v: float, items: list | None, unit: str, lo: float | None, lo_open: bool,
                 hi: float | None, hi_open: bool) -> None:
    u = f" {unit}" if unit else ""
    if not math.isfinite(v):
        raise ConfigError(f"{name}: every value must be a finite number, got {show(items)}"
                          if items is not None else f"{name}: expected a finite number, got {show(v)}")
    bad_lo = lo is not None and (v <= lo if lo_open else v < lo)
    bad_hi = hi is not None and (v >= hi if hi_open else v > hi)
    if not (bad_lo or bad_hi):
        return
    if bad_lo and lo is not None and lo > 0 and v <= 0:
        rng = f"> 0{u}"  # the sign is the mistake, not the plausibility bound
    elif lo is not None and hi is not None:
        rng = f"in {'(' if lo_open else '['}{show(lo)}, {show(hi)}{')' if hi_open else ']'}{u}"
    elif bad_lo:
        rng = f"{'>' if lo_open else '>='} {show(lo)}{u}"
    else:
        rng = f"{'<' if hi_open else '<='} {show(hi)}{u}"
    if items is not None:
        raise ConfigError(f"{name}: every value must be {rng}, got {show(v)} in {show(items)}")
    raise ConfigError(f"{name}: must be {rng}, got {show(v)}")


# --- sections -------------------------------------------------------------------------------------
def _parse_building(r: ParameterReader) -> ShearBuilding:
    masses = r.numbers("building.floor_masses_kg", unit="kg", lo=MASS_RANGE_KG[0], hi=MASS_RANGE_KG[1])
    stiff = r.numbers("building.storey_stiffness_n_per_m", unit="N/m", lo=0.0, lo_open=True,
                      hi=STIFFNESS_MAX_N_PER_M)
    kind = r.string("building.damping_kind", "modal", choices=("modal", "rayleigh"))
    ratios = r.numbers("building.damping_ratios", (0.003,), lo=0.0, hi=1.0, hi_open=True)
    if len(masses) != len(stiff):
        # Blame the list that disagrees with the others (modal damping ratios, one per mode, vote).
        votes = len(ratios) if kind == "modal" and len(ratios) > 1 else None
        m_key, k_key = r.full("building.floor_masses_kg"), r.full("building.storey_stiffness_n_per_m")
        if votes == len(masses):
            odd, n_odd, other, n_other = k_key, len(stiff), m_key, len(masses)
        else:
            odd, n_odd, other, n_other = m_key, len(masses), k_key, len(stiff)
        raise ConfigError(f"{odd}: {n_odd} values, but {other} has {n_other}: give one floor mass and "
                          "one storey stiffness per floor (1st floor first)")
    n = len(masses)
    if kind == "modal" and len(ratios) not in (1, n):
        raise ConfigError(f"{r.full('building.damping_ratios')}: expected 1 or {n} modal damping ratios "
                          f"(one per mode), got {len(ratios)}: {show(ratios)}")
    modes: tuple[int, ...] = (1, 2)
    if kind == "rayleigh":
        if len(ratios) != 2:
            raise ConfigError(f"{r.full('building.damping_ratios')}: Rayleigh damping needs 2 ratios, "
                              f"got {len(ratios)}: {show(ratios)}")
        modes = _modes(r, n)
    elif r.has("building.damping_modes"):
        modes = _modes(r, n)
    try:
        return ShearBuilding(tuple(masses), tuple(stiff), Damping(kind=kind, ratios=ratios,
                                                                   modes=modes))  # type: ignore[arg-type]
    except PcatmdError as err:  # everything above should have caught it; keep the file's names
        raise ConfigError(f"{r.full('building')}: {err}") from None


def _modes(r: ParameterReader, n: int) -> tuple[int, int]:
    key = r.full("building.damping_modes")
    value = r.raw("building.damping_modes", (1, 2))
    listlike = hasattr(value, "__iter__") and not isinstance(value, str | bytes | Mapping)
    items = list(value) if listlike else None
    whole = items is not None and all(is_number(v) and float(v).is_integer() for v in items)
    if items is None or len(items) != 2 or not whole:
        raise ConfigError(f"{key}: expected two whole mode numbers, got {show(value)}")
    modes = (int(items[0]), int(items[1]))
    if not all(1 <= m <= n for m in modes) or modes[0] == modes[1]:
        raise ConfigError(f"{key}: expected two different modes in 1..{n}, got {show(items)}")
    return modes


def _parse_atmd(r: ParameterReader, n_floors: int) -> Atmd:
    floor = r.integer("atmd.floor", lo=1, hi=n_floors, what=f"a whole floor number 1..{n_floors}")
    return Atmd(
        floor=floor,
        slider_mass=r.number("atmd.slider_mass_kg", unit="kg", lo=ATMD_MASS_RANGE_KG[0],
                             hi=ATMD_MASS_RANGE_KG[1]),
        inertial_mass=r.number("atmd.inertial_mass_kg", unit="kg", lo=0.0, hi=ATMD_MASS_RANGE_KG[1]),
        stiffness=r.number("atmd.stiffness_n_per_m", unit="N/m", lo=0.0, hi=ATMD_COEFF_MAX),
        damping=r.number("atmd.damping_n_s_per_m", unit="N·s/m", lo=0.0, hi=ATMD_COEFF_MAX),
    )


def _parse_limits(r: ParameterReader, head: str = "atmd.limits") -> SpecimenLimits:
    """``<head>.{stroke_m, motor_force_n, velocity_m_s, power_w}``, each optional and > 0."""
    def optional(key: str, unit: str) -> float | None:
        if r.raw(key, None) is None:
            return None
        return r.number(key, unit=unit, lo=0.0, lo_open=True)

    return SpecimenLimits(**{k: optional(f"{head}.{k}", unit) for k, unit in LIMIT_KEYS})


def _parse_filter(r: ParameterReader, building: ShearBuilding, dt: float) -> IirFilter:
    if r.has("filter.sos"):
        key = r.full("filter.sos")
        sos = r.numbers("filter.sos", lo=-FILTER_COEFF_MAX, hi=FILTER_COEFF_MAX)
        if len(sos) % 6:
            raise ConfigError(f"{key}: expected 6 numbers per section [b0 b1 b2 1 a1 a2 ...], "
                              f"got {len(sos)}")
        build = lambda: IirFilter(sos)  # noqa: E731
    elif r.has("filter.numerator") or r.has("filter.denominator"):
        key = r.full("filter")
        b = r.numbers("filter.numerator", lo=-FILTER_COEFF_MAX, hi=FILTER_COEFF_MAX)
        a = r.numbers("filter.denominator", lo=-FILTER_COEFF_MAX, hi=FILTER_COEFF_MAX)
        build = lambda: IirFilter.from_transfer_function(b, a)  # noqa: E731
    else:
        # No filter given: designed for the building's modes (filter.design.* keys, all optional).
        from pcatmd_control.config.filter_config import SPEC_KEYS

        r.read.update(r.full(f"filter.design.{k}") for k in SPEC_KEYS)
        return filter_when_config_gives_none(r.params, building, dt)
    try:
        return build()
    except PcatmdError as err:
        msg = str(err)
        for old in ("filter.sos: ", "filter: "):
            msg = msg.removeprefix(old)
        raise type(err)(f"{key}: {msg}") from None
    except (ValueError, np.linalg.LinAlgError) as err:  # scipy's tf2sos on a degenerate polynomial
        raise ConfigError(f"{key}: cannot split into second-order sections ({err})") from None


def _parse_design(r: ParameterReader) -> DesignWeights:
    return DesignWeights(
        control_weight_R=r.number("design.control_weight_R", 1.5e-4, lo=0.0, lo_open=True),
        structure_weight=r.number("design.structure_weight", 0.5, lo=0.0, lo_open=True),
        max_spectral_radius=r.number("design.max_spectral_radius", 0.99995, lo=0.0, lo_open=True, hi=1.0),
        min_damping_ratio=r.number("design.min_damping_ratio", 0.0, lo=0.0, hi=1.0, hi_open=True),
        robustness=_parse_robustness(r),
        response_limits=_parse_response_limits(r),
    )


def _parse_response_limits(r: ParameterReader) -> ResponseLimits | None:
    """``design.response_limits.*``: parsed (and its unknown keys refused) by its own module."""
    head = r.full(LIMITS_SECTION)
    keys = [k for k in r.params if k == head or k.startswith(head + ".")]
    for key in keys:
        if "." in key[len(head) + 1:]:
            name = head + "." + key[len(head) + 1:].split(".")[0]
            raise ConfigError(f"{name}: expected a value, got a mapping ({key} ...)")
    r.read.update(keys)
    return response_limits_from_parameters(r.params, r.prefix)


def _parse_robustness(r: ParameterReader) -> RobustnessSpec:
    """``design.robustness.*``: parsed (and its unknown keys refused) by its own module."""
    head = r.full("design.robustness") + "."
    keys = [k for k in r.params if k.startswith(head)]
    for key in keys:
        if "." in key[len(head):]:  # `Ga_scale: {...}` flattened away: a mapping where a value goes
            name = head + key[len(head):].split(".")[0]
            raise ConfigError(f"{name}: expected a value, got a mapping ({key} ...)")
    r.read.update(keys)
    return robustness_from_parameters(r.params, r.prefix)


def parse_gains(params: Mapping[str, Any], where: str = "") -> PhaseGains | None:
    """``gains.Ga`` (N·s/m) and ``gains.ga`` (s) from flat parameters: both or neither, finite and
    >= 0 (Eq. 12's phase-control force needs Ga, ga >= 0; (0, 0) is the passive TMD)."""
    head = f"{where}: " if where else ""
    # A key under gains. that is neither Ga nor ga (`GA`, `gA`, `Ga_scale`) is refused: with both
    # misspelt the block would otherwise be ignored and designed gains run without a word.
    stray = sorted(k for k in params if k.startswith("gains.") and k not in ("gains.Ga", "gains.ga"))
    if stray:
        leaf = stray[0].split(".", 1)[1]
        if leaf.lower() == "ga":  # Ga (N·s/m) and ga (s) differ in case only: go by the first letter
            hint = f" (did you mean gains.{'Ga' if leaf[0] == 'G' else 'ga'}? the keys are case-sensitive)"
        else:
            hint = did_you_mean(stray[0], ["gains.Ga", "gains.ga"], cutoff=0.6,
                                otherwise=" (a gains block holds Ga and ga only)")
        raise ConfigError(f"{head}{stray[0]}: unknown key{hint}")
    if "gains.Ga" not in params and "gains.ga" not in params:
        return None
    for key in ("gains.Ga", "gains.ga"):
        if key not in params:
            raise ConfigError(f"{head}{key}: missing key (give both gains.Ga and gains.ga)")
    try:
        Ga = check_number("gains.Ga", params["gains.Ga"], unit="N·s/m", lo=0.0)
        ga = check_number("gains.ga", params["gains.ga"], unit="s", lo=0.0)
    except ConfigError as err:
        raise ConfigError(f"{head}{err}") from None
    return PhaseGains(Ga=Ga, ga=ga)


def check_sampling(system: BuildingWithAtmds, dt: float, building_key: str, atmd_keys: Sequence[str],
                   dt_key: str) -> None:
    """Every mode of building + ATMDs must lie below the Nyquist frequency 1/(2Δt): a model whose
    dynamics the sampling cannot represent is a typo (a stiffness 1e6 too large, a mass in g).

    The message names the key whose mode it is: the building's storey stiffness when the bare
    building already has a mode above Nyquist, else the ATMD whose degree of freedom carries most
    of the highest mode (``atmd_keys[i]`` is the key prefix of ATMD i, e.g. ``specimen.atmd``)."""
    # numpy's Cholesky-reduced eigh, not scipy.linalg.eigh: every node loads its specimen at start,
    # and importing scipy.linalg would cost it ~0.2 s and ~15 MB (linalg.py).
    from pcatmd_control.model.linalg import eigh_generalized

    nyquist = 0.5 / dt
    try:
        M, _, K = system.matrices()
        w2, modes = eigh_generalized(K, M)
    except (np.linalg.LinAlgError, ValueError) as err:
        raise ConfigError(f"{building_key}: the mass and stiffness matrices give no modes "
                          f"({err})") from None
    top = int(np.argmax(w2))
    f_max = float(np.sqrt(max(float(w2[top]), 0.0)) / (2 * math.pi))
    if math.isfinite(f_max) and f_max < nyquist:
        return
    b = system.building
    try:
        wb, _ = eigh_generalized(b.stiffness_matrix(), b.mass_matrix())
        f_bare = float(np.sqrt(max(float(np.max(wb)), 0.0)) / (2 * math.pi))
    except (np.linalg.LinAlgError, ValueError):
        f_bare = math.inf
    tail = (f"above the Nyquist frequency {nyquist:.4g} Hz of {dt_key} = {show(dt)} "
            "(check the stiffness and mass units)")
    if not (math.isfinite(f_bare) and f_bare < nyquist):
        raise ConfigError(f"{building_key}.storey_stiffness_n_per_m: with these masses the building's "
                          f"highest natural frequency is {f_bare:.4g} Hz, {tail}")
    # The ATMD DOFs come first (BuildingWithAtmds.matrices): the one moving most in the top mode.
    na = system.n_atmds
    shape = np.abs(np.asarray(modes)[:na, top]) if na else np.zeros(0)
    i = int(np.argmax(shape)) if na else 0
    a = system.atmds[i]
    # On a fixed floor the slider's relative motion carries md + mi (Eq. 2).
    f_alone = math.sqrt(a.stiffness / (a.slider_mass + a.inertial_mass)) / (2 * math.pi)
    raise ConfigError(
        f"{atmd_keys[i]}.stiffness_n_per_m: the ATMD's mode (kd = {show(a.stiffness)} N/m on "
        f"md + mi = {show(a.slider_mass + a.inertial_mass)} kg, {f_alone:.4g} Hz on a fixed floor) puts "
        f"the highest natural frequency of building + ATMD at {f_max:.4g} Hz, {tail}")


def is_list_form(params: Mapping[str, Any]) -> bool:
    """Does the config list its ATMDs (any ``specimen.atmds.*`` key)?"""
    head = ATMDS_PREFIX + "."
    return any(str(k).startswith(head) for k in params)


def specimen_from_parameters(params: Mapping[str, Any]) -> Specimen:
    """Build a :class:`Specimen` from flat ROS parameters (names as in ``config/*.yaml``), either
    form of the ATMDs (one ``specimen.atmd`` + ``specimen.filter``, or the list ``specimen.atmds``).

    Raises:
        ConfigError: both forms given, a bad key of either (named in full), bad gains.
    """
    listed = is_list_form(params)
    if listed:
        both = sorted(k for k in params if str(k).startswith((f"{PREFIX}.atmd.", f"{PREFIX}.filter.")))
        if both:
            raise ConfigError(f"{both[0]}: the config lists its ATMDs under {ATMDS_PREFIX} (each with "
                              "its own filter); give either that list or one specimen.atmd + "
                              "specimen.filter, not both")
        _refuse_unknown_atmd_keys(params)
    shared = {k: v for k, v in params.items()
              if not str(k).startswith((ATMDS_PREFIX + ".", "gains."))} if listed else params
    r = ParameterReader(shared)
    name = r.raw("name", "unnamed specimen")
    if not isinstance(name, str | int | float) or isinstance(name, bool) or str(name) == "":
        raise ConfigError(f"{r.full('name')}: expected a non-empty string, got {show(name)}")
    dt = r.number("sample_time_s", unit="s", lo=SAMPLE_TIME_RANGE_S[0], hi=SAMPLE_TIME_RANGE_S[1])
    building = _parse_building(r)
    if not listed:
        atmd = _parse_atmd(r, building.n_floors)
        limits = _parse_limits(r)
        system = BuildingWithAtmds(building, (atmd,))
        check_sampling(system, dt, r.full("building"), [r.full("atmd")], r.full("sample_time_s"))
        filt = _parse_filter(r, building, dt)
    design = _parse_design(r)
    gains = None if listed else parse_gains(params)
    unknown = r.unread()
    if unknown:
        key = unknown[0]
        raise ConfigError(f"{key}: unknown key{did_you_mean(key, r.read)}")
    if not listed:
        return Specimen(name=str(name), system=system, dt=dt, filter=filt, design=design, gains=gains,
                        limits=limits)
    entries = atmd_entries_from_parameters(params, building, dt)
    system = BuildingWithAtmds(building, tuple(e.atmd for e in entries))
    check_sampling(system, dt, r.full("building"), [f"{ATMDS_PREFIX}.{e.name}" for e in entries],
                   r.full("sample_time_s"))
    full = ParameterReader(params)
    per_atmd = tuple(_parse_limits(full, f"atmds.{e.name}.limits") for e in entries)
    return Specimen(name=str(name), system=system, dt=dt, filter=entries[0].filter, design=design,
                    gains=None, listed=entries, listed_gains=_list_gains(params, [e.name for e in entries]),
                    listed_limits=per_atmd)


#: Keys of one ATMD block of the list form (:mod:`pcatmd_control.config.atmd_config`).
_ATMD_KEYS = ("floor", "target_mode", "slider_mass_kg", "inertial_mass_kg", "stiffness_n_per_m",
              "damping_n_s_per_m", "filter.sos", *(f"limits.{k}" for k, _ in LIMIT_KEYS))


def _refuse_unknown_atmd_keys(params: Mapping[str, Any]) -> None:
    """A ``specimen.atmds.*`` key that nothing reads is refused (a misspelt optional key would
    silently fall back to its default), as the one-ATMD keys are."""
    from pcatmd_control.config.atmd_config import atmd_names
    from pcatmd_control.config.filter_config import SPEC_KEYS

    names = atmd_names(params)
    known = {f"{ATMDS_PREFIX}.names"}
    for n in names:
        known |= {f"{ATMDS_PREFIX}.{n}.{k}" for k in _ATMD_KEYS}
        known |= {f"{ATMDS_PREFIX}.{n}.filter.design.{k}" for k in SPEC_KEYS}
    head = ATMDS_PREFIX + "."
    unknown = sorted(k for k in params if str(k).startswith(head) and k not in known)
    if unknown:
        # A whole block under a name the list does not have: the name (or the list) is misspelt,
        # and the hint names the listed name that has no block (never the typo as the fix).
        blocks = sorted({str(k)[len(head):].split(".", 1)[0] for k in unknown} - set(names))
        if blocks:
            listed = {str(k)[len(head):].split(".", 1)[0] for k in params if str(k).startswith(head)}
            bare = [n for n in names if n not in listed]  # listed, but no block of its own
            close = closest(blocks[0], bare, cutoff=0.6)
            hint = (f"; {head}names lists {close!r}, which has no block: one of the two is misspelt"
                    if close else "")
            first = next(k for k in unknown if str(k).startswith(f"{head}{blocks[0]}."))
            raise ConfigError(f"{first}: unknown key (block {blocks[0]!r} is not in {head}names: "
                              f"{', '.join(names)}{hint})")
        raise ConfigError(f"{unknown[0]}: unknown key{did_you_mean(unknown[0], known)}")


def _list_gains(params: Mapping[str, Any], names: Sequence[str],
                where: str = "") -> tuple[PhaseGains, ...] | None:
    """``gains.<name>.Ga`` / ``.ga`` for every name, or None when the config has no gains."""
    if not any(str(k).startswith("gains.") for k in params):
        return None
    at = f"{where}: " if where else ""
    if "gains.Ga" in params or "gains.ga" in params:
        raise ConfigError(f"{at}gains: with {len(names)} ATMDs the gains are given per ATMD "
                          f"(gains.{names[0]}.Ga, gains.{names[0]}.ga, ...), not as gains.Ga")
    out = []
    for n in names:
        vals = []
        for g in ("Ga", "ga"):
            key = f"gains.{n}.{g}"
            if key not in params:
                raise ConfigError(f"{at}{key}: missing key")
            try:  # as the one-ATMD gains: finite and >= 0 (Eq. 12; (0, 0) is the passive TMD)
                vals.append(check_number(key, params[key], unit="N·s/m" if g == "Ga" else "s", lo=0.0))
            except ConfigError as err:
                raise ConfigError(f"{at}{err}") from None
        out.append(PhaseGains(Ga=vals[0], ga=vals[1]))
    known = {f"gains.{n}.{g}" for n in names for g in ("Ga", "ga")}
    extra = sorted(k for k in params if str(k).startswith("gains.") and k not in known)
    if extra:
        raise ConfigError(f"{at}{extra[0]}: not an ATMD of this config (ATMDs: {', '.join(names)})")
    return tuple(out)


def filter_when_config_gives_none(params: Mapping[str, Any], building: ShearBuilding, dt: float) -> IirFilter:
    """No ``filter.sos`` and no ``filter.numerator``: design the filter for the building's modes
    (:func:`pcatmd_control.config.filter_config.designed_filter_from_parameters`, optional keys
    ``specimen.filter.design.*``). Kept apart from the validation above on purpose: it is the one
    hook between the loader and the filter designer."""
    from pcatmd_control.config.filter_config import designed_filter_from_parameters

    return designed_filter_from_parameters(params, building, dt).filter


def load_specimen(path: str | Path) -> Specimen:
    """Read ``config/<specimen>.yaml``; every problem is a :class:`ConfigError` naming the file and
    the field (an unstable filter an :class:`UnstableError`)."""
    params = read_parameter_file(path)
    try:
        return specimen_from_parameters(params)
    except PcatmdError as err:
        raise type(err)(f"{path}: {err}") from None


def installed_config_dir() -> Path | None:
    """``share/pcatmd_control/config`` of the install the ament index names first
    (``AMENT_PREFIX_PATH``: a colcon install, or the venv scripts/bootstrap fills); None if the
    package is not in the index."""
    try:
        from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
    except ImportError:  # no ament_index_python: look the index up by hand (same rule)
        for prefix in filter(None, os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep)):
            if (Path(prefix) / "share/ament_index/resource_index/packages/pcatmd_control").is_file():
                return Path(prefix) / "share" / "pcatmd_control" / "config"
        return None
    try:
        return Path(get_package_share_directory("pcatmd_control")) / "config"
    except (PackageNotFoundError, ValueError):
        return None


def default_config_path() -> Path:
    """``config/paper_specimen.yaml``: of the repo ``$PCATMD_ROOT`` names, of the working
    directory, of the installed package (through the ament index: ``share/pcatmd_control/
    config``, so ``ros2 run`` works from anywhere), or of a source tree holding this module."""
    name = Path("config") / "paper_specimen.yaml"
    candidates = [Path.cwd() / name]
    if os.environ.get("PCATMD_ROOT"):
        candidates.insert(0, Path(os.environ["PCATMD_ROOT"]) / name)
    share = installed_config_dir()
    if share is not None:
        candidates.append(share / name.name)
    here = Path(__file__).resolve()
    candidates += [parent / name for parent in here.parents]
    for c in candidates:
        if c.is_file():
            return c
    raise ConfigError("config/paper_specimen.yaml: not found in the working directory, $PCATMD_ROOT or "
                      "share/pcatmd_control/config of the ament index (AMENT_PREFIX_PATH); pass --config")


def is_paper_specimen(specimen: Specimen | None) -> bool:
    """Is ``specimen`` the paper's, the one Table 5 was measured on (frame and ATMD of
    config/paper_specimen.yaml, Tables 1-2)? Compared by content (the design cache's fingerprint of
    ``specimen.system``). True when either is unknown (no specimen, the repo's config not found):
    the columns are then shown as before. Beside the 10-storey building the paper's 3-storey
    figures were shown as if they were its reference."""
    if specimen is None:
        return True
    from pcatmd_control.design.design_cache import FingerprintError, fingerprint

    try:
        paper = load_specimen(default_config_path())
        return fingerprint(specimen.system) == fingerprint(paper.system)
    except (PcatmdError, OSError, FingerprintError):
        return True


def load_gains(path: str | Path) -> PhaseGains:
    """Gains from a parameter file with ``gains: {Ga: ..., ga: ...}`` (what ``pcatmd design``
    writes, and what ``config/paper_specimen.yaml`` carries), or a file holding just that
    ``gains:`` block, without the ``/**: ros__parameters:`` wrapper."""
    params = read_parameter_file(path, "gains file", bare=True)
    if set(params) == {"Ga", "ga"}:  # just the pair, no gains: key around it
        params = {"gains.Ga": params["Ga"], "gains.ga": params["ga"]}
    gains = parse_gains(params, str(path))
    if gains is None:
        raise ConfigError(f"{path}: gains.Ga: missing key (a gains file holds gains: {{Ga: ..., ga: ...}})")
    return gains


def gains_parameter_file_text(gains: PhaseGains, comment: str = "") -> str:
    """A ROS 2 ``--params-file`` holding the gains for every pcatmd node."""
    head = "".join(f"# {line}\n" for line in comment.splitlines())
    return (
        f"{head}/**:\n  ros__parameters:\n    gains:\n"
        f"      Ga: {gains.Ga!r}\n      ga: {gains.ga!r}\n"
    )


def load_atmd_gains(path: str | Path, names: Sequence[str]) -> tuple[PhaseGains, ...]:
    """Gains per ATMD from a parameter file with ``gains: {<name>: {Ga, ga}, ...}``. A file with one
    ``gains: {Ga, ga}`` pair is accepted for a single ATMD; the ``/**: ros__parameters:`` wrapper
    may be left out."""
    params = read_parameter_file(path, "gains file", bare=True)
    if set(params) == {"Ga", "ga"}:  # just the pair, no gains: key around it
        params = {"gains.Ga": params["Ga"], "gains.ga": params["ga"]}
    if len(names) == 1 and "gains.Ga" in params and "gains.ga" in params:
        params = {f"gains.{names[0]}.{g}": params[f"gains.{g}"] for g in ("Ga", "ga")}
    out = _list_gains(params, names, str(path))
    if out is None:
        raise ConfigError(f"{path}: gains.{names[0]}.Ga: missing key (no gains: block)")
    return out


def atmd_gains_parameter_file_text(names: Sequence[str], gains: Sequence[PhaseGains],
                                   comment: str = "") -> str:
    """A ROS 2 ``--params-file`` holding one ``(Ga, ga)`` per ATMD name (read back by
    :func:`load_atmd_gains` and by the list-form loader)."""
    if len(names) != len(gains):
        raise ConfigError(f"gains: {len(gains)} pairs for {len(names)} ATMDs")
    head = "".join(f"# {line}\n" for line in comment.splitlines())
    body = "".join(f"      {n}:\n        Ga: {g.Ga!r}\n        ga: {g.ga!r}\n"
                   for n, g in zip(names, gains, strict=True))
    return f"{head}/**:\n  ros__parameters:\n    gains:\n{body}"
