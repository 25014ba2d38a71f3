"""The restored Table 3 filter (REFERENCE §3): sections, Table 3 digits, feed-through form."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pcatmd_control.design.stability import CompanionFilter
from pcatmd_control.errors import UnstableError
from pcatmd_control.filter.iir_filter import (
    PAPER_B0,
    TABLE3_A,
    TABLE3_B,
    IirFilter,
    companion_state_space,
    section_pole_radii,
)
from pcatmd_control.model.complete_model import PAPER_GAINS, CompleteModel


def _printed_tolerance(value: float, decimals_in_mantissa: int | None = None,
                       decimals: int | None = None) -> float:
    """Half a unit in the last printed digit."""
    if decimals is not None:
        return 0.5 * 10.0**-decimals
    exp = math.floor(math.log10(abs(value)))
    return 0.5 * 10.0 ** (exp - decimals_in_mantissa)


def test_all_sections_stable_and_phase_near_zero_at_first_mode(specimen):
    assert np.all(section_pole_radii(specimen.filter.sos) < 1.0)
    h = specimen.filter.frequency_response(np.array([1.429]), specimen.dt)[0]
    assert abs(np.degrees(np.angle(h))) < 10.0


def test_direct_form_matches_table3_to_its_printed_digits(specimen):
    b, a = specimen.filter.transfer_function()
    for i, printed in enumerate(TABLE3_B):  # printed as d.dddddde-7
        assert abs(b[i] - printed) <= _printed_tolerance(printed, decimals_in_mantissa=6) * 1.0001
    for i, printed in enumerate(TABLE3_A):  # printed with 6 decimals
        assert abs(a[i] - printed) <= _printed_tolerance(printed, decimals=6) * 1.0001
    # The lost row: b7 = b0 (numerator b0·(1 - z⁻¹)²(1 + z⁻¹)⁵) and a7 = -0.83429714.
    assert b[7] == pytest.approx(PAPER_B0, rel=1e-6)
    assert a[7] == pytest.approx(-0.83429714, abs=1e-8)
    assert IirFilter.paper().transfer_function()[1] == pytest.approx(a, abs=1e-12)


def test_printed_single_direct_form_is_unstable_and_refused():
    with pytest.raises(UnstableError, match=r"\|z\| = 1\.00001"):
        IirFilter.from_transfer_function([*list(TABLE3_B), TABLE3_B[0]], [*list(TABLE3_A), -0.834297])


def test_printed_Cf_makes_loop_unstable_correct_form_is_stable(specimen):
    b, a = specimen.filter.transfer_function()
    sm = specimen.structure_model()
    printed = CompleteModel.build(sm, (CompanionFilter(b, a, printed=True),))
    correct = CompleteModel.build(sm, (CompanionFilter(b, a, printed=False),))
    assert printed.spectral_radius(printed.closed_loop(PAPER_GAINS)) > 1.0
    rho_correct = correct.spectral_radius(correct.closed_loop(PAPER_GAINS))
    assert rho_correct < 1.0
    # Same transfer function as the sections: the loop's dominant pole agrees.
    sos_model = specimen.complete_model()
    rho_sos = sos_model.spectral_radius(sos_model.closed_loop(PAPER_GAINS))
    assert rho_correct == pytest.approx(rho_sos, abs=1e-6)


def test_companion_form_reproduces_the_transfer_function(specimen):
    b, a = specimen.filter.transfer_function()
    ss = companion_state_space(b, a)
    for f in (0.5, 1.429, 5.054):
        z = np.exp(1j * 2 * np.pi * f * specimen.dt)
        h_ss = ss.Cf @ np.linalg.solve(z * np.eye(len(ss.Bf)) - ss.Af, ss.Bf) + ss.Df
        h = specimen.filter.frequency_response(np.array([f]), specimen.dt)[0]
        assert h_ss == pytest.approx(h, rel=1e-5)


def test_unstable_section_is_refused_naming_the_section(specimen):
    sos = specimen.filter.sos.copy()
    sos[1, 3:] = [1.0, -1.9, 1.01]  # pole radius sqrt(1.01) > 1
    with pytest.raises(UnstableError, match="section 2 of 4.*filter itself is unstable"):
        IirFilter(sos)
