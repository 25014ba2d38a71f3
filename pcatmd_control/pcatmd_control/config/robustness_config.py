"""The ``design.robustness`` section of a specimen file: the margins a default design keeps.

Self-contained (imports nothing from the model): :func:`robustness_from_parameters` reads the
flat ROS parameters (``specimen.design.robustness.*``) and every problem is a
:class:`ConfigError` naming the key. Defaults: Ga stable when scaled over [0, 2]
(a 6 dB gain margin), ga over [0, 1.25]; every storey stiffness and floor mass ±10 %, the ATMD's
kd and cd ±10 %, its mass (slider md and inertial mi together) ±5 %; the sampled loop stable with
the command held 0, 1 or 2 extra samples (:mod:`pcatmd_control.law.command_delay`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from pcatmd_control.errors import ConfigError

SECTION = "design.robustness"
#: Largest ``command_delay_samples`` (samples): a longer hold is a stopped controller, not a delay.
MAX_COMMAND_DELAY_SAMPLES = 10


@dataclass(frozen=True)
class RobustnessSpec:
    """What the robust design must keep stable, and how the error set is checked.

    Attributes:
        Ga_scale: k_Ga: stable for Ga scaled by every s in [0, k_Ga], ga fixed (>= 1).
        ga_scale: k_ga: stable for ga scaled by every s in [0, k_ga], Ga fixed (>= 1).
        storey_stiffness_pct, floor_mass_pct: ± % on each storey stiffness / floor mass,
            independently per storey / floor.
        atmd_stiffness_pct, atmd_damping_pct: ± % on each ATMD's kd / cd.
        atmd_mass_pct: ± % on each ATMD's mass (md and mi scaled by one factor).
        max_corners: corners of the error box checked (all of them when 2^p is not larger,
            else this many distinct random corners).
        random_samples: uniform random models checked besides the corners.
        seed: seed of the random corners and samples (the check set is reproducible).
        command_delay_samples: D: the sampled closed loop (structure, filter, the loop the nodes
            run) stays within the spectral-radius limit with the command held for every d = 0..D
            extra samples (a real-time deadline miss holds the previous command;
            :mod:`pcatmd_control.law.command_delay`). 0..10.
    """

    Ga_scale: float = 2.0
    ga_scale: float = 1.25
    storey_stiffness_pct: float = 10.0
    floor_mass_pct: float = 10.0
    atmd_stiffness_pct: float = 10.0
    atmd_damping_pct: float = 10.0
    atmd_mass_pct: float = 5.0
    max_corners: int = 512
    random_samples: int = 128
    seed: int = 0
    command_delay_samples: int = 2

    def __post_init__(self) -> None:
        for name in ("Ga_scale", "ga_scale"):
            v = getattr(self, name)
            if not (math.isfinite(v) and 1.0 <= v <= 100.0):
                raise ConfigError(f"{SECTION}.{name}: must be a number in [1, 100], got {v!r}")
        for name in ("storey_stiffness_pct", "floor_mass_pct", "atmd_stiffness_pct", "atmd_damping_pct",
                     "atmd_mass_pct"):
            v = getattr(self, name)
            if not (math.isfinite(v) and 0.0 <= v < 100.0):
                raise ConfigError(f"{SECTION}.{name}: must be a percentage in [0, 100), got {v!r}")
        for name, lo in (("max_corners", 0), ("random_samples", 0), ("seed", 0)):
            v = getattr(self, name)
            if not v >= lo:
                raise ConfigError(f"{SECTION}.{name}: must be an integer >= {lo}, got {v!r}")
        d = self.command_delay_samples
        if isinstance(d, bool) or not isinstance(d, int) or not 0 <= d <= MAX_COMMAND_DELAY_SAMPLES:
            raise ConfigError(f"{SECTION}.command_delay_samples: must be a whole number of samples in "
                              f"0..{MAX_COMMAND_DELAY_SAMPLES}, got {d!r}")
        if self.max_corners + self.random_samples > 100_000:
            raise ConfigError(f"{SECTION}: max_corners + random_samples must be <= 100000 "
                              "(each is one model)")

    def as_dict(self) -> dict[str, float | int]:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


def finite_number(value: Any, key: str) -> float:
    """``value`` as a finite float (a bool is not a number), or ConfigError naming ``key``."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError(f"{key}: expected a number, got {value!r}")
    out = float(value)
    if not math.isfinite(out):
        raise ConfigError(f"{key}: expected a finite number, got {value!r}")
    return out


def _int(value: Any, key: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int | float) or not float(value).is_integer():
        raise ConfigError(f"{key}: expected a whole number, got {value!r}")
    return int(value)


def robustness_from_parameters(params: Mapping[str, Any], prefix: str = "specimen") -> RobustnessSpec:
    """``specimen.design.robustness.*`` -> :class:`RobustnessSpec` (defaults for missing keys).

    Raises:
        ConfigError: an unknown key under the section, a non-number, or a value out of range;
            the message names the key as written in the file.
    """
    head = f"{prefix}.{SECTION}."
    fields = RobustnessSpec.__dataclass_fields__
    kwargs: dict[str, Any] = {}
    for key, value in params.items():
        if not key.startswith(head):
            continue
        name = key[len(head):]
        if name not in fields:
            raise ConfigError(f"{key}: unknown key (expected one of {', '.join(fields)})")
        kwargs[name] = _int(value, key) if fields[name].type == "int" else finite_number(value, key)
    try:
        return RobustnessSpec(**kwargs)
    except ConfigError as err:
        raise ConfigError(f"{prefix}.{err}") from None
