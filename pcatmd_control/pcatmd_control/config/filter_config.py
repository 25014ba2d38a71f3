"""Where a specimen's filter comes from when its config gives none: the hook between the config
loader (:mod:`pcatmd_control.config.specimen`), ``pcatmd design --design-filter`` and the designer
(:mod:`pcatmd_control.filter.filter_design`).

Config keys (all optional), under ``specimen.filter.design.`` for the one-ATMD form and under
``specimen.atmds.<name>.filter.design.`` for each ATMD of the multi-ATMD form
(:mod:`pcatmd_control.config.atmd_config`)::

    target_mode: 1                 # mode the ATMD is tuned to
    phase_target_deg: 2.958        # phase at the target mode (default: the printed filter's)
    next_phase_target_deg: -351.38 # unwrapped phase at the next mode (default: the printed filter's)
    phase_tolerance_deg: 10.0
    max_higher_mode_gain: 0.05

Pure (numpy/scipy, no rclpy); runs once when a config is loaded, never per sample.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

from pcatmd_control.errors import ConfigError
from pcatmd_control.filter.filter_design import FilterDesign, FilterSpec, design_filter_for_building
from pcatmd_control.model.building import ShearBuilding

if TYPE_CHECKING:
    from pcatmd_control.config.specimen import Specimen

#: Keys of :class:`FilterSpec` a config may set, with the type each must have.
SPEC_KEYS = {
    "target_mode": int,
    "phase_target_deg": float,
    "next_phase_target_deg": float,
    "phase_tolerance_deg": float,
    "max_higher_mode_gain": float,
}


def filter_spec_from_parameters(params: Mapping[str, Any], prefix: str = "specimen.filter.design",
                                target_mode: int | None = None) -> FilterSpec:
    """:class:`FilterSpec` from flat ROS parameters ``<prefix>.<key>`` (defaults for absent keys).

    ``target_mode`` (e.g. from the ATMD's own entry) is used when ``<prefix>.target_mode`` is absent.

    Raises:
        ConfigError: a key has the wrong type or range (names the full key).
    """
    values: dict[str, Any] = {}
    if target_mode is not None:
        values["target_mode"] = target_mode
    for key, kind in SPEC_KEYS.items():
        full = f"{prefix}.{key}"
        if full not in params:
            continue
        raw = params[full]
        if kind is int:
            if isinstance(raw, bool) or not isinstance(raw, int | float) or not float(raw).is_integer():
                raise ConfigError(f"{full}: expected a whole mode number, got {raw!r}")
            values[key] = int(raw)
        else:
            if isinstance(raw, bool) or not isinstance(raw, int | float) or not math.isfinite(float(raw)):
                raise ConfigError(f"{full}: expected a finite number, got {raw!r}")
            values[key] = float(raw)
    try:
        return FilterSpec(**values)
    except ConfigError as err:
        raise ConfigError(f"{prefix}: {err}") from None


def designed_filter_from_parameters(params: Mapping[str, Any], building: ShearBuilding, dt: float,
                                    prefix: str = "specimen.filter.design",
                                    target_mode: int | None = None) -> FilterDesign:
    """The filter a config without ``filter.sos`` gets: designed for ``building`` at ``dt`` (s).

    This is the loader's hook: :func:`pcatmd_control.config.specimen.specimen_from_parameters` calls it
    when neither ``filter.sos`` nor ``filter.numerator``/``denominator`` is given.

    Raises:
        FilterDesignError: the building's modes do not admit a filter of the paper's structure.
    """
    return design_filter_for_building(building, dt, filter_spec_from_parameters(params, prefix, target_mode))


def specimen_with_designed_filter(specimen: Specimen,
                                  spec: FilterSpec | None = None) -> tuple[Specimen, FilterDesign]:
    """``pcatmd design --design-filter``: the same specimen with its filter replaced by one designed
    for its bare frame's modes (each ATMD gets the same design: one target mode)."""
    design = design_filter_for_building(specimen.system.building, specimen.dt, spec)
    return dataclasses.replace(specimen, filter=design.filter), design


def filter_mismatch_note(specimen: Specimen) -> str:
    """Why the specimen's filter may be the cause of a failed design, or "": the filter (Eqs. 6-7)
    must pass the mode the ATMD is tuned to (the first), and a given ``filter.sos`` is a filter for
    one sample time -- at another ``sample_time_s`` the same coefficients pass other frequencies
    (the paper's filter, written for 200 Hz, peaks at 0.38 Hz at 50 Hz). A first mode more than
    6 dB below the filter's peak gain is named."""
    import numpy as np

    f1 = float(specimen.system.building.natural_frequencies_hz()[0])
    nyq = 0.5 / specimen.dt
    grid = np.geomspace(min(f1, nyq) / 100, 0.999 * nyq, 2000)
    mag = np.abs(specimen.filter.frequency_response(np.r_[f1, grid], specimen.dt))
    peak = float(np.max(mag[1:]))
    if not (peak > 0 and mag[0] < 0.5 * peak):
        return ""
    f_peak = float(grid[int(np.argmax(mag[1:]))])
    return (f"; the filter passes {f_peak:.3g} Hz most and the first mode ({f1:.4g} Hz) at "
            f"{100 * mag[0] / peak:.2g} % of that at sample_time_s = {specimen.dt:g} s: a filter.sos "
            "written for another sample time? Leave specimen.filter out to have one designed for this "
            "building and sample time (docs/filter_design.md)")
