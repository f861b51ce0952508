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

"""`uav-rl replay`: what a recorded tracking run did, and how close it came to the optimum.

For every episode of a bag it prints the slots flown, the return J (the recorded
``/uav/reward`` summed; where the readings carry fading or noise, the end event's
return, the large-scale J), the optimum recomputed from the episode's recorded hidden
truth (the ``uav_rl_ros.episode.<id>`` metadata) with ``uav-rl eval``'s yardstick, and
their ratio; ``--plot`` draws one episode's recorded trajectory against the optimal one,
with the users. On a channel the SCA cannot model (correlated shadowing, LoS excess
loss) the yardstick is scored on the episode's own channel, rebuilt from the truth's
``draw`` record; a bag without it gets the SCA optimum on path loss, and a note says so.

Exit codes: 0 for a tracking run (also one cut short by a crash: it is reported as
truncated and its complete episodes are shown); 2 for a bag that is readable but not a
tracking run (a summary of its topics is printed), and for a file that is not a
readable bag (one line naming the file and the problem); 1 when an optimal solve fails.
"""
from __future__ import annotations

import argparse
import json
import logging
import math
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

from .common import CliError, Subcommand, figure_file


# ------------------------------------------------------------------------ the hidden truth

def truth_scenario(truth: dict):
    """Rebuild the Scenario of a recorded episode's truth record (None without a usable one).

    Accepts a scenario in the file form (what ``load_scenario`` reads) and in the form
    of ``Scenario.to_dict()``; the recorded ``start`` wins over the scenario's own.
    """
    from ..channel import ChannelParams
    from ..scenarios import Mobility, Scenario, ScenarioError, scenario_from_dict

    data = truth.get('scenario') if truth else None
    if not isinstance(data, dict):
        return None
    try:
        scn = scenario_from_dict(data)
    except (ScenarioError, TypeError):
        scn = None
    if scn is None:
        # Scenario.to_dict(): the dataclass fields, channel and mobility as dicts.
        try:
            fields = {k: v for k, v in data.items() if k in Scenario.__dataclass_fields__}
            fields['channel'] = ChannelParams(**(data.get('channel') or {}))
            mob = dict(data.get('mobility') or {})
            if 'region' in mob:
                mob['region'] = tuple(tuple(float(x) for x in row) for row in mob['region'])
            fields['mobility'] = Mobility(**mob)
            for key in ('area', 'region'):
                if key in fields:
                    fields[key] = tuple(tuple(float(x) for x in row) for row in fields[key])
            if 'start' in fields:
                fields['start'] = tuple(float(x) for x in fields['start'])
            if fields.get('positions') is not None:
                fields['positions'] = tuple(tuple(p) for p in fields['positions'])
            if isinstance(fields.get('powers'), list):
                fields['powers'] = tuple(fields['powers'])
            scn = Scenario(**fields)
        except (TypeError, ValueError):
            return None
    start = truth.get('start')
    if start is not None and np.shape(start) == (2,):
        scn = replace(scn, start=(float(start[0]), float(start[1])))
    return scn


def truth_arrays(ep):
    """(scenario, tracks (T+1, K, 2), powers (K,)) of an episode, or None."""
    truth = ep.truth
    if not truth:
        return None
    scn = truth_scenario(truth)
    users = np.asarray(truth.get('users', []), dtype=float)
    powers = np.asarray(truth.get('powers', []), dtype=float)
    if scn is None or users.ndim != 3 or users.shape[2] != 2 or powers.shape != (users.shape[1],):
        return None
    if users.shape[0] != scn.horizon + 1:
        return None
    return scn, users, powers


def recorded_trajectory(ep, scn) -> np.ndarray:
    """(n, 2) UAV positions of an episode: /uav/pose, else dead reckoning of the moves.

    With the scenario known the moves are flown as the sim flies them (z clipped to
    [0, V], a non-finite move a hover, the UAV kept in the area), so the path is the
    flown one, not just the commanded one.
    """
    from ..sim import polar_to_xy, sanitize_move

    pose = ep.pose
    if np.isfinite(pose).all():
        return pose
    start = np.asarray(scn.start if scn is not None else (0.0, 0.0), float)
    # The sim hovers on a non-finite move (an inf step too): sanitize the raw moves.
    z, th = (sanitize_move(*np.asarray(ep.moves, float).T, scn.max_step) if scn is not None
             else np.nan_to_num(ep.moves).T)
    steps = polar_to_xy(z, th)
    if scn is not None and scn.bounds:
        (x0, x1), (y0, y1) = scn.area
        q = [start]
        for d in steps:
            q.append(np.clip(q[-1] + d, (x0, y0), (x1, y1)))
        q = np.array(q)
    else:
        q = np.vstack([start, start + np.cumsum(steps, axis=0)])
    return np.where(np.isfinite(pose), pose, q)


# ------------------------------------------------------------------------ the yardstick

NO_SEED = ('J optimal of {n} episode(s) is the SCA optimum on path loss only: the bag '
           'lacks the seed of their channel draw (correlated shadowing / realised LoS), '
           'so their true channel cannot be rebuilt')
BAD_SEED = ('J optimal of {n} episode(s) is the SCA optimum on path loss only: their '
            "recorded channel seed does not reproduce the recorded users")


def episode_draw(truth: dict, scn, blocks: dict | None = None):
    """Return the UserDraw (one episode) named by the truth's ``draw`` record, or a reason.

    ``draw`` {seed, episodes, index} (sim_node writes it) names episode ``index`` of
    ``eval_users(scenario, episodes, seed)``: regenerated, it gives the episode's users,
    start and large-scale channel (shadowing fields, LoS states) exactly. The reason is
    'no seed' without a record and 'bad seed' when the regenerated users are not the
    recorded ones. ``blocks`` keeps the last block regenerated (episodes share blocks).
    """
    from ..evaluate import eval_users
    from ..scenarios import ScenarioError

    rec = truth.get('draw')
    if not isinstance(rec, dict):
        return 'no seed'
    try:
        seed, n, i = (int(rec[k]) for k in ('seed', 'episodes', 'index'))
    except (KeyError, TypeError, ValueError, OverflowError):
        return 'bad seed'
    key = (seed, n, json.dumps(truth.get('scenario'), sort_keys=True))
    block = None if blocks is None else blocks.get(key)
    if block is None:
        if not (seed >= 0 and 0 <= i < n):
            return 'bad seed'
        try:
            block = eval_users(scn, n, seed)
        except (ScenarioError, ValueError, MemoryError):
            return 'bad seed'
        if blocks is not None:
            blocks.clear()
            blocks[key] = block
    if not 0 <= i < block.powers.shape[0]:
        return 'bad seed'
    one = block.select(slice(i, i + 1))
    start = truth.get('start', scn.start)
    if not (np.array_equal(one.tracks[0], truth['users'])
            and np.array_equal(one.powers[0], truth['powers'])
            and np.array_equal(one.start_points(scn)[0], np.asarray(start, float))):
        return 'bad seed'
    return one


def episode_optimum(ep, scn, tracks, powers, blocks: dict | None = None):
    """(J optimal, trajectory, yardstick, channel draw) of a recorded episode.

    The yardstick is `uav-rl eval`'s (`evaluate.optimal_episode`): the SCA optimum where
    the large-scale channel is the paper's path loss ('sca'); otherwise the better of the
    SCA trajectory and the best hover point, scored on the episode's true channel
    ('true_channel'), the shadowing / LoS draw rebuilt from the truth's ``draw`` record.
    Without a usable record that channel is unknown and the yardstick is the SCA on path
    loss alone ('no seed' or 'bad seed'); the draw is then None.
    """
    from ..evaluate import optimal_episode, optimal_returns

    ch = scn.channel
    if ch.is_paper_large_scale or not ch.needs_episode_draw:
        j, q = optimal_episode(scn, tracks, powers)   # nothing drawn: eval passes no draw
        return j, q, 'sca' if ch.is_paper_large_scale else 'true_channel', None
    one = episode_draw(ep.truth, scn, blocks)
    if isinstance(one, str):
        plain = replace(scn, channel=replace(ch, shadowing_std_db=0.0, los_model='none'))
        j, q = optimal_episode(plain, tracks, powers)
        return j, q, one, None
    js, qs = optimal_returns(scn, one)
    return float(js[0]), qs[0], 'true_channel', one.channel


# ------------------------------------------------------------------------ the report

def _noisy_readings(ep) -> bool:
    """Tell whether the episode's /uav/reward readings carry fading or noise (not J's rate)."""
    try:
        scn = truth_scenario({'scenario': json.loads((ep.truth_record or {})['scenario'])})
    except (KeyError, TypeError, ValueError):
        return False
    return scn is not None and not scn.channel.is_deterministic


def episode_return(ep):
    """J: the recorded rewards summed, or the end event's return where they are noisy.

    Where the readings carry fading or noise, their sum is not J: the end event's return
    is the large-scale J the sim counted (`sim.BatchedSim.true_rate`), as `uav-rl eval`.
    """
    if _noisy_readings(ep):
        return ep.ret
    if len(ep.reward) and np.isfinite(ep.reward).all():
        return float(ep.reward.sum())
    return ep.ret


def _flown_return(ep, scn, tracks, powers, draw):
    """J of the recorded path on the episode's true large-scale channel, None if unknown."""
    from ..channel import large_scale_return

    if not (np.isfinite(ep.pose).all() or np.isfinite(ep.moves).all()):
        return None
    if scn.channel.needs_episode_draw and draw is None:
        return None
    traj = recorded_trajectory(ep, scn)
    return large_scale_return(traj, tracks, powers, scn.channel, draw)


def analyse(episodes, *, optimum: bool = True, bar=None) -> list[dict]:
    """One row per episode: slots, J, end-event return, J optimal and ratio (None if unknown).

    J optimal is `uav-rl eval`'s yardstick (`episode_optimum`; ``yardstick`` names it);
    ``flown_return`` is the recorded path's J on the episode's true channel, a check of J.
    """
    rows, blocks = [], {}
    for ep in episodes:
        row = {'episode': ep.episode, 'slots': max(len(ep.slot) - 1, 0),
               'horizon': ep.horizon, 'num_users': ep.num_users, 'complete': bool(ep.complete),
               'return': episode_return(ep), 'end_return': ep.ret,
               'optimal_return': None, 'ratio': None, 'truth': ep.truth_record is not None,
               'yardstick': None, 'flown_return': None}
        got = truth_arrays(ep) if ep.complete and optimum else None
        if got is not None:
            scn, tracks, powers = got
            j_opt, _, row['yardstick'], draw = episode_optimum(ep, scn, tracks, powers, blocks)
            row['optimal_return'] = float(j_opt)
            if row['return'] is not None and j_opt > 0:
                row['ratio'] = row['return'] / float(j_opt)
            row['flown_return'] = _flown_return(ep, scn, tracks, powers, draw)
        if bar is not None:
            bar(1)
        rows.append(row)
    return rows


def _disagrees(row) -> bool:
    j, flown = row['return'], row['flown_return']
    if j is None or flown is None:
        return False
    return not math.isclose(j, flown, rel_tol=1e-9, abs_tol=1e-9)


def _notes(rows) -> list[str]:
    """List the caveats of a report, each once: optima on path loss only, J off its path."""
    notes = []
    for reason, text in (('no seed', NO_SEED), ('bad seed', BAD_SEED)):
        n = sum(r['yardstick'] == reason for r in rows)
        if n:
            notes.append(text.format(n=n))
    bad = [r['episode'] for r in rows if _disagrees(r)]
    if bad:
        notes.append(f'J of episode(s) {", ".join(map(str, bad[:5]))}'
                     f'{" ..." if len(bad) > 5 else ""} is not the J of the recorded path '
                     'on the true channel (lost or reordered messages?)')
    return notes


def _fmt(x, spec):
    return '-' if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(x, spec)


def _topic_lines(topics: dict) -> list[str]:
    width = max((len(n) for n in topics), default=0)
    twidth = max((len(t.type) for t in topics.values()), default=0)
    return [f'  {name:<{width}}  {t.type:<{twidth}}  {t.count} messages'
            for name, t in sorted(topics.items())]


def _foreign(bag, path, as_json: bool, reason: str) -> int:
    topics = bag.topics
    if as_json:
        print(json.dumps({'file': str(path), 'tracking_run': False, 'reason': reason,
                          'truncated': bool(bag.truncated), 'message_count': bag.message_count,
                          'topics': [{'name': n, 'type': t.type, 'count': t.count}
                                     for n, t in sorted(topics.items())]}))
    else:
        print(f'{path}: a ROS 2 bag with {len(topics)} topic(s), {bag.message_count} messages'
              f'{" (truncated)" if bag.truncated else ""}:')
        for line in _topic_lines(topics):
            print(line)
    print(f'uav-rl replay: {path}: not a tracking run ({reason}); nothing to replay',
          file=sys.stderr)
    return 2


def _plot(path, episodes, rows, index, bag_path) -> Path:
    from ..plots import trajectory_figure

    if not episodes:
        raise CliError(f'--plot: {bag_path} holds no episode')
    if index is None:
        index = next((i for i, e in enumerate(episodes) if e.complete), 0)
    if not 0 <= index < len(episodes):
        raise CliError(f'--episode {index}: the run has episodes 0..{len(episodes) - 1}')
    ep, row = episodes[index], rows[index]
    got = truth_arrays(ep)
    if got is None:
        raise CliError(f'--plot: episode index {index} (id {ep.episode}) has no recorded truth '
                       f'(users and scenario) to draw')
    scn, tracks, powers = got
    trajectories = {'recorded': recorded_trajectory(ep, scn)}
    returns = {'recorded': row['return'] if row['return'] is not None else float('nan')}
    if ep.complete:
        j_opt, q_opt, _, _ = episode_optimum(ep, scn, tracks, powers)
        trajectories['optimal'] = np.asarray(q_opt)
        returns['optimal'] = float(j_opt)
    switch = scn.mobility.switch_slot if scn.mobility.model == 'two_stage' else None
    title = (f'{Path(bag_path).name}: episode {ep.episode} (index {index}), '
             f'K = {ep.num_users}, T = {scn.horizon}')
    q0 = trajectories['recorded'][0]          # the episode's own start (start: uniform)
    start = q0 if np.isfinite(q0).all() else scn.start
    return trajectory_figure(path, title, trajectories, tracks, start, scn.area,
                             returns=returns, switch_slot=switch)


# ------------------------------------------------------------------------ the command

def _add(p: argparse.ArgumentParser) -> None:
    p.add_argument('bag', metavar='FILE_OR_DIR',
                   help='a .mcap file or a rosbag2 bag directory')
    p.add_argument('--json', action='store_true',
                   help='print one JSON object on stdout instead of text')
    p.add_argument('--plot', metavar='PNG', type=figure_file,
                   help='draw one episode: recorded vs optimal trajectory, with the users')
    p.add_argument('--episode', type=int, metavar='I',
                   help='the episode --plot draws, by position in the run '
                        '(default: the first complete one)')
    p.add_argument('--namespace', metavar='NS',
                   help="the run's node namespace (default: the one namespace with a "
                        '/uav/rss topic)')
    p.add_argument('--no-optimal', action='store_true',
                   help='skip the SCA optimum (J only; fast on long runs)')


def _run(args: argparse.Namespace) -> int:
    from ..progress import progress
    from ..bag import BagError, NotATrackingRun, open_bag, read_tracking_run

    # The reader logs its own warning for a cut file; this command reports it itself.
    logging.getLogger('uav_rl_ros.bag').setLevel(logging.ERROR)
    path = Path(args.bag)
    try:
        bag = open_bag(path)
    except BagError as err:
        raise CliError(str(err)) from None
    with bag:
        truncated = bag.truncated
        # A folder of separate recordings (uav-rl demo's) reads as one split bag: say so when
        # its files are neither the ones the bag's metadata lists nor named as rosbag2 names
        # a split run (<dir>_0.mcap, <dir>_1.mcap, ...; a killed ros2 bag leaves no
        # metadata.yaml, and each file's own record lists only the files before it).
        listed = set((bag.bag_metadata or {}).get('relative_file_paths') or [])
        names = [Path(f).name for f in bag.files]
        split = names == [f'{path.resolve().name}_{i}.mcap' for i in range(len(names))]
        unsplit = (len(names) if path.is_dir() and len(names) > 1 and not split
                   and not set(names) <= listed else 0)
        try:
            episodes = read_tracking_run(path, namespace=args.namespace)
        except NotATrackingRun as err:
            reason = str(err).split('not a tracking run (', 1)[-1].split(')', 1)[0]
            return _foreign(bag, path, args.json, reason)
        except BagError as err:
            raise CliError(str(err)) from None
    from ..optimal import OptimalSolveError   # cvxpy: imported only once there is a run

    todo = sum(1 for e in episodes if e.complete) if not args.no_optimal else 0
    try:
        with progress(todo or None, 'optimal solves', unit='ep',
                      enabled=None if todo else False) as bar:
            rows = analyse(episodes, optimum=not args.no_optimal, bar=bar)
        plotted = _plot(args.plot, episodes, rows, args.episode, path) if args.plot else None
    except OptimalSolveError as err:
        raise CliError(f"optimal solve failed: {' '.join(str(err).split())}", code=1) from None
    ratios = [r['ratio'] for r in rows if r['ratio'] is not None]
    summary = {
        'file': str(path), 'tracking_run': True, 'truncated': bool(truncated),
        'episodes': len(rows), 'complete_episodes': sum(r['complete'] for r in rows),
        'mean_ratio': float(np.mean(ratios)) if ratios else None,
        'mean_return': float(np.mean([r['return'] for r in rows if r['complete']
                                      and r['return'] is not None] or [np.nan])),
        'plot': str(plotted) if plotted else None, 'per_episode': rows,
    }
    if not math.isfinite(summary['mean_return']):
        summary['mean_return'] = None
    summary['notes'] = _notes(rows)
    if unsplit:
        summary['notes'].append(
            f'{path} holds {unsplit} .mcap files its metadata does not list as one bag: they '
            'were read as one, in file order; give one file to replay one run')
    if args.json:
        print(json.dumps(summary))
        return 0
    ks = sorted({r['num_users'] for r in rows})
    ts = sorted({r['horizon'] for r in rows if r['horizon'] is not None})
    print(f'tracking run {path}: {len(rows)} episodes '
          f'({summary["complete_episodes"]} complete)'
          f'{", K = " + "/".join(map(str, ks)) if ks else ""}'
          f'{", T = " + "/".join(map(str, ts)) if ts else ""}')
    if truncated:
        print('  truncated: the file ends without its summary (recorder killed?); '
              'read up to the cut')
    print(f'{"episode":>8} {"slots":>6} {"J":>10} {"J optimal":>10} {"ratio":>7}')
    for r in rows:
        note = '' if r['complete'] else '  partial'
        if r['complete'] and not r['truth'] and not args.no_optimal:
            note = '  no truth recorded'
        elif _disagrees(r):
            note = f'  J is not the flown path\'s J {r["flown_return"]:.5f} on the true channel'
        print(f'{r["episode"]:>8} {r["slots"]:>6} {_fmt(r["return"], ".5f"):>10} '
              f'{_fmt(r["optimal_return"], ".5f"):>10} {_fmt(r["ratio"], ".4f"):>7}{note}')
    if ratios:
        print(f'mean ratio J / J optimal {summary["mean_ratio"]:.4f} over {len(ratios)} episodes')
    for line in summary['notes']:
        print(f'note: {line}')
    if plotted:
        print(f'plot: {plotted}')
    return 0


COMMAND = Subcommand(
    'replay',
    help='summarise a recorded tracking run (MCAP bag): J per episode vs the optimum',
    description='Read a tracking run recorded by recorder_node (a .mcap file or a rosbag2\n'
                'bag directory) and print, per episode, the slots flown, the return J, the\n'
                'optimum recomputed from the recorded hidden truth (the yardstick of uav-rl\n'
                'eval: on a shadowed or LoS channel, scored on the episode\'s own channel) and\n'
                'the ratio J / J optimal, then the mean ratio. A file cut short by a crash is\n'
                'read up to the cut and reported as truncated. A bag that is not a tracking run\n'
                'gets a summary of its topics and exit code 2; a file that is not a readable\n'
                'bag gets one error line and exit code 2.',
    example='uav-rl replay tracking_2025-01-01_12-00-00.mcap\n'
            'uav-rl replay runs/flight1 --json\n'
            'uav-rl replay run.mcap --plot run.png --episode 2',
    add_arguments=_add,
    run=_run,
)
COMMANDS = (COMMAND,)
