"""Where to put N ATMDs of one total mass, and which mode to tune each to, from the mode shapes.

Two rules, both from the undamped modes of the bare frame (:meth:`ShearBuilding.modes`):

``first_mode`` (default)
    Every ATMD is tuned to mode 1, and they stand on the N floors where mode 1's shape is
    largest (for a shear building: the roof and the floors below it). Mode 1 carries most of the
    effective mass (80 % on the bundled 10-storey building), and the paper's filter structure can
    be designed for it on any shear building whose f2/f1 is above about 2.35
    (:mod:`pcatmd_control.filter.filter_design`).
``modes``
    ATMD i is tuned to the mode with the i-th largest effective modal mass (participation) and
    stands on the floor where that mode's |shape| is largest among the floors not yet taken (one
    ATMD per floor: each is a separate decentralised controller with its own accelerometer).
    Higher modes of a tall building sit closer together than 2.35x, so the paper's filter
    structure cannot be designed for them (the designer says so); this rule is for other filters.

Masses are split equally (same total moving mass for 1, 2, 3 ... ATMDs); each ATMD is tuned as
Table 2 tunes the paper's: a frequency ratio and a damping ratio on its own md + mi.
Units: kg, Hz.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pcatmd_control.errors import ConfigError
from pcatmd_control.model.building import Atmd, ShearBuilding

STRATEGIES = ("first_mode", "modes")

#: Table 2's split of the paper's moving mass: md = 1.40 kg slider, mi = 3.73 kg rotating parts.
PAPER_SLIDER_FRACTION = 1.40 / (1.40 + 3.73)


@dataclass(frozen=True)
class Placement:
    """One ATMD's place and target.

    Attributes:
        floor: floor it stands on (1 = first, N = roof).
        target_mode: mode it is tuned to (1-based).
        frequency_hz: that mode's natural frequency (Hz).
        amplitude: |shape| of the target mode at ``floor``, the shape scaled to max |shape| = 1.
        participation_pct: the target mode's effective modal mass, % of the total mass.
    """

    floor: int
    target_mode: int
    frequency_hz: float
    amplitude: float
    participation_pct: float


def mode_shapes(building: ShearBuilding) -> tuple[np.ndarray, np.ndarray]:
    """``(frequencies_hz, shapes)``: ``shapes[floor - 1, mode - 1]`` scaled to max |·| = 1 per mode."""
    omega, phi = building.modes()
    shapes = phi[::-1, :]  # building.modes() is top floor first; rows here are floor 1..N
    shapes = shapes / np.max(np.abs(shapes), axis=0)
    return omega / (2.0 * np.pi), shapes


def place_atmds(building: ShearBuilding, n_atmds: int,
                strategy: str = "first_mode") -> tuple[Placement, ...]:
    """Floors and target modes for ``n_atmds`` ATMDs by ``strategy`` (module docstring).

    Ties in amplitude (within 1e-9) go to the higher floor. Deterministic.

    Raises:
        ConfigError: ``n_atmds`` not in 1..N, or an unknown strategy.
    """
    n_floors = building.n_floors
    if isinstance(n_atmds, bool) or not isinstance(n_atmds, int | np.integer) or not 1 <= n_atmds <= n_floors:
        raise ConfigError(
            f"placement: number of ATMDs must be an integer in 1..{n_floors}, got {n_atmds!r}")
    if strategy not in STRATEGIES:
        raise ConfigError(f"placement: strategy must be one of {', '.join(STRATEGIES)}, got {strategy!r}")
    freqs, shapes = mode_shapes(building)
    part = building.modal_participation_pct()
    if strategy == "first_mode":
        modes = [1] * n_atmds
    else:
        order = sorted(range(n_floors), key=lambda j: (-part[j], j))
        modes = [j + 1 for j in order[:n_atmds]]
    taken: set[int] = set()
    out = []
    for mode in modes:
        amp = np.abs(shapes[:, mode - 1])
        free = [f for f in range(1, n_floors + 1) if f not in taken]
        # Largest amplitude first; on a tie the higher floor.
        floor = max(free, key=lambda f: (round(float(amp[f - 1]), 9), f))
        taken.add(floor)
        out.append(Placement(floor, mode, float(freqs[mode - 1]), float(amp[floor - 1]),
                             float(part[mode - 1])))
    return tuple(out)


def tuned_atmds(
    building: ShearBuilding,
    placements: tuple[Placement, ...],
    total_moving_mass_kg: float,
    slider_fraction: float = PAPER_SLIDER_FRACTION,
    frequency_ratio: float = 1.0,
    damping_ratio: float = 0.2,
) -> tuple[Atmd, ...]:
    """ATMDs for ``placements``, sharing ``total_moving_mass_kg`` (md + mi, kg) equally.

    Each has ``md = slider_fraction·m``, ``mi = (1 - slider_fraction)·m`` and its virtual spring and
    damper tuned to ``frequency_ratio`` × its target mode's frequency with ``damping_ratio`` on
    md + mi (Table 2: 1.0 and 0.2).

    Raises:
        ConfigError: a mass, fraction or ratio out of range (names it).
    """
    if not placements:
        raise ConfigError("placement: no ATMDs to tune")
    if not (np.isfinite(total_moving_mass_kg) and total_moving_mass_kg > 0):
        raise ConfigError(f"placement: total moving mass must be > 0 kg, got {total_moving_mass_kg}")
    if not 0 < slider_fraction <= 1:
        raise ConfigError(f"placement: slider fraction must be in (0, 1], got {slider_fraction}")
    if not (np.isfinite(frequency_ratio) and frequency_ratio > 0):
        raise ConfigError(f"placement: frequency ratio must be > 0, got {frequency_ratio}")
    if not (np.isfinite(damping_ratio) and damping_ratio >= 0):
        raise ConfigError(f"placement: damping ratio must be >= 0, got {damping_ratio}")
    if len({p.floor for p in placements}) != len(placements):
        raise ConfigError("placement: two ATMDs on one floor")
    n_floors = building.n_floors
    m = total_moving_mass_kg / len(placements)
    out = []
    for p in placements:
        if not 1 <= p.floor <= n_floors:
            raise ConfigError(f"placement: floor {p.floor} not in 1..{n_floors}")
        out.append(Atmd.tuned(p.floor, slider_fraction * m, (1.0 - slider_fraction) * m,
                              frequency_ratio * p.frequency_hz, damping_ratio))
    return tuple(out)


def paper_mass_ratio(building: ShearBuilding, floor: int, slider_mass_kg: float, mode: int = 1) -> float:
    """The ATMD mass ratio on the paper's definition (Table 2's 3.54 %): the slider mass md over the
    modal mass of its target mode with the shape normalised to 1 at the ATMD's floor,
    ``μ = md / (φᵀ·m_s·φ)`` with ``φ(floor) = 1`` (= ``md·φ̂(floor)²`` for the mass-normalised φ̂).
    Only md counts: the rotating inertia mi absorbs nothing (it adds to the device's inertia, not to
    the tuned mass). The paper's specimen: 1.40 kg on floor 3, mode 1 -> 0.03545. Unitless.

    Raises:
        ConfigError: a floor or mode outside the building, or a node of the mode at that floor.
    """
    n = building.n_floors
    if not 1 <= floor <= n or not 1 <= mode <= n:
        raise ConfigError(f"mass ratio: floor {floor} and mode {mode} must be in 1..{n}")
    _, phi = building.modes()
    amp = float(phi[n - floor, mode - 1])  # rows top floor first, phi mass-normalised
    if abs(amp) < 1e-12 * float(np.max(np.abs(phi[:, mode - 1]))):
        raise ConfigError(f"mass ratio: mode {mode} has a node at floor {floor} (no modal mass there)")
    return float(slider_mass_kg) * amp * amp
