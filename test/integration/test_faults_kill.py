"""kill -9 of a node process while the loop runs, then a restart: the others keep going.

Real node processes over Cyclone DDS on loopback, each test on its own ROS domain. The
test joins the domain as a raw cyclonedds participant (its own type definitions) and
checks every /uav/cmd_move it sees: finite, 0 <= z <= V, only linear.x and angular.z.
The recorder's kill -9 is test_record_nodes.py::test_kill_9_keeps_all_but_the_last_second.
"""
from __future__ import annotations

import json
import re
import signal
import threading
import time

import numpy as np
import pytest
import yaml

from uav_rl_ros.transport.testing import LOOPBACK_CYCLONEDDS_URI

from helpers.faults import Observer, check_twists, reference_returns, rss_key, short_scenario
from helpers.nodes import NodeProc, Wire, make_checkpoint, node_env, wait_for

HORIZON = 40


@pytest.fixture
def domain(monkeypatch):
    """(env for node processes, observer on the same domain, list of procs to kill)."""
    env = node_env()
    monkeypatch.setenv("CYCLONEDDS_URI", LOOPBACK_CYCLONEDDS_URI)
    wire = Wire(int(env["ROS_DOMAIN_ID"]))
    obs = Observer(wire)
    procs = []
    yield env, obs, procs
    obs.stop()
    for p in procs:
        p.kill()
    wire.close()


def _returns(log: str) -> list:
    return [float(j) for j in re.findall(r"episode \d+: J = ([0-9.eE+-]+) bit/s/Hz", log)]


def test_kill_9_sim_mid_episode_then_restart(domain, tmp_path):
    """sim_node dies in episode 1; the restarted one starts again at episode 0 (older ids):
    policy_node takes that as a new episode (window reset) and flies exactly what a fresh
    policy flies, so the restarted sim's J equals the in-process reference."""
    env, obs, procs = domain
    scenario = short_scenario(tmp_path, HORIZON)
    ckpt = make_checkpoint(tmp_path / "p.safetensors", seed=3)
    obs.add("cmd", "rt/uav/cmd_move", "Twist")
    obs.add("rss", "rt/uav/rss", "F64Array")
    obs.add("episode", "rt/uav/episode", "String", latched=True)
    obs.start()
    policy = NodeProc("policy_node", ["--ros-args", "-p", f"checkpoint:={ckpt}"], env)
    procs.append(policy)
    policy.wait_line("answering")
    sim_args = ["--ros-args", "-p", f"scenario:={scenario}", "-p", "seed:=2"]
    sim = NodeProc("sim_node", sim_args + ["-p", "slot_rate:=40.0"], env)
    procs.append(sim)
    obs.wait(lambda o: any(rss_key(s)[0] == 1 and rss_key(s)[1] >= 10 for s in o.samples("rss")),
             what="episode 1, slot 10")
    sim.proc.send_signal(signal.SIGKILL)
    sim.proc.wait(10)
    killed_at = max(rss_key(s) for s in obs.samples("rss"))
    time.sleep(0.5)                      # what was in flight has arrived
    t_restart = time.monotonic()
    again = NodeProc("sim_node", sim_args + ["-p", "episodes:=2", "-p", "slot_rate:=0.0",
                                             "-p", "exit_when_done:=true"], env)
    procs.append(again)
    assert again.wait(60) == 0, again.stderr
    time.sleep(0.3)
    ends = [json.loads(s.data) for s in obs.samples("episode", since=t_restart)]
    got = [e["return"] for e in ends if e["event"] == "end"]
    ref = reference_returns(scenario, 2, 2, ckpt)
    print(f"\nsim killed at (episode, slot) {killed_at}; restarted sim J {got}, reference {ref}")
    assert len(got) == 2 and len(_returns(again.stderr)) == 2
    np.testing.assert_allclose(got, ref, rtol=1e-9)
    after = [rss_key(s) for s in obs.samples("rss", since=t_restart)]
    assert after[0] == (0, 0) and (1, HORIZON) in after
    assert check_twists(obs.samples("cmd")) >= HORIZON + 10 + 2 * HORIZON
    assert policy.proc.poll() is None, policy.stderr
    assert policy.stop() == 0 and "Traceback" not in policy.stderr


def _poses(obs, since=-np.inf):
    return [(t, (p.point.x, p.point.y)) for t, p in obs.timed("pose") if t >= since]


def test_kill_9_policy_realtime_sim_hovers_until_commands_return(domain, tmp_path):
    """realtime at 20 Hz: with policy_node dead the UAV holds its position slot after slot;
    a restarted policy_node's first move is flown at the next tick or so."""
    env, obs, procs = domain
    scenario = short_scenario(tmp_path, 1000, name="long")   # no episode end in the test
    ckpt = make_checkpoint(tmp_path / "p.safetensors", seed=3)
    obs.add("cmd", "rt/uav/cmd_move", "Twist")
    obs.add("pose", "rt/uav/pose", "PointStamped")
    obs.add("rss", "rt/uav/rss", "F64Array")
    obs.start()
    policy_args = ["--ros-args", "-p", f"checkpoint:={ckpt}"]
    policy = NodeProc("policy_node", policy_args, env)
    procs.append(policy)
    policy.wait_line("answering")
    sim = NodeProc("sim_node", ["--ros-args", "-p", f"scenario:={scenario}",
                                "-p", "clock:=realtime", "-p", "slot_rate:=20.0"], env)
    procs.append(sim)
    obs.wait(lambda o: len(o.samples("cmd")) >= 10, what="ten moves")
    policy.proc.send_signal(signal.SIGKILL)
    policy.proc.wait(10)
    t_kill = time.monotonic()
    time.sleep(1.5)                      # 30 slots without a policy
    t_restart = time.monotonic()
    hover = _poses(obs, since=t_kill)
    last_cmd = max(t for t, _ in obs.timed("cmd"))
    # A move already on the wire at the kill may still be flown at the next tick.
    settled = [xy for t, xy in hover if t > last_cmd + 0.1]
    again = NodeProc("policy_node", policy_args, env)
    procs.append(again)
    first = obs.wait(lambda o: [t for t, _ in o.timed("cmd") if t > t_restart], timeout=30,
                     what="a move from the restarted policy_node")[0]
    obs.wait(lambda o: len([1 for t, _ in o.timed("pose") if t > first]) >= 12, what="slots")
    # Slots from the first answer seen on the wire to the first pose off the hover point.
    moved = [xy for _, xy in _poses(obs, since=first)]
    slots_to_move = next((i for i, xy in enumerate(moved) if settled and xy != settled[-1]), None)
    rss_during = [rss_key(s)[1] for s in obs.samples("rss", since=t_kill)]
    print(f"\nhover: {len(settled)} slots at {settled[0] if settled else None}; the restarted "
          f"policy's first move flown {slots_to_move} slot(s) after it was seen")
    assert len(settled) >= 20 and len(set(settled)) == 1
    assert np.diff(rss_during).min() == 1        # sim_node ticked on, slot after slot
    assert slots_to_move is not None and slots_to_move <= 3
    check_twists(obs.samples("cmd"))
    assert again.stop() == 0 and "Traceback" not in again.stderr
    assert sim.stop() == 0 and "Traceback" not in sim.stderr


def _trainer_config(tmp_path):
    config = tmp_path / "train.yaml"
    config.write_text(yaml.safe_dump(dict(
        name="faults", hidden=[32, 32], learning_starts=32, batch_size=16, buffer_size=10000,
        num_envs=1, updates_per_step=1.0, critic_warmup=0, train_scenarios=["heterogeneous"],
        val_episodes=2)))
    return config


class CheckpointWatcher:
    """Loads every checkpoint file of ``out`` over and over while the trainer writes them."""

    def __init__(self, out):
        self.out = out
        self.loads = 0
        self.failures = []
        self.progress = []      # (file name, episodes, updates) in load order
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def check_once(self):
        from uav_rl_ros.learner.agent import load_agent
        from uav_rl_ros.learner.checkpoint import CheckpointError

        for path in sorted(self.out.glob("*.safetensors")):
            try:
                _, progress = load_agent(path)
            except FileNotFoundError:
                continue         # replaced between glob and open: os.replace, not a half file
            except CheckpointError as exc:
                if "not found" in str(exc):
                    continue
                self.failures.append(f"{path.name}: {exc}")
                continue
            self.loads += 1
            self.progress.append((path.name, progress["episodes"], progress["updates"]))

    def _run(self):
        while not self._stop.is_set():
            if self.out.is_dir():
                self.check_once()
            time.sleep(0.01)

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join(10)


@pytest.mark.slow
def test_kill_9_trainer_resumes_from_the_last_checkpoint(domain, tmp_path):
    """trainer_node writes checkpoints every 0.2 s while a lockstep loop runs; every file
    present at any moment loads; after kill -9 the restart resumes from the file on disk
    and its counters go on from there."""
    from uav_rl_ros.learner.agent import load_agent

    env, obs, procs = domain
    out = tmp_path / "run"
    args = ["--ros-args", "-p", f"config:={_trainer_config(tmp_path)}", "-p", f"out_dir:={out}",
            "-p", "checkpoint_every_s:=0.2", "-p", "flying_policy:=''"]
    ckpt = make_checkpoint(tmp_path / "p.safetensors", seed=3)
    trainer = NodeProc("trainer_node", args, env)
    policy = NodeProc("policy_node", ["--ros-args", "-p", f"checkpoint:={ckpt}"], env)
    procs += [trainer, policy]
    trainer.wait_line("training config")
    policy.wait_line("answering")
    sim = NodeProc("sim_node", ["--ros-args", "-p", f"scenario:={short_scenario(tmp_path, 20)}",
                                "-p", "slot_rate:=100.0"], env)
    procs.append(sim)
    with CheckpointWatcher(out) as watch:
        wait_for(lambda: len(re.findall(r"checkpoint: .* [1-9]\d* updates", trainer.stderr)) >= 3,
                 timeout=60, what="three checkpoints with updates")
        trainer.proc.send_signal(signal.SIGKILL)
        trainer.proc.wait(10)
        time.sleep(0.2)
    watch.check_once()
    assert watch.failures == [] and watch.loads >= 3, watch.failures
    _, on_disk = load_agent(out / "checkpoint.safetensors")
    _, policy_disk = load_agent(out / "policy.safetensors")
    assert on_disk["updates"] > 0
    # Counters only ever grow, file by file, up to the kill.
    for name in ("checkpoint.safetensors", "policy.safetensors"):
        seen = [(e, u) for n, e, u in watch.progress if n == name]
        assert seen == sorted(seen) and seen[-1] <= (on_disk["episodes"], on_disk["updates"])
    leftovers = sorted(p.name for p in out.iterdir() if p.name.endswith(".tmp"))

    again = NodeProc("trainer_node", args, env)
    procs.append(again)
    again.wait_line(rf"resumed from .*checkpoint.safetensors at episode {on_disk['episodes']} "
                    rf"\({on_disk['updates']} updates\)")
    line = again.wait_line(r"checkpoint: .* \d+ updates", timeout=60)
    wait_for(lambda: load_agent(out / "checkpoint.safetensors")[1]["updates"] > on_disk["updates"],
             timeout=60, what="updates beyond the resumed count")
    assert again.stop() == 0 and "Traceback" not in again.stderr
    _, final = load_agent(out / "checkpoint.safetensors")
    print(f"\nkilled at episodes {on_disk['episodes']}, updates {on_disk['updates']} "
          f"(policy file {policy_disk['updates']}); {watch.loads} loads while training, none "
          f"failed; leftover temp files {leftovers}; after restart: {line.split('checkpoint: ')[1]}; "
          f"final episodes {final['episodes']}, updates {final['updates']}")
    assert final["episodes"] >= on_disk["episodes"] and final["updates"] > on_disk["updates"]
    assert sim.stop() == 0 and policy.stop() == 0


def test_resumed_trainer_counts_transitions_on(tmp_path):
    """What a restarted trainer_node writes: every progress counter goes on from the
    checkpoint it resumed (no DDS: the trainer core fed one short episode per process)."""
    import dataclasses

    from uav_rl_ros.learner.agent import load_agent
    from uav_rl_ros.learner.config import TrainConfig
    from uav_rl_ros.nodes.common import rss_data
    from uav_rl_ros.nodes.sim_core import SimCore
    from uav_rl_ros.nodes.trainer_core import TrainerCore
    from uav_rl_ros.scenarios import load_scenario

    cfg = TrainConfig(hidden=[16], num_envs=1, buffer_size=1000, learning_starts=4, batch_size=4,
                      train_scenarios=["heterogeneous"], val_episodes=2)
    scn = dataclasses.replace(load_scenario("heterogeneous"), horizon=6)

    def one_episode(core, seed):
        sim = SimCore(scn, seed, 1)
        events = sim.begin_episode()
        while events:
            for e in events:
                if e.kind == "episode":
                    core.on_episode(e.payload)
                elif e.kind == "slot":
                    core.on_reward(e.payload.reward)
                    core.on_rss(rss_data(e.payload.episode, e.payload.slot, e.payload.rss_dbw))
            if not sim.in_episode:
                break
            core.on_move(1.5, 0.3)
            events = sim.step(1.5, 0.3)
        return load_agent(core.checkpoint())[1]

    first = one_episode(TrainerCore(cfg, tmp_path / "run"), 0)
    second = one_episode(TrainerCore(cfg, tmp_path / "run", resume=True), 1)
    assert first["transitions"] == scn.horizon and first["episodes"] == 1
    assert second["episodes"] == 2 and second["updates"] > first["updates"]
    assert second["transitions"] == 2 * scn.horizon


@pytest.mark.parametrize("node", ["sim_node", "policy_node"])
def test_ctrl_c_during_start_up_is_a_quiet_exit_0(node):
    # The console entry point (what `ros2 run` starts) installs its handlers before the node
    # module imports numpy, torch and the middleware; a signal inside those imports used to
    # end in a KeyboardInterrupt traceback and exit 130.
    import subprocess
    import sys
    env = node_env()
    code = (f"import sys; sys.argv[0] = {node!r}; "
            f"from uav_rl_ros.nodes.entry import {node}; sys.exit({node}())")
    # Across the start-up (a signal inside cyclonedds' imports once became a RuntimeError
    # traceback: test_a_signal_inside_the_imports_is_a_clean_stop_not_an_exception).
    for delay in (0.1, 0.3, 0.5, 0.7, 0.9, 1.1):
        proc = subprocess.Popen([sys.executable, "-c", code], env=env, stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True)
        time.sleep(delay)
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=30)
        assert proc.returncode == 0 and "Traceback" not in err, (delay, err)


def test_ctrl_c_right_after_uav_rl_launch_is_a_quiet_exit_0():
    # uav-rl launch forwards the Ctrl-C to nodes that may still be importing; it used to start
    # them as `python -m uav_rl_ros.nodes.<node>`, past entry.py's early handlers, and printed
    # their KeyboardInterrupt tracebacks and exit 254 (seen at 0.45 s after the start).
    import subprocess
    import sys
    for delay in (0.3, 0.6, 0.9, 1.4):
        # As the uav-rl console script starts it (uav_rl_ros.__main__:main).
        proc = subprocess.Popen([sys.executable, "-m", "uav_rl_ros", "launch"], env=node_env(),
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        time.sleep(delay)
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=60)
        assert "Traceback" not in err, (delay, err)
        # 0 once the nodes run (sim_node's exit code); 130 for a Ctrl-C before they start,
        # inside the CLI's own imports, as any interrupted command.
        assert proc.returncode == 0 or (proc.returncode == 130 and "interrupted" in err), \
            (delay, proc.returncode, err)


def test_a_signal_inside_the_imports_is_a_clean_stop_not_an_exception(monkeypatch):
    """Found on the real Jazzy under `ros2 run`: a Ctrl-C while cyclonedds was setting up its
    classes became 'RuntimeError: Error calling __set_name__' (the handler raised SystemExit
    there, exit 1), or was swallowed and the node ran on. Here the signal comes at exactly
    that point of an import: the node is asked to stop, nothing raises."""
    import importlib
    import os
    import types

    from uav_rl_ros.nodes import entry
    from uav_rl_ros.transport.common import shutdown_event

    class _Descriptor:
        def __set_name__(self, owner, name):
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.05)              # the handler runs within this call

    def importing(name):
        type("Model", (), {"field": _Descriptor()})     # as cyclonedds.idl does on import
        return types.SimpleNamespace(main=lambda: "stopped" if shutdown_event.is_set()
                                     else "flying")

    saved = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    monkeypatch.setattr(importlib, "import_module", importing)
    monkeypatch.setattr(entry, "_signalled", False, raising=False)
    try:
        assert entry._run("policy_node") == "stopped"
    finally:
        shutdown_event.clear()
        for s, h in saved.items():
            signal.signal(s, h)


def test_a_second_signal_inside_the_first_handler_does_not_hang():
    """Found by the Ctrl-C test below, once in 60 runs on a busy machine: the second SIGINT
    landed while the first one's handler was inside Event.set, holding its lock; Python ran
    the handler again there and it waited on that lock for ever (py-spy: handler ->
    Event.set -> handler -> Event.set). Here the second signal is sent from inside set()."""
    import subprocess
    import sys
    code = """if True:
        import os, signal, threading, time
        from uav_rl_ros.transport import common

        class SecondSignalInside(threading.Event):
            def set(self):
                with self._cond:
                    os.kill(os.getpid(), signal.SIGINT)
                    for _ in range(10000):     # bytecodes: a pending handler runs here
                        pass
                    self._flag = True
                    self._cond.notify_all()

        common.shutdown_event = SecondSignalInside()
        common.install_signal_handlers()
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.2)
        print("stopping" if common.shutdown_event.is_set() else "running")
    """
    try:
        out = subprocess.run([sys.executable, "-c", code], env=node_env(), capture_output=True,
                             text=True, timeout=30)
    except subprocess.TimeoutExpired:
        pytest.fail("the second signal's handler waited on the first one's lock")
    assert out.returncode == 0 and out.stdout.strip() == "stopping", out


@pytest.mark.parametrize("node,ready", [("sim_node", r"scenario \w+: K ="),
                                        ("policy_node", r"policy .*; answering")])
def test_a_second_ctrl_c_while_leaving_is_still_exit_0(node, ready):
    # `ros2 launch` + Ctrl-C delivers SIGINT twice: the terminal's to the process group, then
    # launch's own to each node. The second, while the node tore down or Python finalised
    # (which puts the default handler back), killed it by signal: "process has died
    # [exit code -2]" (exit 130 under a shell).
    import subprocess
    import sys
    code = (f"import sys; sys.argv[0] = {node!r}; "
            f"from uav_rl_ros.nodes.entry import {node}; sys.exit({node}())")
    for gap in (0.05, 0.3):
        proc = subprocess.Popen([sys.executable, "-c", code], env=node_env(),
                                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        lines = []
        for line in proc.stderr:
            lines.append(line)
            if re.search(ready, line):
                break
        proc.send_signal(signal.SIGINT)
        time.sleep(gap)
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
        try:
            err = "".join(lines) + proc.communicate(timeout=30)[1]
        except subprocess.TimeoutExpired:
            proc.kill()          # (a hung node was left behind; see the test above)
            raise
        assert proc.returncode == 0 and "Traceback" not in err, (gap, proc.returncode, err)
