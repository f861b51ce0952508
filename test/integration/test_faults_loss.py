"""Message loss between sim_node and policy_node: a dropping relay on the wire.

sim_node publishes /uav/rss on ``/sim_out/rss`` and policy_node its moves on
``/policy_out/cmd_move`` (``-r`` remaps); the test process relays both to the names the
other node reads, dropping each sample with probability p (a seeded draw per sample).

- lockstep: sim_node re-publishes the waiting /uav/rss after ``retransmit_s``, so every
  slot gets its move in the end and J is exactly the lossless J (loss costs time only);
- realtime: a lost /uav/rss is a slot policy_node never answers and a lost move a slot
  flown as a hover; the episode completes and the drop in J / J* against the lossless
  run through the same relay is printed (figures in msg_docs/faults.md).
"""
from __future__ import annotations

import json
import time

import numpy as np
import pytest

from uav_rl_ros.transport.testing import LOOPBACK_CYCLONEDDS_URI

from helpers.faults import (
    Observer, Relay, check_twists, optimal_ratio, reference_returns, rss_key, short_scenario)
from helpers.nodes import NodeProc, Wire, make_checkpoint, matched, node_env, wait_for

SEED = 4


class LossyLoop:
    """policy_node plus the two relays, on one private domain; sim_node runs on demand."""

    def __init__(self, tmp_path, p: float, shipped: bool = False):
        self.env = node_env()
        self.wire = Wire(int(self.env["ROS_DOMAIN_ID"]))
        self.obs = Observer(self.wire)
        self.obs.add("cmd", "rt/policy_out/cmd_move", "Twist")
        self.obs.add("rss", "rt/sim_out/rss", "F64Array")
        self.obs.add("episode", "rt/uav/episode", "String", latched=True)
        self.obs.start()
        self.rss = Relay(self.wire, "rt/sim_out/rss", "rt/uav/rss", "F64Array", p, SEED)
        self.cmd = Relay(self.wire, "rt/policy_out/cmd_move", "rt/uav/cmd_move", "Twist", p,
                         SEED + 1)
        if shipped:
            from uav_rl_ros.learner.agent import shipped_policy_path

            self.ckpt = shipped_policy_path()
            if not self.ckpt.is_file():
                pytest.skip("the shipped policy is not installed")
        else:
            self.ckpt = make_checkpoint(tmp_path / "p.safetensors", seed=3)
        self.procs = []
        self.policy = self.start("policy_node", "-p", f"checkpoint:={self.ckpt}",
                                 "-r", "uav/cmd_move:=/policy_out/cmd_move")
        self.policy.wait_line("answering")
        wait_for(lambda: matched(self.rss.writer) and matched(self.cmd.reader),
                 what="policy_node matched to the relays")

    def start(self, node, *args):
        proc = NodeProc(node, ["--ros-args", *args], self.env)
        self.procs.append(proc)
        return proc

    def set_loss(self, p: float):
        self.rss.set_loss(p)
        self.cmd.set_loss(p)

    def fly(self, scenario, episodes: int, *args) -> dict:
        """Run sim_node for ``episodes`` episodes; J per episode and what the relays did."""
        t0 = time.monotonic()
        sim = self.start("sim_node", "-p", f"scenario:={scenario}", "-p", f"seed:={SEED}",
                         "-p", f"episodes:={episodes}", "-p", "exit_when_done:=true",
                         "-r", "uav/rss:=/sim_out/rss", *args)
        assert sim.wait(60) == 0, sim.stderr
        time.sleep(0.3)
        events = [json.loads(s.data) for s in self.obs.samples("episode", since=t0)]
        keys = [rss_key(s) for s in self.obs.samples("rss", since=t0)]
        return {"returns": [e["return"] for e in events if e["event"] == "end"],
                "slots": len(keys), "repeats": len(keys) - len(set(keys)),
                "rss_dropped": self.rss.dropped, "cmd_dropped": self.cmd.dropped,
                "forwarded": self.rss.forwarded + self.cmd.forwarded,
                "seconds": time.monotonic() - t0, "sim": sim}

    def close(self):
        self.rss.close()
        self.cmd.close()
        self.obs.stop()
        for p in self.procs:
            p.kill()
        self.wire.close()


@pytest.fixture
def loop(tmp_path, monkeypatch):
    monkeypatch.setenv("CYCLONEDDS_URI", LOOPBACK_CYCLONEDDS_URI)
    made = []

    def make(p, shipped=False):
        made.append(LossyLoop(tmp_path, p, shipped))
        return made[-1]

    yield make
    for m in made:
        m.close()


def test_lockstep_with_retransmit_loses_no_slot(loop, tmp_path):
    """20 % of rss and of moves dropped: retransmissions fill every hole, J is exact."""
    scenario = short_scenario(tmp_path, 30)
    lossy = loop(0.0)
    args = ("-p", "slot_rate:=0.0", "-p", "retransmit_s:=0.1")
    clean = lossy.fly(scenario, 2, *args)
    lossy.set_loss(0.2)
    run = lossy.fly(scenario, 2, *args)
    ref = reference_returns(scenario, SEED, 2, lossy.ckpt)
    print(f"\nlockstep, p = 0.2: {run['rss_dropped']} rss and {run['cmd_dropped']} moves dropped, "
          f"{run['repeats']} rss re-published, {run['seconds']:.1f} s (lossless "
          f"{clean['seconds']:.1f} s); J {run['returns']} (reference {ref})")
    np.testing.assert_allclose(clean["returns"], ref, rtol=1e-9)
    assert run["rss_dropped"] > 0 and run["cmd_dropped"] > 0 and run["repeats"] > 0
    np.testing.assert_allclose(run["returns"], ref, rtol=1e-9)
    check_twists(lossy.obs.samples("cmd"))
    assert lossy.policy.proc.poll() is None and "Traceback" not in lossy.policy.stderr


def _realtime_ratios(lossy, scenario, episodes, p, rate):
    lossy.set_loss(p)
    run = lossy.fly(scenario, episodes, "-p", "clock:=realtime", "-p", f"slot_rate:={rate}")
    assert len(run["returns"]) == episodes, run["sim"].stderr
    # Episode 0 is warm-up: its first slots may tick before the sim's writer matched.
    ratios = optimal_ratio(scenario, SEED, episodes, run["returns"])[1:]
    return run, float(np.mean(ratios))


def test_realtime_loss_completes_and_costs_ratio(loop, tmp_path):
    """realtime at 30 Hz: the same policy_node flies 3 episodes without loss, then 3 with
    20 % of rss and moves dropped; both complete, every move is finite."""
    scenario = short_scenario(tmp_path, 30)
    lossy = loop(0.0)
    clean, clean_ratio = _realtime_ratios(lossy, scenario, 3, 0.0, 30.0)
    lost, lost_ratio = _realtime_ratios(lossy, scenario, 3, 0.2, 30.0)
    ideal = float(np.mean(optimal_ratio(scenario, SEED, 3,
                                        reference_returns(scenario, SEED, 3, lossy.ckpt))[1:]))
    print(f"\nrealtime 30 Hz, J / J* over episodes 1-2: lockstep reference {ideal:.4f}, "
          f"lossless {clean_ratio:.4f}, p = 0.2 {lost_ratio:.4f} "
          f"({lost['rss_dropped']} rss, {lost['cmd_dropped']} moves dropped); "
          f"degradation {clean_ratio - lost_ratio:+.4f}")
    assert clean["rss_dropped"] == clean["cmd_dropped"] == 0
    assert lost["rss_dropped"] > 0 and lost["cmd_dropped"] > 0
    assert 0 < lost_ratio <= 1 + 1e-6 and 0 < clean_ratio <= 1 + 1e-6
    check_twists(lossy.obs.samples("cmd"))
    # A lost rss is a jump in the stamps: policy_node restarts its window and flies on.
    assert "jumped" in lossy.policy.stderr and "Traceback" not in lossy.policy.stderr


@pytest.mark.slow
def test_realtime_loss_sweep(loop, tmp_path):
    """The figures of msg_docs/faults.md: J / J* against the share of samples dropped
    (both directions), the shipped policy, the heterogeneous scenario (T = 75), realtime
    at 20 Hz."""
    from uav_rl_ros.scenarios import config_dir

    scenario = config_dir() / "scenario_heterogeneous.yaml"
    lossy = loop(0.0, shipped=True)
    rows = []
    for p in (0.0, 0.05, 0.1, 0.2, 0.3, 0.5):
        run, ratio = _realtime_ratios(lossy, scenario, 3, p, 20.0)
        rows.append((p, ratio, run["rss_dropped"], run["cmd_dropped"]))
    print("\n  p    J/J*   rss dropped  moves dropped")
    for p, ratio, r, c in rows:
        print(f"{p:5.2f} {ratio:.4f} {r:8d} {c:12d}")
    check_twists(lossy.obs.samples("cmd"))
    assert all(0 < ratio <= 1 + 1e-6 for _, ratio, _, _ in rows)
    assert "Traceback" not in lossy.policy.stderr
