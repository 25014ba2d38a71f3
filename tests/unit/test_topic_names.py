"""The graph's topic names: one ATMD keeps the documented names; with several ATMDs each name
inside an ATMD's namespace is one level per concept (the run, the ATMD, the signal)."""

from __future__ import annotations

from pcatmd_control.graph.topic_names import (
    KEYS,
    atmd_topic,
    is_applied_gains_topic,
    own_topic_key,
    run_topic,
)
from pcatmd_sim.experiment.launcher import recorder_params, wait_list


def test_one_atmd_keeps_the_documented_names():
    assert [run_topic(k, 3) for k in KEYS] == [
        "floor3/acceleration", "floor3/acceleration/filtered", "atmd/joint_states", "atmd/force_command",
        "atmd/velocity_reference", "atmd/applied_gains", "atmd/rearm_interlock"]


def test_no_level_repeats_in_the_names_of_a_three_atmd_graph(tmp_path):
    channels = [("atmd_floor10/", 10), ("atmd_floor9/", 9), ("atmd_floor8/", 8)]
    topics = recorder_params(tmp_path / "b", "mcap", 10, channels, "servo_velocity")["topics"]
    topics += [w.rpartition(":")[0] for w in wait_list("pca_atmd", "servo_velocity", True, 10, channels)]
    for t in (t for t in topics if t.startswith("atmd_")):
        levels = t.split("/")
        assert not any(lv.startswith("floor") or lv == "atmd" for lv in levels[1:]), t
    assert "atmd_floor10/acceleration" in topics and "atmd_floor9/force_command" in topics
    assert "atmd_floor8/velocity_reference" in topics and "atmd_floor8/acceleration/filtered" in topics


def test_names_inside_an_atmd_namespace_map_back_to_their_keys():
    for k in KEYS:
        assert own_topic_key(atmd_topic(k, 7, own_namespace=True)) == k
    assert own_topic_key("floor7/acceleration") is None
    assert is_applied_gains_topic("/pcatmd/atmd/applied_gains")
    assert is_applied_gains_topic("/pcatmd/atmd_floor9/applied_gains")
    assert not is_applied_gains_topic("/pcatmd/atmd_floor9/force_command")
