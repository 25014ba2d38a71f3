"""The relay rule of the filter, phase controller and velocity predictor nodes (pure: no rclpy).

One test per verdict of :meth:`pcatmd_control.nodes.relay.RelayRule.decide`, each with the counter
that verdict moves on /diagnostics.
"""

from __future__ import annotations

import math
import subprocess
import sys

import pytest
from pcatmd_control.nodes import relay
from pcatmd_control.nodes.relay import Input, RelayRule, SampleInputs

MS = 1_000_000  # ns


def sample(k: int, x: float = 0.1, answers: bool = True) -> Input[str]:
    """Input of sample k (5 ms apart), value ``x`` (m/s²), item ``"k<k>"``."""
    return Input(5 * k * MS, (x,), f"k{k}", answers)


def rule_after(*answered: int, late_ms: int = 5) -> RelayRule[str]:
    """A rule that took and answered the samples ``answered`` (in that order)."""
    rule: RelayRule[str] = RelayRule(late_ms * MS)
    for k in answered:
        assert rule.decide(sample(k)) == relay.TAKE
        rule.answered(5 * k * MS, f"out{k}".encode())
    return rule


def counts_moved(rule: RelayRule[str]) -> dict[str, int]:
    return {k: rule.counts[k] for k in relay.COUNTERS if rule.counts[k]}


def test_a_new_finite_sample_is_taken_and_counts_nothing():
    rule = rule_after(0, 1)
    assert rule.decide(sample(2)) == relay.TAKE
    assert counts_moved(rule) == {}


def test_a_repeat_of_the_answered_stamp_is_answered_again_from_the_cache():
    rule = rule_after(0, 1)
    assert rule.decide(sample(1, x=99.0)) == relay.ANSWER_AGAIN  # a lock-step re-send: its value is not used
    assert rule.last_out == b"out1"
    assert counts_moved(rule) == {"retransmissions": 1}
    assert rule.last_ns == 5 * MS


def test_a_repeat_on_an_input_that_does_not_complete_a_sample_is_ignored_uncounted():
    rule = rule_after(0, 1)
    assert rule.decide(sample(1, answers=False)) == relay.IGNORE_REPEAT
    assert counts_moved(rule) == {}


def test_a_sample_older_than_the_node_clock_by_more_than_the_tolerance_is_dropped_as_stale():
    rule = rule_after(0, 1, late_ms=10)
    now = 5 * 2 * MS + 10 * MS  # sample 2 exactly at the tolerance: still in time
    assert rule.decide(sample(2), now_ns=now) == relay.TAKE
    assert rule.decide(sample(3), now_ns=5 * 3 * MS + 10 * MS + 1) == relay.DROP_STALE
    assert counts_moved(rule) == {"stale_samples_dropped": 1}


def test_in_lock_step_no_sample_is_stale_however_old():
    rule = rule_after(0, 1, late_ms=1)
    assert rule.decide(sample(2), now_ns=None) == relay.TAKE


def test_a_stale_sample_is_dropped_before_its_values_are_judged():
    rule = rule_after(0, late_ms=1)
    assert rule.decide(sample(1, x=math.nan), now_ns=10**12) == relay.DROP_STALE
    assert counts_moved(rule) == {"stale_samples_dropped": 1}


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_a_non_finite_value_is_rejected_and_counted_with_its_time(bad):
    rule = rule_after(0)
    inp = Input(7 * 5 * MS, (0.2, bad), "k7")  # any of the input's values
    assert rule.decide(inp) == relay.REJECT_NON_FINITE
    assert counts_moved(rule) == {"rejected_samples": 1}
    assert rule.counts["last_rejected_t_s"] == pytest.approx(0.035)
    assert rule.last_ns == 0  # nothing answered: the next sample is still new


def test_one_sample_behind_the_last_answered_is_held_then_dropped_as_out_of_order():
    rule = rule_after(0, 1, 2)
    assert rule.decide(sample(1)) == relay.HOLD  # sent late: held, nothing reset
    assert counts_moved(rule) == {}
    assert rule.decide(sample(3)) == relay.TAKE  # a newer one: the held one was a stray
    assert counts_moved(rule) == {"out_of_order_dropped": 1}
    assert rule.last_out == b"out2"


def test_two_samples_in_a_row_behind_the_last_answered_are_a_jump_back_taken_in_order():
    rule = rule_after(10, 11, 12)
    assert rule.decide(sample(0)) == relay.HOLD
    assert rule.decide(sample(1)) == relay.JUMP_BACK
    assert [i.item for i in rule.series] == ["k0", "k1"]
    assert rule.jumped_from_ns == 60 * MS
    assert counts_moved(rule) == {"time_jumps_back": 1}
    assert rule.counts["last_time_jump_back_s"] == pytest.approx(0.060)
    # The rule forgot the old stamps: the series is new, and so is what follows it.
    assert (rule.last_ns, rule.last_out) == (-1, None)
    assert [rule.decide(i) for i in rule.series] == [relay.TAKE, relay.TAKE]


def test_the_counters_start_at_zero_beside_the_nodes_own_and_keep_a_given_value():
    health = {"samples": 3, "rejected_samples": 2}
    RelayRule(5 * MS, health)
    assert health == {"samples": 3, "rejected_samples": 2, "retransmissions": 0, "stale_samples_dropped": 0,
                      "time_jumps_back": 0, "out_of_order_dropped": 0}


def test_a_sample_of_several_inputs_is_complete_once_each_input_of_its_stamp_came():
    inputs = SampleInputs(("filtered", "joint_states"))
    assert inputs.put("filtered", 10, (0.5,)) is False
    assert inputs.put("joint_states", 5, (0.1,)) is False  # another stamp: no pair
    assert inputs.waiting() == ["filtered", "joint_states"]
    assert inputs.put("joint_states", 10, (0.2,)) is True
    assert inputs.take(10) == {"filtered": (0.5,), "joint_states": (0.2,)}


def test_taking_a_complete_sample_drops_the_older_inputs_that_can_never_complete():
    inputs = SampleInputs(("a", "b"))
    inputs.put("a", 5, (1.0,))
    inputs.put("b", 15, (3.0,))
    inputs.put("a", 10, (2.0,))
    inputs.put("b", 10, (2.0,))
    inputs.take(10)
    assert inputs.stores == {"a": {}, "b": {15: (3.0,)}}  # 5 is gone, 15 still waits for its a


def test_an_input_keeps_at_most_max_pending_stamps_the_oldest_goes_first():
    inputs = SampleInputs(("a", "b"), max_pending=3)
    for ns in range(5):
        inputs.put("a", ns, (float(ns),))
    assert sorted(inputs.stores["a"]) == [2, 3, 4]
    inputs.clear()
    assert inputs.waiting() == []


def test_the_relay_rule_imports_without_rclpy():
    code = "import sys, pcatmd_control.nodes.relay; sys.exit('rclpy' in sys.modules)"
    assert subprocess.run([sys.executable, "-c", code], timeout=60).returncode == 0
