# Copyright 2026 uav_rl_ros maintainers
#
# Licensed under the Apache License, Version 2.0 (the "License");
# you may not use this file except in compliance with the License.
# You may obtain a copy of the License at
#
#     http://www.apache.org/licenses/LICENSE-2.0
#
# Unless required by applicable law or agreed to in writing, software
# distributed under the License is distributed on an "AS IS" BASIS,
# WITHOUT WARRANTIES OR CONDITIONS OF ANY KIND, either express or implied.
# See the License for the specific language governing permissions and
# limitations under the License.

"""Experience replay from disk: fill the replay buffer from recorded tracking runs (MCAP).

Each recorded episode is replayed through the same difference window and state builder
the live agent uses, so a transition from a log is the transition the agent would have
stored had it flown that episode itself. Episodes of equal length and K are rebuilt
together, batched, which is what lets 10,000 episodes load in well under a minute.
With the paper's random warm-up, the first L transitions of an episode are left out, as
the live learner leaves them out.

`simulate_to_bag` goes the other way: it flies a policy through simulated episodes and
writes them as the tracking run recorder_node would have recorded of sim_node, so logs
can be made (for tests, benchmarks, offline training) without any middleware.
"""
from __future__ import annotations

from collections import defaultdict
from pathlib import Path

import numpy as np

from ..features import DifferenceWindow
from ..loaders import RSS_LIMIT_DBW, json_altitude, json_area
from .agent import build_state
from .dpg import learning_reward
from .config import ConfigError


class LogsError(ConfigError):
    """`--from-logs` names nothing readable (a ConfigError: `uav-rl train` prints one line)."""


def log_files(path) -> list[Path]:
    """Return the .mcap files of a file, a bag directory or a directory tree of them."""
    p = Path(path)
    if p.is_file():
        return [p]
    if not p.is_dir():
        raise LogsError(f"logs {str(p)!r}: no such file or directory")
    return sorted(x for x in p.rglob("*.mcap") if x.is_file())


def move_to_action(z, theta, frame, action: str, max_step: float) -> np.ndarray:
    """Invert `networks.to_move` (+ the egocentric frame) for a recorded Twist."""
    from .networks import DISC_FULL, DISC_LOG_K

    z = np.clip(z, 0.0, max_step) / max_step
    if action == "polar_sigmoid":
        return np.stack([z, np.mod(theta, 2 * np.pi) / (2 * np.pi)], -1)
    if action == "disc_log":
        with np.errstate(divide="ignore"):
            z = np.clip(1.0 + np.log(z) / DISC_LOG_K, 0.0, 1.0)
    rel = theta - frame
    return DISC_FULL * np.stack([z * np.cos(rel), z * np.sin(rel)], -1)


def episode_arrays(ep, max_step_default: float = 2.0):
    """(rss (n, K), moves (n-1, 2), reward (n-1,), V) of the longest clean prefix, or None."""
    rss, moves, reward = ep.rss_db, ep.moves, ep.reward
    n = len(rss)
    if n < 2 or len(ep.slot) != n or ep.slot[0] != 0:
        return None
    with np.errstate(invalid='ignore'):       # NaN compares False: not ok either way
        ok = np.isfinite(rss).all(axis=1) & (np.abs(rss) <= RSS_LIMIT_DBW).all(axis=1)
    # A negative sum rate is not one (log_diff would store it as a -270 reward).
    ok[1:] &= (np.isfinite(moves).all(axis=1) & np.isfinite(reward) & (reward >= 0)
               & (np.diff(ep.slot) == 1))
    bad = np.flatnonzero(~ok)
    m = int(bad[0]) if bad.size else n
    if m < 2:
        return None
    v = max_step_default
    if ep.start_event and isinstance(ep.start_event.get("max_step"), (int, float)):
        v = float(ep.start_event["max_step"])
    return rss[:m], moves[:m - 1], reward[:m - 1], v


def transitions(cfg, state_dim: int, rss: np.ndarray, moves: np.ndarray, reward: np.ndarray,
                horizon: int, max_step: float, complete: np.ndarray,
                reward0: np.ndarray | None = None,
                start=(10.0, 10.0), area=((0.0, 100.0), (0.0, 100.0)), altitude=None):
    """Batched rebuild: rss (N, n, K), moves (N, n-1, 2), reward (N, n-1) -> buffer arrays.

    reward0 (N,): R_0 at q_0 where recorded (NaN where not), the previous reward of slot 1
    (and the first point of the 'robust' state's rate fit). start ((2,) or (N, 2)) and area:
    where the UAV began and flies, for the 'robust' state's first probe towards the centre;
    altitude: the UAV's, for its step gain (None: the area's alone).
    """
    N, n, _ = rss.shape
    first_prev = (reward[:, 0] if reward0 is None
                  else np.where(np.isfinite(reward0), reward0, reward[:, 0]))
    win = DifferenceWindow(cfg.window)
    win.reset(rss[:, 0], first_prev)
    start = np.broadcast_to(np.asarray(start, float), (N, 2))
    s, frame = build_state(win, cfg, horizon, max_step, start, area, altitude)
    out_s, out_a, out_r, out_s2, out_d = [], [], [], [], []
    # The live learner stores no transition of the random warm-up moves (footnote 2).
    warm = cfg.window if cfg.random_warmup else 0
    for t in range(n - 1):
        z = np.clip(moves[:, t, 0], 0.0, max_step)
        th = moves[:, t, 1]
        a = move_to_action(z, th, frame, cfg.action, max_step)
        win.push(rss[:, t + 1], np.stack([z * np.cos(th), z * np.sin(th)], -1), reward[:, t])
        s2, frame = build_state(win, cfg, horizon, max_step, start, area, altitude)
        if t >= warm:
            out_s.append(s)
            out_a.append(a)
            out_s2.append(s2)
            # Without a recorded R_0 (older sim_node, or a reader that does not pass it
            # on), a shaped first reward (log_diff) is taken as 0.
            out_r.append(learning_reward(cfg, reward[:, t],
                                         reward[:, t - 1] if t > 0 else first_prev))
            last = (t == n - 2)
            out_d.append(np.where(complete & last & (n - 1 == horizon), 1.0, 0.0))
        s = s2
    if not out_s:
        empty = np.zeros((0, state_dim))
        return empty, np.zeros((0, 2)), np.zeros(0), empty.copy(), np.zeros(0)

    def cat(xs):
        return np.concatenate(xs, axis=0)

    S, S2 = cat(out_s), cat(out_s2)
    if S.shape[1] < state_dim:   # the paper state of a smaller K, padded as in training
        S = np.pad(S, ((0, 0), (0, state_dim - S.shape[1])))
        S2 = np.pad(S2, ((0, 0), (0, state_dim - S2.shape[1])))
    return S, cat(out_a), cat(out_r), S2, cat(out_d)


def fill_buffer_from_logs(trainer, path) -> int:
    """Add every usable transition of the tracking runs under `path`; returns how many."""
    from ..bag.errors import BagError
    from ..bag.tracking import NotATrackingRun, read_tracking_run

    cfg = trainer.cfg
    groups: dict = defaultdict(list)
    skipped = 0
    files = log_files(path)
    if not files:
        raise LogsError(f"logs {str(path)!r}: no .mcap file under it{_why_no_mcap(path)}")
    for f in files:
        try:
            episodes = read_tracking_run(f)
        except NotATrackingRun:
            skipped += 1
            continue
        except BagError as e:
            trainer.log(f"skipping {f}: {e}")
            skipped += 1
            continue
        for ep in episodes:
            arr = episode_arrays(ep)
            if arr is None:
                continue
            rss, moves, reward, v = arr
            horizon = int(ep.horizon or (len(rss) - 1))
            # R_0, the /uav/reward before slot 0's /uav/rss, where the reader provides it.
            r0 = getattr(ep, "reward0", None)
            r0 = float(r0) if isinstance(r0, (int, float, np.floating)) else np.nan
            # Where the UAV began (its own position, not hidden): the start event's,
            # else /uav/pose.
            start = (ep.start_event or {}).get("start")
            if not (isinstance(start, list) and len(start) == 2):
                start = ep.pose[0] if np.isfinite(ep.pose[0]).all() else (10.0, 10.0)
            area = _event_area(ep.start_event)
            altitude = json_altitude((ep.start_event or {}).get("altitude"))
            groups[(rss.shape, horizon, v, area, altitude)].append(
                (rss, moves, reward, bool(ep.complete), r0, np.asarray(start, float)))
    added = 0
    for (shape, horizon, v, area, altitude), eps in groups.items():
        if cfg.state == "paper" and shape[1] * cfg.window > trainer.state_dim:
            continue   # more users than the paper network was built for
        for i in range(0, len(eps), 4096):
            chunk = eps[i:i + 4096]
            rss = np.stack([e[0] for e in chunk])
            moves = np.stack([e[1] for e in chunk])
            reward = np.stack([e[2] for e in chunk])
            complete = np.array([e[3] for e in chunk])
            reward0 = np.array([e[4] for e in chunk])
            starts = np.stack([e[5] for e in chunk])
            S, A, R, S2, D = transitions(cfg, trainer.state_dim, rss, moves, reward, horizon, v,
                                         complete, reward0, starts, area, altitude)
            trainer.buffer.add(S, A, R, S2, D)
            added += len(R)
    if skipped:
        trainer.log(f"{skipped} file(s) under {path} were not tracking runs")
    if not added:
        # Asked to learn from these logs, and there is nothing in them to learn from.
        raise LogsError(f"logs {str(path)!r}: no usable transition in its {len(files)} .mcap "
                        f"file(s) ({skipped} not tracking runs; a tracking run needs /uav/rss, "
                        "/uav/reward and moves, msg_docs/topics.md)")
    return added


def _why_no_mcap(path) -> str:
    """': storage 'sqlite3' is not MCAP' and the like, where a bag's metadata says why."""
    from ..bag.errors import BagError
    from ..bag.reader import _resolve_dir

    p = Path(path)
    if not (p / "metadata.yaml").is_file():
        return ""
    try:
        _resolve_dir(p)
    except BagError as e:
        return f" ({str(e).removeprefix(f'{p}: ')})"
    return ""


def _event_area(event) -> tuple:
    """Return the area a recorded start event names, else the paper's [0, 100]^2.

    sim_node's start events carry it; every recording made before flew [0, 100]^2.
    """
    # The live nodes' own check, so a recording is read with the area they would have flown.
    area = json_area(event.get("area")) if isinstance(event, dict) else None
    return DEFAULT_AREA if area is None else area


DEFAULT_AREA = ((0.0, 100.0), (0.0, 100.0))


# ---------------------------------------------------------------------------- simulated logs

def _block_users(scenario, n: int, seed: int, block: int):
    from ..evaluate import block_seed, eval_users

    # Block 0 is exactly `uav-rl eval --seed seed`'s users; later blocks get sim_node's seeds.
    s = block_seed(seed, block)
    return eval_users(scenario, n, s), s


def simulate_to_bag(path, scenario, episodes: int, policy, seed: int = 0, *, block: int = 1000,
                    truth: bool = True, record_pose: bool = True, slot_period_s: float = 0.1,
                    start_ns: int | None = None, **writer_options) -> dict:
    """Fly `policy` through `episodes` episodes of `scenario` and write them as a tracking run.

    The bag holds what recorder_node records of sim_node and policy_node in lockstep:
    per episode a start event, the truth metadata record `uav_rl_ros.episode.<id>`, then
    per slot `/uav/reward` (R_0 at slot 0 too), `/uav/pose`, `/uav/rss` and the answering
    `/uav/cmd_move`,
    and an end event carrying the return. Episodes are simulated `block` at a time with
    the batched simulator; the first block's users are those of `uav-rl eval --seed seed`.
    `writer_options` go to BagWriter. Returns the arrays written: 'returns' (N,),
    'rewards' (N, T), 'moves' (N, T, 2) as flown (z, theta), 'rss' (N, T+1, K) dBW and
    'trajectories' (N, T+1, 2).
    """
    import json

    from ..bag.cdr import (encode_float64, encode_point_stamped, encode_rss, encode_string,
                           encode_twist)
    from ..bag.writer import BagWriter
    from ..evaluate import channel_seed
    from ..sim import BatchedSim, sanitize_move

    scn = scenario
    T, K, V = scn.horizon, scn.num_users, scn.max_step
    period = int(round(slot_period_s * 1e9))
    t_ns = int(start_ns if start_ns is not None else 1_700_000_000_000_000_000)
    writer_options.setdefault("flush_interval_s", None)
    out = {"returns": [], "rewards": [], "moves": [], "rss": [], "trajectories": []}
    with BagWriter(path, **writer_options) as w:
        for name, ros_type, qos in (("/uav/episode", "std_msgs/msg/String", "latched"),
                                    ("/uav/reward", "std_msgs/msg/Float64", "reliable"),
                                    ("/uav/pose", "geometry_msgs/msg/PointStamped", "reliable"),
                                    ("/uav/rss", "std_msgs/msg/Float64MultiArray", "reliable"),
                                    ("/uav/cmd_move", "geometry_msgs/msg/Twist", "reliable")):
            if name != "/uav/pose" or record_pose:
                w.add_topic(name, ros_type, qos)
        done = 0
        b = 0
        while done < episodes:
            n = min(block, episodes - done)
            users, s = _block_users(scn, n, seed, b)
            sim = BatchedSim(scn, n, seed=channel_seed(s), users=users)
            obs = sim.reset()
            policy.reset(n)
            rew0 = obs.reward.copy()
            rss, rew, mv, traj, true = [obs.rss_dbw], [], [], [sim.q.copy()], []
            while not sim.done:
                truth_now = sim.user_positions() if policy.needs_truth else None
                z, th = policy.act(obs, truth_now)
                z, th = sanitize_move(np.broadcast_to(z, (n,)), np.broadcast_to(th, (n,)), V)
                obs = sim.step(z, th)
                mv.append(np.stack([z, th], -1))
                rss.append(obs.rss_dbw)
                rew.append(obs.reward)
                true.append(sim.true_rate)       # what J counts (the readings may be noisy)
                traj.append(sim.q.copy())
            rss, rew, mv, traj = (np.stack(rss, 1), np.stack(rew, 1), np.stack(mv, 1),
                                  np.stack(traj, 1))
            true = np.stack(true, 1)
            scn_dict = scn.to_dict()
            for i in range(n):
                ep = done + i
                J = float(true[i].sum())
                start = [float(v) for v in sim.start[i]]
                head = {"episode": ep, "slot": 0, "horizon": T, "num_users": K}
                w.write("/uav/episode",
                        encode_string(json.dumps({"event": "start", **head, "max_step": V,
                                                  "start": start})), t_ns)
                if truth:
                    w.add_metadata(f"uav_rl_ros.episode.{ep}", {
                        "scenario": json.dumps(scn_dict),
                        "channel": json.dumps(scn_dict["channel"]),
                        "start": json.dumps(start),
                        "users": json.dumps(users.tracks[i].tolist()),
                        "powers": json.dumps(users.powers[i].tolist()),
                        # as sim_node names it: the draw that holds this episode's channel
                        **({"draw": json.dumps({"seed": s, "episodes": n, "index": i})}
                           if scn.channel.needs_episode_draw else {})})
                for t in range(T + 1):
                    base = t_ns + t * period
                    w.write("/uav/reward", encode_float64(rew[i, t - 1] if t else rew0[i]),
                            base + 1000)
                    if record_pose:
                        w.write("/uav/pose",
                                encode_point_stamped(traj[i, t, 0], traj[i, t, 1],
                                                     scn.channel.altitude, stamp_ns=base),
                                base + 2000)
                    w.write("/uav/rss", encode_rss(ep, t, rss[i, t]), base + 3000)
                    if t < T:
                        w.write("/uav/cmd_move", encode_twist(mv[i, t, 0], mv[i, t, 1]),
                                base + 4000)
                end = {"event": "end", **head, "slot": T, "return": J}
                w.write("/uav/episode", encode_string(json.dumps(end)), t_ns + T * period + 5000)
                t_ns += (T + 1) * period
            for key, arr in (("returns", true.sum(1)), ("rewards", rew), ("moves", mv),
                             ("rss", rss), ("trajectories", traj)):
                out[key].append(arr)
            done += n
            b += 1
    return {k: np.concatenate(v) for k, v in out.items()}
