"""Experience replay from disk: fill the replay buffer from recorded tracking runs (MCAP).

Each recorded episode is replayed through the same difference window and state builder
the live agent uses, so a transition from a log is the transition the agent would have
stored had it flown that episode itself. Episodes of equal length and K are rebuilt
together, batched, which is what lets 10,000 episodes load in well under a minute.
"""
from __future__ import annotations

from collections import defaultdict
from pathlib import Path

import numpy as np

from ..features import DifferenceWindow
from .agent import build_state


def log_files(path) -> list[Path]:
    p = Path(path)
    if p.is_file():
        return [p]
    if not p.is_dir():
        raise FileNotFoundError(f"logs {str(p)!r}: no such file or directory")
    return sorted(x for x in p.rglob("*.mcap") if x.is_file())


def move_to_action(z, theta, frame, action: str, max_step: float) -> np.ndarray:
    """Invert `networks.to_move` (+ the egocentric frame) for a recorded Twist."""
    z = np.clip(z, 0.0, max_step) / max_step
    if action == "polar_sigmoid":
        return np.stack([z, np.mod(theta, 2 * np.pi) / (2 * np.pi)], -1)
    rel = theta - frame
    return np.stack([z * np.cos(rel), z * np.sin(rel)], -1)


def episode_arrays(ep, max_step_default: float = 2.0):
    """(rss (n, K), moves (n-1, 2), reward (n-1,), V) of the longest clean prefix, or None."""
    rss, moves, reward = ep.rss_db, ep.moves, ep.reward
    n = len(rss)
    if n < 2 or len(ep.slot) != n or ep.slot[0] != 0:
        return None
    ok = np.isfinite(rss).all(axis=1)
    ok[1:] &= np.isfinite(moves).all(axis=1) & np.isfinite(reward) & (np.diff(ep.slot) == 1)
    bad = np.flatnonzero(~ok)
    m = int(bad[0]) if bad.size else n
    if m < 2:
        return None
    v = max_step_default
    if ep.start_event and isinstance(ep.start_event.get("max_step"), (int, float)):
        v = float(ep.start_event["max_step"])
    return rss[:m], moves[:m - 1], reward[:m - 1], v


def transitions(cfg, state_dim: int, rss: np.ndarray, moves: np.ndarray, reward: np.ndarray,
                horizon: int, max_step: float, complete: np.ndarray):
    """Batched rebuild: rss (N, n, K), moves (N, n-1, 2), reward (N, n-1) -> buffer arrays."""
    N, n, _ = rss.shape
    win = DifferenceWindow(cfg.window)
    win.reset(rss[:, 0])
    s, frame = build_state(win, cfg, horizon, max_step)
    out_s, out_a, out_r, out_s2, out_d = [], [], [], [], []
    for t in range(n - 1):
        z = np.clip(moves[:, t, 0], 0.0, max_step)
        th = moves[:, t, 1]
        out_a.append(move_to_action(z, th, frame, cfg.action, max_step))
        win.push(rss[:, t + 1], np.stack([z * np.cos(th), z * np.sin(th)], -1))
        s2, frame = build_state(win, cfg, horizon, max_step)
        out_s.append(s)
        out_s2.append(s2)
        out_r.append(reward[:, t])
        last = (t == n - 2)
        out_d.append(np.where(complete & last & (n - 1 == horizon), 1.0, 0.0))
        s = s2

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
    for f in log_files(path):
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
            groups[(rss.shape, horizon, v)].append((rss, moves, reward, bool(ep.complete)))
    added = 0
    for (shape, horizon, v), eps in groups.items():
        if cfg.state == "paper" and shape[1] * cfg.window > trainer.state_dim:
            continue   # more users than the paper network was built for
        for i in range(0, len(eps), 4096):
            chunk = eps[i:i + 4096]
            rss = np.stack([e[0] for e in chunk])
            moves = np.stack([e[1] for e in chunk])
            reward = np.stack([e[2] for e in chunk])
            complete = np.array([e[3] for e in chunk])
            S, A, R, S2, D = transitions(cfg, trainer.state_dim, rss, moves, reward, horizon, v, complete)
            trainer.buffer.add(S, A, R, S2, D)
            added += len(R)
    if skipped:
        trainer.log(f"{skipped} file(s) under {path} were not tracking runs")
    return added
