"""Hostile messages into policy_node and sim_node: random streams, never a bad output.

Two levels:

- the cores (PolicyCore, SimCore) fed long random streams in-process: every /uav/rss
  layout, stamp and value (NaN, inf, 1e308, subnormals, changed K, older, repeated and
  jumping stamps), rewards, episode events (random JSON and text) and checkpoint
  reloads; any exception is a failure, every move returned is finite with 0 <= z <= V;
  every slot sim_node would publish is finite;
- the node objects themselves (PolicyNode, SimNode) built in this process on a private
  DDS domain, their callbacks called with real message objects: nothing escapes as a
  swallowed exception (the ``guarded`` warning), and a plain cyclonedds reader on the
  domain sees only finite, in-range values on the wire.
"""
from __future__ import annotations

import json
import math
import sys

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from uav_rl_ros.nodes.common import BadMessage, parse_event
from uav_rl_ros.nodes.policy_core import PolicyCore, PolicyFactory
from uav_rl_ros.nodes.sim_core import SimCore
from uav_rl_ros.scenarios import load_scenario

from helpers.fuzz import ANY_FLOAT, JSONISH, NASTY_INTS, fuzz
from helpers.nodes import make_checkpoint, take, wait_for

pytestmark = pytest.mark.timeout(240)

K = 15

# (exception type name, message pattern) of known, unfixed bugs the property tests tolerate.
# The bugs this suite found are fixed; their regression tests are test_fixed_bug_* below.
KNOWN: list = []


def _known(exc) -> bool:
    import re

    return any(type(exc).__name__ == name and re.search(rx, str(exc)) for name, rx in KNOWN)


def _real_rows(n=12, seed=0):
    core = SimCore(load_scenario("heterogeneous"), seed, 1)
    rows = [core.begin_episode()[-1].payload.rss_dbw]
    for i in range(n - 1):
        rows.append([e for e in core.step(2.0, 0.3 * i) if e.kind == "slot"][0].payload.rss_dbw)
    return rows


ROWS = _real_rows()

ROW = st.integers(0, len(ROWS) - 1).map(lambda i: list(ROWS[i]))
VALUES = st.one_of(
    ROW,
    st.tuples(ROW, st.lists(st.tuples(st.integers(0, K - 1), ANY_FLOAT), min_size=1,
                            max_size=4)).map(
        lambda t: [v if i not in dict(t[1]) else dict(t[1])[i] for i, v in enumerate(t[0])]),
    st.tuples(ROW, st.integers(1, K)).map(lambda t: t[0][:t[1]]),
    st.lists(ANY_FLOAT, max_size=20),
)
STAMP = st.one_of(st.integers(0, 4).map(float), ANY_FLOAT,
                  NASTY_INTS.filter(lambda v: abs(v) < 1e300).map(float))
EVENT = st.one_of(
    st.text(max_size=40),
    JSONISH.map(json.dumps),
    st.fixed_dictionaries({"event": st.sampled_from(["start", "end", "x"]),
                           "horizon": st.one_of(st.integers(-2, 100), NASTY_INTS, JSONISH),
                           "max_step": st.one_of(ANY_FLOAT, JSONISH)}).map(
        lambda d: json.dumps(d)),
)
OP = st.one_of(
    st.tuples(st.just("next"), VALUES), st.tuples(st.just("next"), VALUES),
    st.tuples(st.just("next"), VALUES), st.tuples(st.just("new"), VALUES),
    st.tuples(st.just("restart"), VALUES), st.tuples(st.just("dup")),
    st.tuples(st.just("stamp"), STAMP, STAMP, VALUES,
              st.one_of(st.just(2), st.integers(0, 2**32 - 1))),
    st.tuples(st.just("reward"), ANY_FLOAT), st.tuples(st.just("episode"), EVENT),
    st.tuples(st.just("reload"), st.integers(0, 2)),
)
OPS = st.lists(OP, min_size=8, max_size=80)


class Stream:
    """Turns OPS into /uav/rss ``data``/``data_offset`` pairs and the other inputs."""

    def __init__(self):
        self.episode, self.slot, self.last = 0, -1, None

    def rss(self, op):
        kind = op[0]
        if kind == "next":
            self.slot += 1
        elif kind == "new":
            self.episode, self.slot = self.episode + 1, 0
        elif kind == "restart":
            self.episode, self.slot = 0, 0
        elif kind == "dup":
            return self.last
        if kind == "stamp":
            _, ep, slot, values, offset = op
            self.last = ([ep, slot] + list(values), offset)
        else:
            self.last = ([float(self.episode), float(self.slot)] + list(op[1]), 2)
        return self.last


def _check_move(move, core, v_before=None):
    """Finite, 0 <= z <= V, repeats included (a repeat is clipped to the V now in force;
    ``v_before`` is accepted for callers that pass it)."""
    if move is None:
        return
    assert math.isfinite(move.z) and math.isfinite(move.theta), move
    v = core.max_step
    assert 0.0 <= move.z <= v, (move, core.max_step)


@pytest.fixture(scope="module")
def ckpts(tmp_path_factory):
    d = tmp_path_factory.mktemp("ck")
    return [str(make_checkpoint(d / "a.safetensors", seed=1, hidden=(16, 16))),
            str(make_checkpoint(d / "b.safetensors", seed=2, hidden=(16, 16))),
            str(d / "missing.safetensors")]


def _drive_core(core, ops, ckpts):
    stream = Stream()
    v_seen = core.max_step
    for op in ops:
        v_seen = max(v_seen, core.max_step)
        try:
            _one_op(core, op, stream, ckpts, v_seen)
        except Exception as exc:  # noqa: BLE001 -- only the known bugs may pass
            if not _known(exc):
                raise


def _one_op(core, op, stream, ckpts, v_seen):
    if True:
        kind = op[0]
        if kind == "reward":
            _check_move(core.on_reward(op[1]), core)
        elif kind == "episode":
            try:
                event = parse_event(op[1])
            except BadMessage:
                return
            core.on_episode(event)
        elif kind == "reload":
            core.reload(ckpts[op[1]])
        else:
            got = stream.rss(op)
            if got is not None:
                _check_move(core.on_rss(*got), core, v_seen)


@pytest.mark.parametrize("policy", ["dpg", "es", "random", "hover"])
def test_policy_core_survives_any_stream(policy, ckpts):
    @fuzz(60 if policy in ("dpg", "es") else 25)
    @given(OPS, st.integers(0, 3))
    def run(ops, seed):
        factory = PolicyFactory(policy, ckpts[0] if policy == "dpg" else "", seed=seed,
                                noise_std=0.3 if seed == 3 else 0.0)
        _drive_core(PolicyCore(factory), ops, ckpts)

    run()


SCENARIOS = {
    "paper": dict(horizon=8),
    "random_channel": dict(horizon=8, channel=dict(shadowing_std_db=6.0, fading="rician",
                                                   rss_noise_std_db=3.0)),
    "mobile": dict(horizon=8, users=dict(count=5, region=[[40, 60], [40, 60]]),
                   mobility=dict(model="random_waypoint", speed=2.0)),
}


@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_sim_core_flies_any_move_to_finite_slots(name):
    from dataclasses import replace

    from uav_rl_ros.scenarios import scenario_from_dict

    scn = scenario_from_dict({"name": name, **SCENARIOS[name]})
    (xlo, xhi), (ylo, yhi) = scn.area

    @fuzz(40)
    @given(st.lists(st.tuples(ANY_FLOAT, ANY_FLOAT), min_size=1, max_size=30),
           st.integers(0, 3))
    def run(moves, seed):
        core = SimCore(replace(scn), seed, 0)
        events = core.begin_episode()
        for z, th in moves:
            zc, thc, problem = core.check_move(z, th)
            assert math.isfinite(zc) and math.isfinite(thc) and 0.0 <= zc <= scn.max_step
            assert (problem is None) == (math.isfinite(z) and math.isfinite(th) and zc == z)
            events = core.step(z, th)
            for e in events:
                if e.kind == "slot":
                    s = e.payload
                    assert np.isfinite(s.rss_dbw).all() and math.isfinite(s.reward)
                    x, y = s.position
                    assert xlo <= x <= xhi and ylo <= y <= yhi
                elif e.kind == "markers":
                    assert np.isfinite(e.payload).all()
                elif e.kind == "episode":
                    json.dumps(e.payload, allow_nan=False)
                elif e.kind == "truth":
                    json.loads(e.payload)

    run()


# --- the node objects, in this process, on a private domain ------------------------------

@pytest.fixture
def private_domain(monkeypatch):
    from uav_rl_ros.transport.testing import LOOPBACK_CYCLONEDDS_URI, claim_domain_id

    from helpers.nodes import Wire

    domain = claim_domain_id()
    monkeypatch.setenv("CYCLONEDDS_URI", LOOPBACK_CYCLONEDDS_URI)
    monkeypatch.setenv("ROS_DOMAIN_ID", str(domain))
    monkeypatch.setenv("UAV_RL_TRANSPORT", "dds")
    wire = Wire(domain)
    yield wire
    wire.close()


def _swallowed(stderr: str, topics) -> list:
    """Warnings of the ``guarded`` wrapper: a callback raised (a bug, not bad input)."""
    import re

    return [line for line in stderr.splitlines()
            if "(ignored)" in line and any(f"{t}: " in line for t in topics)
            and not any(f": {name}: " in line and re.search(rx, line) for name, rx in KNOWN)]


def test_policy_node_callbacks_publish_only_good_twists(private_domain, ckpts, capsys):
    from uav_rl_ros import transport
    from uav_rl_ros.nodes.policy_node import PolicyNode

    wire = private_domain
    cmd = wire.reader("rt/uav/cmd_move", "Twist", depth=100000)
    node = PolicyNode(["--ros-args", "-p", f"checkpoint:={ckpts[0]}"])
    try:
        wait_for(lambda: node.pub.get_subscription_count() > 0, what="the raw reader")
        m = {name: transport.msg(name) for name in (
            "std_msgs/msg/Float64MultiArray", "std_msgs/msg/MultiArrayLayout",
            "std_msgs/msg/MultiArrayDimension", "std_msgs/msg/String", "std_msgs/msg/Float64")}

        def rss_msg(data, offset):
            k = max(0, len(data) - 2)
            dim = m["std_msgs/msg/MultiArrayDimension"](label="users", size=k, stride=k)
            return m["std_msgs/msg/Float64MultiArray"](
                layout=m["std_msgs/msg/MultiArrayLayout"](dim=[dim], data_offset=offset),
                data=[float(v) for v in data])

        sent = [0]

        @fuzz(40)
        @given(OPS)
        def run(ops):
            stream = Stream()
            for op in ops:
                kind = op[0]
                if kind == "reward":
                    node.on_reward(m["std_msgs/msg/Float64"](data=op[1]))
                elif kind == "episode":
                    node.on_episode(m["std_msgs/msg/String"](data=op[1]))
                elif kind == "reload":
                    node.on_checkpoint(m["std_msgs/msg/String"](data=ckpts[op[1]]))
                else:
                    got = stream.rss(op)
                    if got is not None:
                        node.on_rss(rss_msg(*got))
                        sent[0] += 1

        run()
        got = []
        wait_for(lambda: got.extend(take(cmd, 100000)) or len(got) >= node.core.moves,
                 what="the published moves")
    finally:
        node.node.shutdown()
    from helpers.faults import check_twists

    err = capsys.readouterr().err
    assert check_twists(got, max_step=sys.float_info.max) >= node.core.moves > 0
    # z <= V holds for the V in force when each move was made; V changes with the events.
    assert _swallowed(err, ["/uav/rss", "/uav/reward", "/trainer/checkpoint"]) == []
    print(f"\n{sent[0]} rss messages, {len(got)} moves on the wire, all finite")


@pytest.mark.parametrize("clock", ["lockstep", "realtime"])
def test_sim_node_callbacks_publish_only_finite_slots(private_domain, tmp_path, capsys, clock):
    from uav_rl_ros import transport
    from uav_rl_ros.nodes.sim_node import SimNode

    from helpers.faults import short_scenario

    wire = private_domain
    readers = {"rss": wire.reader("rt/uav/rss", "F64Array", depth=100000),
               "pose": wire.reader("rt/uav/pose", "PointStamped", depth=100000),
               "reward": wire.reader("rt/uav/reward", "Float64", depth=100000)}
    node = SimNode(["--ros-args", "-p", f"scenario:={short_scenario(tmp_path, 6, 4)}",
                    "-p", f"clock:={clock}",
                    "-p", f"slot_rate:={0.0 if clock == 'lockstep' else 10.0}"])
    Twist, Vector3 = transport.msg("geometry_msgs/msg/Twist"), transport.msg("geometry_msgs/msg/Vector3")
    flown = [0]
    try:
        wait_for(lambda: node.pub_rss.get_subscription_count() > 0, what="the raw reader")
        if clock == "lockstep":
            # A move writer stands in for policy_node: lockstep starts once one is matched.
            cmd = wire.writer("rt/uav/cmd_move", "Twist")
            wait_for(lambda: node.on_service() or node._started, what="slot 0")
            del cmd
        else:
            node.on_tick()

        @fuzz(40)
        @given(st.lists(st.tuples(*[ANY_FLOAT] * 6), min_size=1, max_size=12))
        def run(moves):
            for lx, ly, lz, ax, ay, az in moves:
                node.on_move(Twist(linear=Vector3(x=lx, y=ly, z=lz),
                                   angular=Vector3(x=ax, y=ay, z=az)))
                if clock == "realtime":
                    node.on_tick()
                flown[0] += 1

        run()
        slots = node.core._index
        got = {k: [] for k in readers}
        wait_for(lambda: [got[k].extend(take(r, 100000)) for k, r in readers.items()]
                 and len(got["rss"]) >= slots, what="the published slots")
    finally:
        node.node.shutdown()
    err = capsys.readouterr().err
    assert slots >= flown[0] + 1
    assert all(np.isfinite(s.data).all() for s in got["rss"])
    assert all(math.isfinite(s.data) for s in got["reward"])
    xy = np.array([(p.point.x, p.point.y) for p in got["pose"]])
    assert np.isfinite(xy).all() and ((xy >= 0) & (xy <= 100)).all()
    assert _swallowed(err, ["/uav/cmd_move"]) == []
    assert "non-finite move" in err


# --- known bugs, reported ----------------------------------------------------------------

def _rows_then_event(core, event, upto=12):
    from uav_rl_ros.nodes.common import rss_data

    moves = []
    for t in range(upto):
        if t == 5:
            core.on_episode(event)
        core.on_reward(0.1)
        moves.append(core.on_rss(rss_data(0, t, ROWS[0])))
    return moves


@pytest.mark.parametrize("policy, v", [("dpg", 1.1e15), ("es", 1e12)])
def test_fixed_bug_huge_max_step_stalls_the_policy(policy, v, ckpts):
    core = PolicyCore(PolicyFactory(policy, ckpts[0] if policy == "dpg" else ""))
    moves = _rows_then_event(core, {"event": "start", "horizon": 75, "max_step": v})
    assert all(m is not None for m in moves)


def test_fixed_bug_huge_int_max_step(ckpts):
    core = PolicyCore(PolicyFactory("hover"))
    core.on_episode({"event": "start", "horizon": 75, "max_step": 10**400})
    assert core.max_step == 2.0


def test_fixed_bug_repeat_after_v_shrinks(ckpts):
    from uav_rl_ros.nodes.common import rss_data

    core = PolicyCore(PolicyFactory("dpg", ckpts[0]))
    for t in range(3):
        first = core.on_rss(rss_data(0, t, ROWS[t]))
    assert first.z > 1.0
    core.on_episode({"event": "start", "horizon": 75, "max_step": 1.0})
    again = core.on_rss(rss_data(0, 2, ROWS[2]))
    assert again.repeat and again.z <= core.max_step
