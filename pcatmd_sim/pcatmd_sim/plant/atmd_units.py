"""Several ATMDs on different modes: the response of each mode (spillover) and the cost of one
unit failed. Pure (no rclpy), SI units.

* **Modal response.** With the bare frame's undamped modes φ (mass-normalised, φᵀ·m_s·φ = I,
  :meth:`pcatmd_control.model.building.ShearBuilding.modes`) the floor displacements x (m) are
  ``x = Σ_k φ_k·q_k``, so the modal coordinate of mode k is ``q_k = φ_kᵀ·m_s·x`` (m·kg^½). The
  RMS of q_k under a record, controlled against uncontrolled, is how much of mode k a set of
  ATMDs takes out; a unit tuned to mode 1 that raises mode 2's RMS spills over into it.
* **A failed unit** (:func:`failed_gains`): its controller is passive, ``u_i = 0`` -- the safe
  state its interlock trips to (:mod:`pcatmd_control.law.interlock`) and what a killed controller
  leaves (the plant holds the passive TMD: the motor still makes the virtual spring and damper).
  ``pcatmd simulate --fail-unit NAME`` runs it; the cost is the roof RL2 lost against all units
  active. A unit *locked* (:func:`with_unit_locked`, ``--fail-unit NAME --locked``): its slider
  held to its floor (a seized screw or a brake), md riding on the floor, mi still -- the building
  with the other units only, as the uncontrolled reference locks every slider.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from pcatmd_control.errors import ConfigError
from pcatmd_control.model.complete_model import PhaseGains

#: Eq. 12's gains of a unit whose controller has failed: u = 0, the passive TMD.
PASSIVE_GAINS = PhaseGains(Ga=0.0, ga=0.0)


def failed_gains(gains: Sequence[PhaseGains], names: Sequence[str], failed: str) -> tuple[PhaseGains, ...]:
    """``gains`` with unit ``failed`` passive (:data:`PASSIVE_GAINS`); ConfigError naming the
    units when ``failed`` is not one of ``names``."""
    if failed not in names:
        raise ConfigError(f"--fail-unit: {failed!r} is not an ATMD of this config "
                          f"(ATMDs: {', '.join(names)})")
    return tuple(PASSIVE_GAINS if n == failed else g for n, g in zip(names, gains, strict=True))


def modal_coordinates(floor_disp: np.ndarray, building: Any) -> np.ndarray:
    """``(n, N)`` modal coordinates ``q_k = φ_kᵀ·m_s·x`` of floor displacements ``(n, N)`` (m,
    columns floor 1..N as :class:`pcatmd_sim.plant.offline.Response` holds them); column k is
    mode k + 1."""
    x = np.asarray(floor_disp, dtype=float)
    if x.ndim != 2 or x.shape[1] != building.n_floors:
        raise ConfigError(f"floor_disp: expected (samples, {building.n_floors}), got {x.shape}")
    _, phi = building.modes()  # rows top floor first
    ms = building.mass_matrix()
    return x[:, ::-1] @ (ms @ phi)


def modal_rms_ratio(resp: Any, unc: Any, building: Any, modes: int = 3) -> list[float]:
    """RMS of each of the first ``modes`` modal coordinates, controlled over uncontrolled (1 = no
    change, < 1 = reduced, > 1 = amplified: spillover)."""
    q, q0 = modal_coordinates(resp.floor_disp, building), modal_coordinates(unc.floor_disp, building)
    r = np.sqrt(np.mean(q[:, :modes] ** 2, axis=0)) / np.sqrt(np.mean(q0[:, :modes] ** 2, axis=0))
    return [float(v) for v in r]


def with_unit_locked(specimen: Any, gains: Sequence[PhaseGains],
                     locked: str) -> tuple[Any, tuple[PhaseGains, ...]]:
    """(the specimen without ATMD ``locked``, its md added to its floor; the gains of the others).
    The uncontrolled reference of the result is the original's (every slider locked)."""
    from dataclasses import replace

    from pcatmd_control.model.building import BuildingWithAtmds

    i = specimen.index(locked)
    if specimen.n_atmds < 2:
        raise ConfigError(f"--locked: {locked!r} is the only ATMD; locked, it is the uncontrolled case")
    a = specimen.system.atmds[i]
    building = specimen.system.building.with_top_mass_added(a.floor, a.slider_mass)
    keep = [j for j in range(specimen.n_atmds) if j != i]
    system = BuildingWithAtmds(building, tuple(specimen.system.atmds[j] for j in keep))
    limits = specimen.atmd_limits
    out = replace(specimen, system=system, listed=tuple(specimen.entries[j] for j in keep),
                  listed_gains=None, listed_limits=tuple(limits[j] for j in keep),
                  name=f"{specimen.name} [{locked} locked]")
    return out, tuple(gains[j] for j in keep)
