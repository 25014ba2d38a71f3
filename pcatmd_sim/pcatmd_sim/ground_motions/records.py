"""The ground-motion value type shared by the library, the simulator and the ROS shaking table."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from pcatmd_control.errors import PcatmdError

#: standard gravity, m/s² (the unit "g" of the PEER files).
G = 9.80665
#: 1 gal = 1 cm/s² = 0.01 m/s².
GAL = 0.01


class RecordError(PcatmdError):
    """A ground-motion file or record request is missing, malformed or out of range."""


@dataclass(frozen=True, eq=False)  # eq on arrays is ambiguous: compare .accel yourself
class GroundMotion:
    """A uniformly sampled table (ground) acceleration.

    Attributes:
        name: key of the record, e.g. ``"el_centro"``.
        accel: acceleration samples, m/s² (float64, 1-D, finite).
        dt: sampling interval, s (> 0).
        substitute_for: the paper record this one stands in for (with the reason it had to), or
            ``None`` when the record is the paper's own (El Centro) or not tied to the paper.
        provenance: where the data came from: source package and version, original file,
            event, station, component, units, original dt, licence, site class, processing and
            scaling applied.
    """

    name: str
    accel: np.ndarray
    dt: float
    substitute_for: str | None = None
    provenance: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        a = np.asarray(self.accel, dtype=float)
        if a.ndim != 1 or a.size < 2:
            raise RecordError(
                f"{self.name}: accel must be a 1-D array of at least 2 samples, got shape {a.shape}"
            )
        if not np.all(np.isfinite(a)):
            raise RecordError(f"{self.name}: accel contains NaN or infinite values")
        if not (np.isfinite(self.dt) and self.dt > 0):
            raise RecordError(f"{self.name}: dt must be a positive number of seconds, got {self.dt!r}")
        a = a.copy()
        a.setflags(write=False)
        object.__setattr__(self, "accel", a)
        object.__setattr__(self, "dt", float(self.dt))

    @property
    def t(self) -> np.ndarray:
        """Sample times, s (starting at 0)."""
        return np.arange(self.accel.size) * self.dt

    @property
    def pga(self) -> float:
        """Peak ground acceleration max|a|, m/s²."""
        return float(np.max(np.abs(self.accel)))

    @property
    def pga_gal(self) -> float:
        """Peak ground acceleration, gal (cm/s²)."""
        return self.pga / GAL

    @property
    def pga_g(self) -> float:
        """Peak ground acceleration in g (9.80665 m/s²)."""
        return self.pga / G

    @property
    def duration(self) -> float:
        """Record length (n − 1)·dt, s."""
        return (self.accel.size - 1) * self.dt

    @property
    def fs(self) -> float:
        """Sampling rate, Hz."""
        return 1.0 / self.dt
