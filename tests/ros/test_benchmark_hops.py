"""`pcatmd benchmark hops --quick --json`: one lock-step step traced hop by hop in both shapes,
beside the platform references, with the machine named. No time is asserted: only that every hop
of every step was seen in every node process (the trace reached them) and that they add up."""

from __future__ import annotations

import json

import pytest
from pcatmd_sim.cli import main

SEGMENTS = ("plant publish", "hop plant -> filter", "filter callback to its publish", "filter publish",
            "hop filter -> controller", "controller callback to its publish", "controller publish",
            "hop controller -> plant", "plant callback to the next sample")


@pytest.mark.ros
@pytest.mark.slow
def test_hops_benchmark_traces_every_hop_of_both_shapes(capfd):
    assert main(["benchmark", "hops", "--quick", "--json"]) == 0
    out = json.loads(capfd.readouterr().out)
    hops = out["hops"]
    assert hops["machine_before"]["cpu_model"] and hops["machine_after"]["kernel"]
    for shape in ("process", "composed"):
        r = hops[shape]
        steps = r["step"]["n"]
        # Most steps matched (a loaded computer reorders a few hops: 279 of 349 seen at load 18).
        assert steps >= 0.5 * (hops["steps"] - hops["warmup"] - 1)
        for seg in SEGMENTS:
            assert r[seg]["n"] == steps, (shape, seg)
            assert r[seg]["median_s"] <= r[seg]["p99_s"]
            if not seg.startswith("hop"):  # a hop is negative when the receiver started first
                assert r[seg]["median_s"] >= 0
        total = sum(r[seg]["mean_s"] for seg in SEGMENTS)
        assert total == pytest.approx(r["step"]["mean_s"], rel=1e-6)
    assert hops["udp_loopback_round_trip"]["n"] > 0
    assert set(hops["serialize_message"]) == {"Imu", "JointState"}
