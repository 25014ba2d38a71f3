"""The design-level record suite: every FEMA P695 component, each at the stated Sa(T1)."""

from __future__ import annotations

import numpy as np
import pytest
from pcatmd_sim.ground_motions.library import load_record
from pcatmd_sim.ground_motions.records import G, RecordError
from pcatmd_sim.ground_motions.suite import scale_to_sa, spectral_acceleration, strong_motion_psd, suite_names


def test_the_far_field_set_has_its_22_records_in_two_components() -> None:
    names = suite_names("farfield")
    assert len(names) == 44 and len(set(names)) == 44
    assert names[:2] == ["fema:farfield:1:a", "fema:farfield:1:b"]


@pytest.mark.parametrize("period_s, sa_g", [(0.7, 0.5), (2.0, 0.3)])
def test_a_scaled_record_has_the_stated_sa_at_the_period(period_s: float, sa_g: float) -> None:
    gm = load_record("fema:farfield:3:a", dt=0.005)
    scaled = scale_to_sa(gm, period_s, sa_g)
    assert spectral_acceleration(scaled, period_s) == pytest.approx(sa_g * G, rel=1e-12)
    factor = scaled.provenance["scaling"]["factor"]
    assert scaled.accel[100] == pytest.approx(gm.accel[100] * factor, rel=1e-15)


@pytest.mark.parametrize("bad", ["nope", "near"])
def test_an_unknown_set_is_refused_naming_the_sets(bad: str) -> None:
    with pytest.raises(RecordError, match="farfield, nearfield_pulse, nearfield_no_pulse"):
        suite_names(bad)


@pytest.mark.parametrize("sa", [0.0, -1.0, float("nan"), float("inf")])
def test_a_non_positive_design_level_is_refused(sa: float) -> None:
    with pytest.raises(RecordError, match="--sa-g"):
        scale_to_sa(load_record("fema:farfield:3:a", dt=0.005), 1.0, sa)


def test_the_strong_motion_psd_of_white_noise_is_its_psd_and_scales_with_the_square() -> None:
    dt, g0 = 0.005, 0.04  # one-sided PSD (m²/s³): variance g0 / (2·dt) per sample
    rng = np.random.default_rng(3)
    a = rng.standard_normal(200_000) * np.sqrt(g0 / (2 * dt))
    got = strong_motion_psd(a, dt, (0.3, 0.8))
    assert got == pytest.approx(g0, rel=0.15)
    assert strong_motion_psd(3.0 * a, dt, (0.3, 0.8)) == pytest.approx(9.0 * got, rel=1e-9)
