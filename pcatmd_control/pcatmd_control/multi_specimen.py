"""A specimen with any number of ATMDs, each on its own floor with its own filter and gains (the
list form ``specimen.atmds`` of :mod:`pcatmd_control.atmd_config`).

:class:`MultiSpecimen` is a :class:`~pcatmd_control.specimen.Specimen` (so every function that
takes one -- the design problem of Sec. 4.5, the matched LQR, the FRF cases -- takes it too) whose
:meth:`complete_model` puts each ATMD's own filter on its own floor (Eqs. 8-10 with m blocks).
``Specimen.filter`` and ``Specimen.atmd`` are the first ATMD's, as for one ATMD.

Gains of the list form, one pair per ATMD name (what ``pcatmd design`` writes for it)::

    gains:
      floor10: {Ga: ..., ga: ...}     # N·s/m, s (Eq. 12)
      floor9:  {Ga: ..., ga: ...}

The sections both forms share (``name``, ``sample_time_s``, ``building``, ``design``) are read by
the one-ATMD loader, so they are validated in exactly one place. Pure (no rclpy).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from .atmd_config import PREFIX as ATMDS_PREFIX
from .atmd_config import AtmdEntry, atmd_entries_from_parameters
from .building import BuildingWithAtmds
from .complete_model import CompleteModel, PhaseGains
from .errors import ConfigError
from .iir_filter import IirFilter
from .key_hints import closest, did_you_mean
from .specimen import (
    PREFIX,
    Specimen,
    check_number,
    check_sampling,
    read_parameter_file,
    specimen_from_parameters,
)

#: Stand-ins for the one-ATMD keys while the one-ATMD loader reads the shared sections; always
#: valid, and replaced by the list's ATMDs before anything is built.
_PLACEHOLDER_ATMD = {
    f"{PREFIX}.atmd.floor": 1,
    f"{PREFIX}.atmd.slider_mass_kg": 1.0,
    f"{PREFIX}.atmd.inertial_mass_kg": 0.0,
    f"{PREFIX}.atmd.stiffness_n_per_m": 0.0,
    f"{PREFIX}.atmd.damping_n_s_per_m": 0.0,
    f"{PREFIX}.filter.sos": [1.0, 0.0, 0.0, 1.0, 0.0, 0.0],
}


@dataclass(frozen=True)
class MultiSpecimen(Specimen):
    """A specimen with m >= 1 ATMDs (``system.atmds`` in the order of ``entries``; the model is
    built from ``system``, the entries give each ATMD's name, target mode and filter).

    Attributes:
        entries: the ATMDs of the config, each with its name, target mode and filter.
        atmd_gains: Eq. 12's ``(Ga, ga)`` per ATMD from the config's ``gains.<name>`` blocks, or None.
    """

    entries: tuple[AtmdEntry, ...] = ()
    atmd_gains: tuple[PhaseGains, ...] | None = None

    def __post_init__(self) -> None:
        parent = getattr(super(), "__post_init__", None)
        if parent is not None:
            parent()
        if not self.entries:
            raise ConfigError(f"{ATMDS_PREFIX}: at least one ATMD is needed")
        # Floors, not every parameter: a perturbed copy (dataclasses.replace with another
        # system, as the robustness checks make) keeps its entries' names, filters and modes.
        if tuple(e.atmd.floor for e in self.entries) != tuple(a.floor for a in self.system.atmds):
            raise ConfigError(f"{ATMDS_PREFIX}: the ATMDs of the system and of the entries stand on "
                              "different floors")
        if self.atmd_gains is not None and len(self.atmd_gains) != len(self.entries):
            raise ConfigError(f"gains: expected one (Ga, ga) per ATMD ({len(self.entries)}), "
                              f"got {len(self.atmd_gains)}")

    @property
    def n_atmds(self) -> int:
        return len(self.entries)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(e.name for e in self.entries)

    @property
    def floors(self) -> tuple[int, ...]:
        return tuple(e.atmd.floor for e in self.entries)

    @property
    def filters(self) -> tuple[IirFilter, ...]:
        return tuple(e.filter for e in self.entries)

    def complete_model(self) -> CompleteModel:
        """Eqs. 8-10 with each ATMD's own filter on its own floor's acceleration."""
        return CompleteModel.build(self.structure_model(), self.filters)

    def index(self, name: str) -> int:
        """Position of ATMD ``name`` in the specimen's order (ConfigError naming the ATMDs)."""
        if name not in self.names:
            raise ConfigError(f"atmd: {name!r} is not an ATMD of this config "
                              f"(ATMDs: {', '.join(self.names)})")
        return self.names.index(name)

    def atmd_view(self, name: str) -> Specimen:
        """ATMD ``name`` alone on the building, as a one-ATMD :class:`Specimen`: what that ATMD's
        node set (filter, controller, predictor) knows. Decentralised: its own floor, ATMD, filter
        and gains (``gains.<name>`` of the config, if any), nothing of the other ATMDs -- so its
        controller checks its gains on this model (Eq. 12 alone on the building)."""
        i = self.index(name)
        system = BuildingWithAtmds(self.system.building, (self.entries[i].atmd,))
        gains = None if self.atmd_gains is None else self.atmd_gains[i]
        return Specimen(name=f"{self.name} [{name}]", system=system, dt=self.dt,
                        filter=self.entries[i].filter, design=self.design, gains=gains, limits=self.limits)


def is_list_form(params: Mapping[str, Any]) -> bool:
    """Does the config use the list form (any ``specimen.atmds.*`` key)?"""
    head = ATMDS_PREFIX + "."
    return any(str(k).startswith(head) for k in params)


def multi_specimen_from_parameters(params: Mapping[str, Any]) -> MultiSpecimen:
    """Build a :class:`MultiSpecimen` from flat ROS parameters in the list form.

    Raises:
        ConfigError: both forms given, a bad key of either (named in full), bad gains.
    """
    both = sorted(k for k in params
                  if str(k).startswith((f"{PREFIX}.atmd.", f"{PREFIX}.filter.")))
    if both:
        raise ConfigError(f"{both[0]}: the config lists its ATMDs under {ATMDS_PREFIX} (each with "
                          "its own filter); give either that list or one specimen.atmd + "
                          "specimen.filter, not both")
    _refuse_unknown_atmd_keys(params)
    shared = {k: v for k, v in params.items()
              if not str(k).startswith((ATMDS_PREFIX + ".", "gains."))}
    shared.update(_PLACEHOLDER_ATMD)
    base = specimen_from_parameters(shared)
    building = base.system.building
    entries = atmd_entries_from_parameters(params, building, base.dt)
    system = BuildingWithAtmds(building, tuple(e.atmd for e in entries))
    check_sampling(system, base.dt, f"{PREFIX}.building", [f"{ATMDS_PREFIX}.{e.name}" for e in entries],
                   f"{PREFIX}.sample_time_s")
    return MultiSpecimen(
        name=base.name, system=system, dt=base.dt, filter=entries[0].filter, design=base.design,
        gains=None, entries=entries, atmd_gains=_list_gains(params, [e.name for e in entries]),
    )


#: Keys of one ATMD block of the list form (:mod:`pcatmd_control.atmd_config`).
_ATMD_KEYS = ("floor", "target_mode", "slider_mass_kg", "inertial_mass_kg", "stiffness_n_per_m",
              "damping_n_s_per_m", "filter.sos")


def _refuse_unknown_atmd_keys(params: Mapping[str, Any]) -> None:
    """A ``specimen.atmds.*`` key that nothing reads is refused (a misspelt optional key would
    silently fall back to its default), as the one-ATMD loader refuses its unknown keys."""
    from .atmd_config import atmd_names
    from .filter_config import _SPEC_KEYS

    names = atmd_names(params)
    known = {f"{ATMDS_PREFIX}.names"}
    for n in names:
        known |= {f"{ATMDS_PREFIX}.{n}.{k}" for k in _ATMD_KEYS}
        known |= {f"{ATMDS_PREFIX}.{n}.filter.design.{k}" for k in _SPEC_KEYS}
    head = ATMDS_PREFIX + "."
    unknown = sorted(k for k in params if str(k).startswith(head) and k not in known)
    if unknown:
        # A whole block under a name the list does not have: the name (or the list) is misspelt.
        # Suggesting the key under the misspelt listed name told the user to rename the block to
        # the typo ("did you mean specimen.atmds.flor9.damping_n_s_per_m?").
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


def load_multi_specimen(path: str | Path) -> MultiSpecimen:
    """Read a config of either form as a :class:`MultiSpecimen` (one ATMD: :func:`as_multi`)."""
    params = read_parameter_file(path)
    if is_list_form(params):
        return multi_specimen_from_parameters(params)
    return as_multi(specimen_from_parameters(params))


def as_multi(specimen: Specimen) -> MultiSpecimen:
    """``specimen`` as a :class:`MultiSpecimen` (itself if it is one). A one-ATMD specimen's ATMD is
    named ``floor<j>`` and taken as tuned to mode 1, and its ``gains`` become its one pair."""
    if isinstance(specimen, MultiSpecimen):
        return specimen
    if specimen.system.n_atmds != 1:
        raise ConfigError(f"atmd: a one-ATMD specimen was expected, got {specimen.system.n_atmds}")
    a = specimen.atmd
    entry = AtmdEntry(f"floor{a.floor}", a, 1, specimen.filter, False)
    fields = {f: getattr(specimen, f) for f in specimen.__dataclass_fields__}
    gains = None if specimen.gains is None else (specimen.gains,)
    return MultiSpecimen(**fields, entries=(entry,), atmd_gains=gains)


def with_gains(specimen: MultiSpecimen, gains: Sequence[PhaseGains]) -> MultiSpecimen:
    """The same specimen carrying ``gains`` (one pair per ATMD)."""
    return replace(specimen, atmd_gains=tuple(gains))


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
