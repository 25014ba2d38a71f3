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
``sadek_atmd_per_floor_parameters(n, strategy)``
    The bundled Sadek et al. (1997) 10-storey building with n building-scale ATMDs
    (:func:`tall_devices`) in the list form, placed by :func:`pcatmd_control.design.placement.place_atmds`
    (``first_mode``: the n floors of largest mode-1 amplitude, all tuned to mode 1; ``modes``:
    ATMD i on mode i), each with its hardware limits (``limits``: stroke 1 m, motor force = an
    actuator accelerating its md + mi at 1 g, rounded down to 1000 N) and the same limits as
    constraints of the design (``design.response_limits``: stroke and the motor's whole force).
    ``config/sadek_10storey_{2,3,10}atmd.yaml`` hold n = 2, 3, 10 (first_mode),
    ``config/sadek_10storey_modes12.yaml`` n = 2 (modes).

The building-scale device (:func:`tall_devices`): the paper's specimen moves 1.40 kg of slider
with 3.73 kg of rotating inertia (a small ball screw, Table 2); scaled by mass, the 10-storey
building's ATMD carried 20.1 t of rotating inertia for 7.6 t of slider, which absorbs nothing
(REFERENCE §9). A building's ATMD is driven by a linear actuator (hydraulic, or a linear motor /
rack and pinion) whose moving parts are mostly the mass itself: here ``mi = 0.05·md`` (the drive's
rotor and pinion referred to the slider; an engineering estimate, no published figure for this
building), tuned by Warburton's closed form (:func:`tall_devices`). The slider mass gives the
paper's mass ratio on the paper's definition
(:func:`pcatmd_control.design.placement.paper_mass_ratio`: md over the roof-normalised modal mass of
mode 1; Table 2: 3.54 %): md = 0.0354 · 600.5 t = 21.3 t in all, 1.5 % of the building's mass.

:func:`config_text` writes either as a ROS 2 parameter file.
"""

from __future__ import annotations

import math
from typing import Any

import yaml

from pcatmd_control.design.placement import PAPER_SLIDER_FRACTION, paper_mass_ratio, place_atmds, tuned_atmds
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


#: The tall building's ATMDs (module docstring): the paper's mass ratio on its own definition
#: (Table 2, md over the roof-normalised modal mass of mode 1), the drive's inertia per slider mass,
#: the stroke (m) and the acceleration (g) the actuator can give its md + mi. The motor makes the
#: virtual spring: at full stroke on mode 1 (0.50 Hz) that alone is (2π·0.5)²·1 m = 9.9 m/s² ≈ 1 g
#: of the moving mass, so a smaller motor could not hold its own spring at full stroke (with 0.3 g
#: the design under the stated excitation was infeasible: the passive device's RMS motor force was
#: above the limit).
TALL_MASS_RATIO = 0.0354
TALL_INERTIA_PER_SLIDER = 0.05
TALL_STROKE_M = 1.0
TALL_ACTUATOR_G = 1.0


def tall_devices(building: ShearBuilding, placements: tuple[Any, ...]) -> tuple[Any, ...]:
    """Building-scale ATMDs for ``placements`` (module docstring): md in all = TALL_MASS_RATIO ×
    the roof-normalised modal mass of mode 1 (kg), shared equally, ``mi = 0.05·md``, each tuned to
    its target mode by Warburton's closed form
    (:func:`pcatmd_control.design.passive_tuning.warburton_optimum`) on its own mass ratio
    (:func:`pcatmd_control.design.placement.paper_mass_ratio` at its floor and mode).

    Not Table 2's frequency ratio 1.0 and damping ratio 0.2: that tuning is about ten times
    over-damped for a device whose mass absorbs (docs/baselines.md, the tall baselines),
    and with it the gain design finds J lowest at Ga = 0 (negative velocity feedback would undo
    the excess damping), so it has no positive gains to give."""
    from pcatmd_control.design.passive_tuning import warburton_optimum
    from pcatmd_control.model.building import Atmd

    md_total = TALL_MASS_RATIO / paper_mass_ratio(building, building.n_floors, 1.0, 1)
    md = md_total / len(placements)
    f = building.natural_frequencies_hz()
    out = []
    for p in placements:
        w = warburton_optimum(paper_mass_ratio(building, p.floor, md, p.target_mode))
        out.append(Atmd.tuned(p.floor, md, TALL_INERTIA_PER_SLIDER * md,
                              w.frequency_ratio * float(f[p.target_mode - 1]), w.damping_ratio))
    return tuple(out)


#: Half-width of :func:`mode_band_pass`: its band edges are the mode's frequency ÷ and × this.
BAND_PASS_HALF_WIDTH = 1.3


def mode_band_pass(building: ShearBuilding, dt: float, mode: int) -> Any:
    """A filter for an ATMD tuned to a higher mode: a 2nd-order Butterworth band-pass (one section)
    with edges f_mode / 1.3 and f_mode · 1.3 (Hz), so the mode passes with gain 1 and 0° phase
    (the band-pass's centre, the ``≈ 0 rad`` of Sec. 4.4) and the modes below and above are
    attenuated. The paper's HP × LP shape cannot serve mode 2 of a tall shear building: it needs
    the next mode about 2.35× higher (:mod:`pcatmd_control.filter.filter_design`), the 10-storey
    building's mode 3 is 1.62× above its mode 2."""
    from scipy.signal import butter

    from pcatmd_control.filter.iir_filter import IirFilter

    f = float(building.natural_frequencies_hz()[mode - 1])
    sos = butter(1, [f / BAND_PASS_HALF_WIDTH, f * BAND_PASS_HALF_WIDTH], "bandpass", fs=1.0 / dt,
                 output="sos")
    return IirFilter([float(v) for v in sos.reshape(-1)])


def tall_force_limit_n(atmd: Any) -> float:
    """The motor force limit of a tall device (N): TALL_ACTUATOR_G on its md + mi, rounded down to
    1000 N."""
    return math.floor(TALL_ACTUATOR_G * G_M_S2 * atmd.moving_mass / 1000.0) * 1000.0


def sadek_atmd_per_floor_parameters(n_atmds: int, strategy: str = "first_mode") -> dict[str, Any]:
    """The nested parameter tree of the bundled 10-storey building with ``n_atmds`` ATMDs placed by
    ``strategy`` (:func:`pcatmd_control.design.placement.place_atmds`), module docstring."""
    from pcatmd_control.config.atmd_config import AtmdEntry, atmds_parameter_tree
    from pcatmd_control.config.bundled_buildings import load_bundled_building

    b = load_bundled_building("sadek_1997_10storey").building
    placements = place_atmds(b, n_atmds, strategy)
    atmds = tall_devices(b, placements)
    filters = {}
    entries = []
    for p, a in zip(placements, atmds, strict=True):
        if p.target_mode not in filters:
            filters[p.target_mode] = (design_filter_for_building(b, DT, FilterSpec(target_mode=1)).filter
                                      if p.target_mode == 1 else mode_band_pass(b, DT, p.target_mode))
        entries.append(AtmdEntry(f"floor{p.floor}", a, p.target_mode, filters[p.target_mode], False))
    force = tall_force_limit_n(atmds[0])
    tree = atmds_parameter_tree(entries)
    for e in entries:
        tree[e.name]["limits"] = {"stroke_m": TALL_STROKE_M, "motor_force_n": force}
    modes = sorted({p.target_mode for p in placements})
    on = "mode 1" if modes == [1] else "modes " + ", ".join(str(m) for m in modes)
    return {"specimen": {
        "name": (f"Sadek et al. (1997) 10-storey shear building + {n_atmds} PCA-ATMDs "
                 f"(mass ratio {100 * TALL_MASS_RATIO:.2f} % on the paper's definition, {on})"),
        "sample_time_s": DT,
        "building": _building_tree(b),
        "atmds": tree,
        "design": {"control_weight_R": 6.9e-09, "structure_weight": 0.5, "max_spectral_radius": 0.99995,
                   "response_limits": {"stroke_peak_m": TALL_STROKE_M, "motor_force_peak_n": force,
                                       "peak_factor": 3.0, "ground_psd_m2_s3": 0.035}},
    }}


class _Dumper(yaml.SafeDumper):
    """Blocks for the mappings, one flow sequence per array (as the hand-written configs)."""


_Dumper.add_representer(list, lambda d, v: d.represent_sequence("tag:yaml.org,2002:seq", v, flow_style=True))


def config_text(tree: dict[str, Any], header: str) -> str:
    """``tree`` as a ROS 2 parameter file (``/**: ros__parameters:``), ``header`` as its comment."""
    body = yaml.dump({"/**": {"ros__parameters": tree}}, Dumper=_Dumper, sort_keys=False, width=110)
    return "".join(f"# {line}\n".replace("# \n", "#\n") for line in header.splitlines()) + body
