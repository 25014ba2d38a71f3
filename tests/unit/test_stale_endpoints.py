"""Which graph endpoints are a killed process's leftovers: only this host's process table can
say so, so an endpoint of another host is never stale (a second computer's /clock or node set
must be seen, whatever its PIDs)."""

from __future__ import annotations

from pcatmd_sim.experiment.graph_check import stale_endpoint

EPROSIMA = b"\x01\x0f"
HOST = b"\xab\xcd"


def gid(host: bytes, pid: int, vendor: bytes = EPROSIMA) -> bytes:
    return vendor + host + pid.to_bytes(2, "little") + bytes(10)


def test_an_endpoint_of_this_host_whose_process_is_gone_is_stale():
    assert stale_endpoint(gid(HOST, 4242), HOST, live={1, 77})


def test_an_endpoint_of_this_host_whose_process_runs_is_not_stale():
    assert not stale_endpoint(gid(HOST, 4242), HOST, live={1, 4242})


def test_an_endpoint_of_another_host_is_never_stale():
    assert not stale_endpoint(gid(b"\x12\x34", 4242), HOST, live={1})


def test_without_this_hosts_identity_or_process_table_nothing_is_stale():
    assert not stale_endpoint(gid(HOST, 4242), None, live={1})
    assert not stale_endpoint(gid(HOST, 4242), HOST, live=None)


def test_an_endpoint_of_another_dds_vendor_is_never_stale():
    assert not stale_endpoint(gid(HOST, 4242, vendor=b"\x01\x10"), HOST, live={1})
    assert not stale_endpoint(b"\x01\x0f\xab", HOST, live={1})
