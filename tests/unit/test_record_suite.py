"""The design-level record suite: every FEMA P695 component, each at the stated Sa(T1)."""

from __future__ import annotations

import pytest
from pcatmd_sim.ground_motions.library import load_record
from pcatmd_sim.ground_motions.records import G, RecordError
from pcatmd_sim.ground_motions.suite import scale_to_sa, spectral_acceleration, suite_names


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
