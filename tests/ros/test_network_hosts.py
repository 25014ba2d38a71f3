"""An ATMD per computer (``--network subnet``): hosts simulated by Linux network namespaces.

The test makes one network namespace per host -- the plant's and one per ATMD of
the 3-ATMD building (paths.TALL3_NO_LIMITS) -- joined by veth pairs to a bridge in a namespace of its own,
with addresses 10.231.0.x that exist only inside them (nothing is added to, or sent from, the
test's own network namespace), and removes them all afterwards, on failure too.

The run's process (launcher, plant, recorder) runs in the plant's host; each ATMD's node set is
started in its own host (``PCATMD_LAUNCH_PREFIX``: ``ip netns exec <host>``), so every command
and every sample crosses the bridge over UDP. Pinned:

* lock-step across the hosts equals the offline multi simulator (1e-9), the same check as
  test_multi_nodes on one host;
* with the default (loopback) profile the same hosts exchange nothing (the run cannot start);
* the link of floor9's host goes down mid-run (a partition): floor9 alone goes passive, floor10
  and floor8 keep control, and the bag's events name the ATMD and the time.

Skipped, with the reason, only where network namespaces cannot be made (not root, no ``ip``).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import textwrap
import uuid
from pathlib import Path

import numpy as np
import pytest
from helpers.paths import TALL3_NO_LIMITS, sources_first_on_pythonpath

# Held equal to the linear offline simulator: the 3-ATMD building without hardware limits (with them
# the ROS plant's motors saturate, the linear reference does not).
CONFIG = TALL3_NO_LIMITS
ATMDS = ("floor10", "floor9", "floor8")
SEED = 5
N = 400  # 2 s of record, as test_multi_nodes

pytestmark = [pytest.mark.ros, pytest.mark.slow]


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    return subprocess.run(["ip", *args], capture_output=True, text=True, check=check, timeout=30)


def _netns_reason() -> str | None:
    """Why network namespaces cannot be made here, or None (tries one, and removes it)."""
    if shutil.which("ip") is None:
        return "no `ip` command (iproute2)"
    if os.geteuid() != 0:
        return "network namespaces need root"
    probe = f"pcatmd_probe_{uuid.uuid4().hex[:6]}"
    r = _ip("netns", "add", probe, check=False)
    if r.returncode != 0:
        return f"`ip netns add` fails here: {r.stderr.strip()}"
    _ip("netns", "del", probe, check=False)
    return None


class Hosts:
    """The simulated hosts: namespace names, their bridge port (in the switch namespace) and
    address."""

    def __init__(self) -> None:
        tag = uuid.uuid4().hex[:5]
        self.switch = f"pcl2sw_{tag}"
        self.names = ["plant", *ATMDS]
        self.ns = {h: f"pcl2{i}_{tag}" for i, h in enumerate(self.names)}
        self.port = {h: f"vs{i}{tag}" for i, h in enumerate(self.names)}  # <= 15 characters
        self.addr = {h: f"10.231.0.{i + 1}" for i, h in enumerate(self.names)}
        self.made: list[str] = []

    def up(self) -> None:
        _ip("netns", "add", self.switch)
        self.made.append(self.switch)
        sw = ["-n", self.switch]
        _ip(*sw, "link", "add", "br0", "type", "bridge")
        # DDS discovery is multicast: the bridge floods it to every port (no IGMP snooping).
        _ip(*sw, "link", "set", "br0", "type", "bridge", "mcast_snooping", "0")
        _ip(*sw, "link", "set", "br0", "up")
        for h in self.names:
            ns = self.ns[h]
            _ip("netns", "add", ns)
            self.made.append(ns)
            # Both ends are made inside the switch namespace; one is then moved into the host's.
            _ip(*sw, "link", "add", self.port[h], "type", "veth", "peer", "name", "eth0", "netns", ns)
            _ip(*sw, "link", "set", self.port[h], "master", "br0", "up")
            _ip("-n", ns, "link", "set", "lo", "up")
            _ip("-n", ns, "addr", "add", f"{self.addr[h]}/24", "dev", "eth0")
            _ip("-n", ns, "link", "set", "eth0", "up")
            _ip("-n", ns, "route", "add", "224.0.0.0/4", "dev", "eth0")

    def down(self) -> None:
        for ns in reversed(self.made):  # removing a namespace removes its veth ends too
            _ip("netns", "del", ns, check=False)
        self.made.clear()

    def prefix(self) -> str:
        """PCATMD_LAUNCH_PREFIX: each ATMD's node set in its own host."""
        return ";".join(f"atmd_{h}=ip netns exec {self.ns[h]}" for h in ATMDS)


@pytest.fixture(scope="module")
def hosts():
    reason = _netns_reason()
    if reason is not None:
        pytest.skip(f"network namespaces cannot be made here: {reason}")
    h = Hosts()
    try:
        h.up()
        yield h
    finally:
        h.down()
    assert not any(ns in _ip("netns", "list").stdout for ns in h.ns.values())


DRIVER = textwrap.dedent('''
    """Runs in the plant's host: one pca_atmd lock-step run of the 3-ATMD config, results to JSON/npz."""
    import json, subprocess, sys
    import numpy as np
    from pcatmd_control.model.complete_model import PhaseGains
    from pcatmd_sim.experiment.single_run import run_one
    from pcatmd_sim.plant.run_inputs import load_input
    from pcatmd_control.config.specimen import load_specimen

    cfg, out, n, seed, cut = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4]), sys.argv[5:]
    ms = load_specimen(cfg)
    gm = load_input(ms, "el_centro", 65.0)
    spec = {"ground_motion": gm, "case": "pca_atmd", "gains": [PhaseGains(2e5, 5.0)] * 3, "config": cfg,
            "launch": "modules", "duration_s": n * 0.005, "noise_seed": seed, "bag": out + "/bag",
            "experiment_id": "netns", "run_dir": out + "/logs"}
    if cut:  # cut: ATMD, seconds, then the command that takes its host's link down
        spec["kill_controller"] = (cut[0], float(cut[1]))
        spec["fault"] = lambda: subprocess.run(cut[2:], check=True)
    res = run_one(spec)
    r = res["response"]
    np.savez(out + "/response.npz", **{k: np.asarray(getattr(r, k)) for k in
             ("floor_abs_accel", "floor_disp", "stroke", "rel_velocity", "force")})
    with open(out + "/meta.json", "w") as fh:
        json.dump({"meta": res["meta"], "bag": res["bag"], "cut_at_unix_s": res.get("killed_at_unix_s")},
                  fh, default=str)
''')


def _run_in_plant_host(hosts: Hosts, tmp: Path, network: str, n: int, cut: list[str] | None = None,
                       timeout: float = 420) -> subprocess.CompletedProcess:
    (tmp / "driver.py").write_text(DRIVER)
    env = dict(os.environ)
    sources_first_on_pythonpath(env)
    env["PCATMD_NETWORK"] = network
    env["PCATMD_LAUNCH_PREFIX"] = hosts.prefix()
    env.pop("FASTRTPS_DEFAULT_PROFILES_FILE", None)  # each process takes its network's profile
    cmd = ["ip", "netns", "exec", hosts.ns["plant"], sys.executable, str(tmp / "driver.py"), str(CONFIG),
           str(tmp), str(n), str(SEED), *(cut or [])]
    return subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=timeout, cwd="/")


def _rel(got, want) -> float:
    return float(np.max(np.abs(np.asarray(got) - want)) / max(float(np.max(np.abs(want))), 1e-300))


def test_three_atmd_hosts_in_lockstep_equal_the_offline_simulator(hosts, tmp_path):
    from pcatmd_control.config.specimen import load_specimen
    from pcatmd_control.model.complete_model import PhaseGains
    from pcatmd_sim.plant.offline import atmds_noise, simulate
    from pcatmd_sim.plant.run_inputs import load_input
    from pcatmd_sim.plant.sensor_noise import DEFAULT_NOISE_STD

    p = _run_in_plant_host(hosts, tmp_path, "subnet", N)
    assert p.returncode == 0, p.stderr[-3000:]
    meta = json.loads((tmp_path / "meta.json").read_text())["meta"]
    assert meta["passive_fallback_samples"] == 0, meta
    ms = load_specimen(CONFIG)
    gm = load_input(ms, "el_centro", 65.0)
    noise = atmds_noise(N, ms.n_atmds, DEFAULT_NOISE_STD, SEED)
    ref = simulate(ms, gm.accel[:N], "pca_atmd", [PhaseGains(2e5, 5.0)] * 3, noise=noise)
    got = np.load(tmp_path / "response.npz")
    for key in ("floor_abs_accel", "floor_disp", "stroke", "rel_velocity", "force"):
        assert _rel(got[key], getattr(ref, key)) <= 1e-9, key
    assert np.all(np.max(np.abs(ref.force), axis=0) > 100.0)  # every ATMD pushed across the bridge


def test_a_node_set_on_another_host_gets_nothing_on_the_loopback_profile(hosts, tmp_path):
    """The default stays on loopback: the same hosts, PCATMD_NETWORK=loopback, and the plant
    never sees the node sets (the run is refused once its start-up wait ends)."""
    p = _run_in_plant_host(hosts, tmp_path, "loopback", 40, timeout=300)
    assert p.returncode != 0
    assert not (tmp_path / "response.npz").exists()


def test_a_partitioned_atmd_host_goes_passive_and_the_others_keep_control(hosts, tmp_path):
    from pcatmd_sim.bags.reader import decode_strings, load_bag

    n = 800  # 4 s; floor9's host loses its link after 0.75 s of its commands
    cut = ["floor9", "0.75", "ip", "-n", hosts.switch, "link", "set", hosts.port["floor9"], "down"]
    try:
        p = _run_in_plant_host(hosts, tmp_path, "subnet", n, cut)
    finally:
        _ip("-n", hosts.switch, "link", "set", hosts.port["floor9"], "up", check=False)
    assert p.returncode == 0, p.stderr[-3000:]
    info = json.loads((tmp_path / "meta.json").read_text())
    atmds = {a["name"]: a for a in info["meta"]["atmds"]}
    assert atmds["floor9"]["fallback_events"] == 1 and atmds["floor9"]["passive_fallback_samples"] > 0
    assert [atmds[h]["passive_fallback_samples"] for h in ("floor10", "floor8")] == [0, 0]
    force = np.load(tmp_path / "response.npz")["force"]
    first = n - atmds["floor9"]["passive_fallback_samples"]
    i9 = ATMDS.index("floor9")
    print(f"floor9 passive from sample {first} of {n} (cut after 150 of its commands)")
    assert 150 <= first < n, first  # after the cut, not before
    assert np.all(force[first:, i9] == 0.0)  # floor9: passive TMD to the end
    others = [i for i in range(3) if i != i9]
    assert np.all(np.abs(force[first:, others]).max(axis=0) > 1e3)  # the others still push
    # The bag says which ATMD went passive, why, and when (sim time of the plant's event).
    bag = load_bag(info["bag"])
    events = [json.loads(t) for name, topic in bag.topics.items() if name.endswith("/experiment/events")
              for t in decode_strings(topic)]
    falls = [e for e in events if e.get("event") == "fallback_passive"]
    assert falls, events
    assert {e.get("details", {}).get("atmd") for e in falls} == {"floor9"}
    assert all(e.get("reason") and e.get("time") for e in falls)
    print("bag:", [(e["details"]["atmd"], e["reason"], e["time"]) for e in falls])
