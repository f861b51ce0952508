"""sim_node and policy_node on two "hosts": two network namespaces joined by a veth pair.

Each namespace has one end of the pair (10.200.N.1/24 and 10.200.N.2/24, N unique to the
test process) and its own Cyclone configuration: that interface only, multicast off,
the other side's address as the one unicast discovery peer. The nodes talk Cyclone DDS
across the link exactly as across a cable. The test needs root (CAP_NET_ADMIN) and skips
with the reason where ``ip netns`` is not permitted; the namespaces (and with them the
veth pair) are deleted even when the test fails.

Lockstep at 20 slots/s: episode 0 flies on a healthy link; 0.5 s into episode 1 the link
goes down for 2 s (``ip link set ... down``), sim_node keeps re-publishing the waiting
/uav/rss, and when the link comes back the loop resumes where it stopped. Both episodes
earn exactly the J of the same episodes flown in one process: no move lost or doubled.
"""
from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import time

import numpy as np
import pytest

from helpers.faults import reference_returns, short_scenario
from helpers.nodes import REPO, NodeProc, make_checkpoint, node_env

HORIZON = 40
CUT_S = 2.0


def _ip(*args, check=True):
    return subprocess.run(["ip", *args], capture_output=True, text=True, timeout=20, check=check)


def _cyclone(interface: str, peer: str) -> str:
    return ('<CycloneDDS><Domain><General><Interfaces>'
            f'<NetworkInterface name="{interface}"/></Interfaces>'
            '<AllowMulticast>false</AllowMulticast></General><Discovery>'
            '<ParticipantIndex>auto</ParticipantIndex>'
            '<MaxAutoParticipantIndex>30</MaxAutoParticipantIndex>'
            f'<Peers><Peer address="{peer}"/></Peers></Discovery></Domain></CycloneDDS>')


@pytest.fixture
def two_hosts():
    """{'a': (netns, iface, address), 'b': ...} joined by a veth pair; removed afterwards."""
    from uav_rl_ros.transport.testing import claim_domain_id

    if shutil.which("ip") is None:
        pytest.skip("no `ip` command (iproute2) on this machine")
    if os.geteuid() != 0:
        pytest.skip("network namespaces need root (CAP_NET_ADMIN); run the suite as root")
    n = claim_domain_id()          # unique among live test processes: the subnet and names
    tag = f"{os.getpid() % 100000}x{n}"
    hosts = {"a": (f"uavA{tag}", f"uva{n}x{os.getpid() % 1000}", f"10.200.{n}.1"),
             "b": (f"uavB{tag}", f"uvb{n}x{os.getpid() % 1000}", f"10.200.{n}.2")}
    made = []
    try:
        for ns, _, _ in hosts.values():
            r = _ip("netns", "add", ns, check=False)
            if r.returncode != 0:
                pytest.skip(f"`ip netns add` is not permitted here: {r.stderr.strip()}")
            made.append(ns)
        (ns_a, if_a, _), (ns_b, if_b, _) = hosts["a"], hosts["b"]
        r = _ip("link", "add", if_a, "type", "veth", "peer", "name", if_b, check=False)
        if r.returncode != 0:
            pytest.skip(f"cannot create a veth pair: {r.stderr.strip()}")
        _ip("link", "set", if_a, "netns", ns_a)
        _ip("link", "set", if_b, "netns", ns_b)
        for ns, iface, addr in hosts.values():
            _ip("-n", ns, "addr", "add", f"{addr}/24", "dev", iface)
            _ip("-n", ns, "link", "set", iface, "up")
            _ip("-n", ns, "link", "set", "lo", "up")
        yield hosts
    finally:
        for ns in made:
            _ip("netns", "del", ns, check=False)   # takes its end of the veth pair along


class HostNode(NodeProc):
    """A node process started inside a network namespace (``ip netns exec``, which execs:
    the pid is the node's)."""

    def __init__(self, netns: str, node: str, args, env):
        import threading

        self.node = node
        self.proc = subprocess.Popen(
            ["ip", "netns", "exec", netns, sys.executable, "-m", f"uav_rl_ros.nodes.{node}"]
            + [str(a) for a in args], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
            text=True, env=env, cwd=REPO)
        self.lines = []
        self._lock = threading.Lock()
        self._reader = threading.Thread(target=self._drain, daemon=True)
        self._reader.start()


def test_episode_across_two_hosts_survives_a_two_second_link_cut(two_hosts, tmp_path):
    (ns_a, if_a, ip_a), (ns_b, if_b, ip_b) = two_hosts["a"], two_hosts["b"]
    scenario = short_scenario(tmp_path, HORIZON)
    ckpt = make_checkpoint(tmp_path / "p.safetensors", seed=3)
    base = node_env()
    env_a = {**base, "CYCLONEDDS_URI": _cyclone(if_a, ip_b)}
    env_b = {**base, "CYCLONEDDS_URI": _cyclone(if_b, ip_a)}
    procs = []
    try:
        policy = HostNode(ns_b, "policy_node", ["--ros-args", "-p", f"checkpoint:={ckpt}"], env_b)
        procs.append(policy)
        policy.wait_line("answering")
        sim = HostNode(ns_a, "sim_node", ["--ros-args", "-p", f"scenario:={scenario}",
                                          "-p", "seed:=5", "-p", "episodes:=2",
                                          "-p", "slot_rate:=20.0", "-p", "retransmit_s:=0.5",
                                          "-p", "exit_when_done:=true"], env_a)
        procs.append(sim)
        sim.wait_line(r"episode 0: J = ", timeout=60)
        time.sleep(0.5)                         # ~10 slots into episode 1
        _ip("-n", ns_a, "link", "set", if_a, "down")
        t_cut = time.monotonic()
        time.sleep(CUT_S)
        _ip("-n", ns_a, "link", "set", if_a, "up")
        t_back = time.monotonic()
        assert sim.wait(60) == 0, sim.stderr
        t_done = time.monotonic()
        js = [float(j) for j in re.findall(r"episode \d+: J = ([0-9.eE+-]+)", sim.stderr)]
        ref = reference_returns(scenario, 5, 2, ckpt)
        stuck = re.findall(r"no move for slot (\d+) of episode (\d+)", sim.stderr)
        left = (HORIZON - int(stuck[0][0])) / 20.0 if stuck else float("nan")
        print(f"\nlink down {t_back - t_cut:.1f} s; sim_node waited at (slot, episode) {stuck}; "
              f"episode 1 ended {t_done - t_back:.1f} s after the link came back "
              f"({left:.2f} s of slots were left: resumed ~{t_done - t_back - left:.1f} s after); "
              f"J {js} (in-process reference {ref}); "
              f"{re.findall(r'[0-9]+ rss re-published, [0-9]+ late answers', sim.stderr)}")
        assert len(js) == 2
        np.testing.assert_allclose(js, ref, atol=1e-6)      # the log prints 6 decimals
        # The cut landed mid-episode 1 and the loop waited there, re-publishing.
        assert stuck and all(ep == "1" and 0 < int(slot) < HORIZON for slot, ep in stuck)
        assert "re-published" in sim.stderr
        assert policy.proc.poll() is None, policy.stderr
        assert policy.stop() == 0 and "Traceback" not in policy.stderr + sim.stderr
    finally:
        for p in procs:
            p.kill()
