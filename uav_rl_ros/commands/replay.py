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
``/uav/reward`` summed), the SCA optimum recomputed from the episode's recorded hidden
truth (the ``uav_rl_ros.episode.<id>`` metadata) and their ratio; ``--plot`` draws one
episode's recorded trajectory against the optimal one, with the users.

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


def _truth_arrays(ep):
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
    """(n, 2) UAV positions of an episode: /uav/pose, else dead reckoning of the moves."""
    pose = ep.pose
    if np.isfinite(pose).all():
        return pose
    start = np.asarray(scn.start if scn is not None else (0.0, 0.0), float)
    moves = np.nan_to_num(ep.moves)
    steps = np.stack([moves[:, 0] * np.cos(moves[:, 1]), moves[:, 0] * np.sin(moves[:, 1])], -1)
    q = np.vstack([start, start + np.cumsum(steps, axis=0)])
    return np.where(np.isfinite(pose), pose, q)


# ------------------------------------------------------------------------ the report

def _episode_return(ep):
    if len(ep.reward) and np.isfinite(ep.reward).all():
        return float(ep.reward.sum())
    return ep.ret


def analyse(episodes, *, optimum: bool = True, bar=None) -> list[dict]:
    """One row per episode: slots, J, end-event return, J optimal and ratio (None if unknown)."""
    from ..evaluate import optimal_episode

    rows = []
    for ep in episodes:
        row = {'episode': ep.episode, 'slots': max(len(ep.slot) - 1, 0),
               'horizon': ep.horizon, 'num_users': ep.num_users, 'complete': bool(ep.complete),
               'return': _episode_return(ep), 'end_return': ep.ret,
               'optimal_return': None, 'ratio': None, 'truth': ep.truth_record is not None}
        got = _truth_arrays(ep) if ep.complete and optimum else None
        if got is not None:
            scn, tracks, powers = got
            j_opt, _ = optimal_episode(scn, tracks, powers)
            row['optimal_return'] = float(j_opt)
            if row['return'] is not None and j_opt > 0:
                row['ratio'] = row['return'] / float(j_opt)
        if bar is not None:
            bar(1)
        rows.append(row)
    return rows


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
    from ..evaluate import optimal_episode
    from ..plots import trajectory_figure

    if not episodes:
        raise CliError(f'--plot: {bag_path} holds no episode')
    if index is None:
        index = next((i for i, e in enumerate(episodes) if e.complete), 0)
    if not 0 <= index < len(episodes):
        raise CliError(f'--episode {index}: the run has episodes 0..{len(episodes) - 1}')
    ep, row = episodes[index], rows[index]
    got = _truth_arrays(ep)
    if got is None:
        raise CliError(f'--plot: episode index {index} (id {ep.episode}) has no recorded truth '
                       f'(users and scenario) to draw')
    scn, tracks, powers = got
    trajectories = {'recorded': recorded_trajectory(ep, scn)}
    returns = {'recorded': row['return'] if row['return'] is not None else float('nan')}
    if ep.complete:
        j_opt, q_opt = optimal_episode(scn, tracks, powers)
        trajectories['optimal'] = np.asarray(q_opt)
        returns['optimal'] = float(j_opt)
    switch = scn.mobility.switch_slot if scn.mobility.model == 'two_stage' else None
    title = (f'{Path(bag_path).name}: episode {ep.episode} (index {index}), '
             f'K = {ep.num_users}, T = {scn.horizon}')
    return trajectory_figure(path, title, trajectories, tracks, scn.start, scn.area,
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
        print(f'{r["episode"]:>8} {r["slots"]:>6} {_fmt(r["return"], ".5f"):>10} '
              f'{_fmt(r["optimal_return"], ".5f"):>10} {_fmt(r["ratio"], ".4f"):>7}{note}')
    if ratios:
        print(f'mean ratio J / J optimal {summary["mean_ratio"]:.4f} over {len(ratios)} episodes')
    if plotted:
        print(f'plot: {plotted}')
    return 0


COMMAND = Subcommand(
    'replay',
    help='summarise a recorded tracking run (MCAP bag): J per episode vs the optimum',
    description='Read a tracking run recorded by recorder_node (a .mcap file or a rosbag2\n'
                'bag directory) and print, per episode, the slots flown, the return J, the SCA\n'
                'optimum recomputed from the recorded hidden truth and the ratio J / J optimal,\n'
                'then the mean ratio. A file cut short by a crash is read up to the cut and\n'
                'reported as truncated. A bag that is not a tracking run gets a summary of its\n'
                'topics and exit code 2; a file that is not a readable bag gets one error line\n'
                'and exit code 2.',
    example='uav-rl replay tracking_2025-01-01_12-00-00.mcap\n'
            'uav-rl replay runs/flight1 --json\n'
            'uav-rl replay run.mcap --plot run.png --episode 2',
    add_arguments=_add,
    run=_run,
)
COMMANDS = (COMMAND,)
