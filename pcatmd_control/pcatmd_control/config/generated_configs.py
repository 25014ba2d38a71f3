"""Specimens made by rule, not measured: the tall uniform frames and the one-ATMD-per-floor
building that the scale benchmark (``pcatmd benchmark design``) designs. Pure (no rclpy).

``uniform_frame_parameters(n)``
    An n-storey uniform shear frame, 30 kg and 4e5 N/m per storey, 2 % modal damping in every
    mode, one PCA-ATMD on the roof of 2 % of the building's mass (split like the paper's
    device, Table 2: 1.40 : 3.73) tuned like Table 2 (frequency ratio 1.0, damping ratio 0.2 on
    md + mi) to mode 1 (:mod:`pcatmd_control.design.placement`), its filter designed for mode 1 by
    :mod:`pcatmd_control.filter.filter_design` (defaults), Sec. 4.5's weights with R scaled by the
    building's mass against the paper's 63.85 kg (as ``config/sadek_10storey.yaml`` scales it).
    ``config/uniform_30storey.yaml`` and ``config/uniform_60storey.yaml`` hold n = 30 and 60.
``sadek_atmd_per_floor_parameters(n)``
    The bundled Sadek et al. (1997) 10-storey building with n ATMDs in the list form on the n
    floors of largest mode-1 amplitude, all tuned to mode 1, sharing 2 % of the building's mass,
    each with its own force limit (an actuator accelerating its md + mi at 0.3 g, rounded down
    to 1000 N) and the stroke limit of ``config/sadek_10storey_3atmd.yaml``.
    ``config/sadek_10storey_10atmd.yaml`` holds n = 10.

:func:`config_text` writes either as a ROS 2 parameter file.
"""

from __future__ import annotations

import math
from typing import Any

import yaml

from pcatmd_control.design.placement import PAPER_SLIDER_FRACTION, place_atmds, tuned_atmds
from pcatmd_control.filter.filter_design import FilterSpec, design_filter_for_building
from pcatmd_control.model.building import Damping, ShearBuilding

DT = 0.005
STOREY_MASS_KG = 30.0
STOREY_STIFFNESS_N_PER_M = 4.0e5
DAMPING_RATIO = 0.02
MASS_RATIO = 0.02
#: The paper's building mass (Table 1: 16.97 + 12.95 + 33.93 kg) and control weight (Sec. 4.5).
PAPER_BUILDING_MASS_KG = 63.85
PAPER_R = 1.5e-4
G_M_S2 = 9.80665


def uniform_frame(n_storeys: int) -> ShearBuilding:
    """The bare uniform frame (module docstring)."""
    return ShearBuilding((STOREY_MASS_KG,) * n_storeys, (STOREY_STIFFNESS_N_PER_M,) * n_storeys,
                         Damping("modal", (DAMPING_RATIO,)))


def _building_tree(b: ShearBuilding) -> dict[str, Any]:
    return {"floor_masses_kg": [float(m) for m in b.floor_masses],
            "storey_stiffness_n_per_m": [float(k) for k in b.storey_stiffnesses],
            "damping_kind": b.damping.kind, "damping_ratios": [float(z) for z in b.damping.ratios]}


def uniform_frame_parameters(n_storeys: int) -> dict[str, Any]:
    """The nested parameter tree (``/**: ros__parameters:`` content) of the n-storey frame."""
    b = uniform_frame(n_storeys)
    total = float(sum(b.floor_masses))
    (atmd,) = tuned_atmds(b, place_atmds(b, 1), MASS_RATIO * total, PAPER_SLIDER_FRACTION)
    sos = design_filter_for_building(b, DT, FilterSpec(target_mode=1)).filter.sos
    return {"specimen": {
        "name": f"uniform {n_storeys}-storey shear frame (30 kg, 4e5 N/m per storey) + roof PCA-ATMD "
                "(2 % mass, mode 1)",
        "sample_time_s": DT,
        "building": _building_tree(b),
        "atmd": {"floor": int(atmd.floor), "slider_mass_kg": float(atmd.slider_mass),
                 "inertial_mass_kg": float(atmd.inertial_mass), "stiffness_n_per_m": float(atmd.stiffness),
                 "damping_n_s_per_m": float(atmd.damping)},
        "filter": {"sos": [float(v) for v in sos.reshape(-1)]},
        "design": {"control_weight_R": PAPER_R * PAPER_BUILDING_MASS_KG / total, "structure_weight": 0.5,
                   "max_spectral_radius": 0.99995},
    }}


def sadek_atmd_per_floor_parameters(n_atmds: int) -> dict[str, Any]:
    """The nested parameter tree of the bundled 10-storey building with ``n_atmds`` ATMDs."""
    from pcatmd_control.config.atmd_config import AtmdEntry, atmds_parameter_tree
    from pcatmd_control.config.bundled_buildings import load_bundled_building

    b = load_bundled_building("sadek_1997_10storey").building
    total = float(sum(b.floor_masses))
    placements = place_atmds(b, n_atmds)
    atmds = tuned_atmds(b, placements, MASS_RATIO * total, PAPER_SLIDER_FRACTION)
    filters = {}
    entries = []
    for p, a in zip(placements, atmds, strict=True):
        if p.target_mode not in filters:
            spec = FilterSpec(target_mode=p.target_mode)
            filters[p.target_mode] = design_filter_for_building(b, DT, spec).filter
        entries.append(AtmdEntry(f"floor{p.floor}", a, p.target_mode, filters[p.target_mode], False))
    force = math.floor(0.3 * G_M_S2 * atmds[0].moving_mass / 1000.0) * 1000.0
    return {"specimen": {
        "name": (f"Sadek et al. (1997) 10-storey shear building + {n_atmds} PCA-ATMDs (2 % mass in total, "
                 "mode 1)"),
        "sample_time_s": DT,
        "building": _building_tree(b),
        "atmds": atmds_parameter_tree(entries),
        "design": {"control_weight_R": 6.9e-09, "structure_weight": 0.5, "max_spectral_radius": 0.99995,
                   "response_limits": {"stroke_peak_m": 1.0, "force_peak_n": force, "peak_factor": 3.0,
                                       "ground_psd_m2_s3": 0.035}},
    }}


class _Dumper(yaml.SafeDumper):
    """Blocks for the mappings, one flow sequence per array (as the hand-written configs)."""


_Dumper.add_representer(list, lambda d, v: d.represent_sequence("tag:yaml.org,2002:seq", v, flow_style=True))


def config_text(tree: dict[str, Any], header: str) -> str:
    """``tree`` as a ROS 2 parameter file (``/**: ros__parameters:``), ``header`` as its comment."""
    body = yaml.dump({"/**": {"ros__parameters": tree}}, Dumper=_Dumper, sort_keys=False, width=110)
    return "".join(f"# {line}\n".replace("# \n", "#\n") for line in header.splitlines()) + body
