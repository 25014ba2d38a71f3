"""A node's parameters as one object generated from its parameter specs
(pcatmd_control.nodes.parameters.spec_dataclass; the plant node's PlantParameters)."""

from __future__ import annotations

import dataclasses

import pytest
from pcatmd_control.nodes import parameters as prm
from pcatmd_sim.nodes.plant_node import PARAMS, PlantParameters


class _Declared:
    """What a node's ``p(name)`` answers: the declared values by name (no ROS needed to read)."""

    def __init__(self, values: dict) -> None:
        self.values = values
        self.asked: list[str] = []

    def p(self, name: str):
        self.asked.append(name)
        return self.values[name]


def test_plant_parameters_have_one_field_per_spec_with_its_default():
    fields = dataclasses.fields(PlantParameters)
    assert [f.name for f in fields] == [s.name for s in PARAMS]
    for f, s in zip(fields, PARAMS, strict=True):
        want = tuple(s.default) if isinstance(s.default, list) else s.default
        assert f.default == want, s.name
        assert f.type == prm.PY_TYPES[s.kind], s.name
    # Every description (with its unit) is in the class's docstring.
    assert all(f"{s.name}: {s.description}" in PlantParameters.__doc__ for s in PARAMS)


def test_plant_parameters_read_every_spec_once_by_name_and_type():
    values = {s.name: s.default for s in PARAMS}
    values.update(pga_gal=65, noise_seed=3, wait_subscribers=["floor3/acceleration:2"], case="passive")
    node = _Declared(values)
    c = PlantParameters.from_node(node)
    assert sorted(node.asked) == sorted(s.name for s in PARAMS)
    assert c.pga_gal == 65.0 and type(c.pga_gal) is float  # an integer given for a double
    assert c.noise_seed == 3 and c.case == "passive"
    assert c.wait_subscribers == ("floor3/acceleration:2",)
    with pytest.raises(dataclasses.FrozenInstanceError):
        c.case = "pca_atmd"  # type: ignore[misc]


def test_a_spec_dataclass_of_other_specs_has_their_fields_only():
    specs = (prm.ParamSpec("gain_n_s_per_m", 1.5, "double", "a gain (N·s/m)"),
             prm.ParamSpec("names", ["a"], "str[]", "names"))
    cls = prm.spec_dataclass("Two", specs, "Two parameters.")
    obj = cls.from_node(_Declared({"gain_n_s_per_m": 2, "names": ["x", "y"]}))
    assert dataclasses.asdict(obj) == {"gain_n_s_per_m": 2.0, "names": ("x", "y")}
    assert cls().names == ("a",)
