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

"""The tracking-run view of a bag: per episode, what the UAV measured, did and earned.

A tracking run is a bag of the topics of msg_docs/topics.md. Slots are keyed by the
``[episode, slot]`` stamp at the head of every ``/uav/rss``; the other per-slot topics
are matched by order, as the contract states: sim_node publishes ``/uav/reward`` and
``/uav/pose`` of a slot before its ``/uav/rss``, and a ``/uav/cmd_move`` answers the most
recent ``/uav/rss``. Order means publish time (the sender's stamp, which a recorder
should copy from the DDS source timestamp), else log time, ties broken by file order.

An episode is a run of ``/uav/rss`` rows of one episode id with rising slots, so a
restarted sim_node (ids from 0 again) starts new episodes. The ``/uav/episode`` JSON
events give horizon, user count and return; the hidden truth of each episode is the
MCAP metadata record ``uav_rl_ros.episode.<id>`` (the k-th record of an id goes to the
k-th episode of that id), decoded from JSON on first access of ``Episode.truth``; a bag
without such records (``ros2 bag record``) gives it from its ``/sim/truth`` messages.
A last episode cut short (crash, Ctrl-C) is kept with ``complete = False``.
"""

from bisect import bisect_left, bisect_right
from dataclasses import dataclass, field
import json
import logging

import numpy as np

from .cdr import (
    decode_float64_multiarray, decode_float64_multiarray_rows, decode_float64_rows,
    decode_point_stamped_rows, decode_string, decode_twist_rows
)
from .errors import BagError, CdrError
from .reader import open_bag


log = logging.getLogger('uav_rl_ros.bag')

EPISODE_METADATA_PREFIX = 'uav_rl_ros.episode.'
TOPIC_TYPES = {
    'uav/rss': 'std_msgs/msg/Float64MultiArray',
    'uav/reward': 'std_msgs/msg/Float64',
    'uav/cmd_move': 'geometry_msgs/msg/Twist',
    'uav/pose': 'geometry_msgs/msg/PointStamped',
    'uav/episode': 'std_msgs/msg/String',
}
_ARRAY_KEYS = ('users', 'powers', 'start')
TRUTH_TOPIC = 'sim/truth'
_TRUTH_ALIASES = {'tracks': 'users', 'user_tracks': 'users'}


def truth_record(text: str):
    """``(episode id, {key: JSON text})`` of one /sim/truth message, or raise ValueError.

    The message is a JSON object with an integer ``episode``; every other key is kept,
    its value re-encoded as JSON text (MCAP metadata maps strings to strings).
    """
    truth = json.loads(text)
    if not isinstance(truth, dict):
        raise ValueError('/sim/truth is not a JSON object')
    episode = truth.get('episode')
    if isinstance(episode, bool) or not isinstance(episode, int) or episode < 0:
        raise ValueError(f'/sim/truth has no episode id >= 0 (episode = {episode!r})')
    return episode, {_TRUTH_ALIASES.get(k, k): json.dumps(v, separators=(',', ':'))
                     for k, v in truth.items() if k != 'episode'}


def _truth_from_topic(bag, name) -> dict:
    """{episode id: [record, ...]} from the /sim/truth messages of a bag, in order."""
    topic = bag.topics.get(name)
    if topic is None or topic.type != 'std_msgs/msg/String':
        return {}
    data = bag.read_topics([name])[name]
    truth = {}
    for i in np.lexsort((data.order, data.publish_time)):
        try:
            ep, record = truth_record(decode_string(bytes(data.payloads[i])))
        except (ValueError, CdrError) as err:
            log.warning('%s: a %s message is not an episode truth (%s); ignored',
                        bag.path, name, err)
            continue
        truth.setdefault(ep, []).append(record)
    return truth


class NotATrackingRun(BagError):
    """The bag holds no tracking topics; the message lists the topics it does hold."""


@dataclass(eq=False)
class Episode:
    """One episode of a tracking run; n = slots seen (T + 1 when complete)."""

    episode: int
    """Episode id from the ``/uav/rss`` stamps (restarts at 0 with sim_node)."""
    rss_db: np.ndarray = field(repr=False)
    """(n, K) received signal strength per user, dBW."""
    slot: np.ndarray = field(repr=False)
    """(n,) slot index t of each row (0 = at the start point q_0)."""
    reward: np.ndarray = field(repr=False)
    """(n - 1,) sum rate R of slot t = 1..n-1, bit/s/Hz (NaN where not recorded)."""
    moves: np.ndarray = field(repr=False)
    """(n - 1, 2) the move [z (m), theta (rad)] answering rows 0..n-2 (NaN if none)."""
    pose: np.ndarray = field(repr=False)
    """(n, 2) UAV position x, y in metres per row (NaN where not recorded)."""
    log_time_ns: np.ndarray = field(repr=False)
    """(n,) log time of each row's ``/uav/rss``."""
    horizon: int = None
    """T from the start event, None if that event is missing."""
    num_users: int = 0
    """K."""
    ret: float = None
    """The ``return`` of the end event, None without one."""
    complete: bool = False
    """True when start and end events were seen and all T + 1 slots are present."""
    start_event: dict = field(default=None, repr=False)
    end_event: dict = field(default=None, repr=False)
    truth_record: dict = field(default=None, repr=False)
    """The raw ``uav_rl_ros.episode.<id>`` metadata (JSON strings), or None."""
    reward0: float = float('nan')
    """R_0, the sum rate measured at the start point (slot 0; not part of J), NaN if absent."""
    _truth: dict = field(default=None, repr=False, init=False)

    @property
    def partial(self) -> bool:
        """Return True for an episode cut short or missing its events."""
        return not self.complete

    @property
    def truth(self):
        """Return the hidden truth decoded, or None without a truth record.

        Keys: ``scenario`` and ``channel`` dicts, ``users`` (T+1, K, 2), ``powers`` and
        ``start`` arrays; where the channel is drawn per episode, ``draw`` (seed, episodes,
        index: msg_docs/topics.md), from which replay rebuilds that channel.
        """
        if self._truth is None and self.truth_record is not None:
            self._truth = _decode_truth(self.truth_record)
        return self._truth


def _decode_truth(record):
    out = {}
    for key, text in record.items():
        try:
            value = json.loads(text)
        except ValueError:
            out[key] = text
            continue
        if key in _ARRAY_KEYS and isinstance(value, list):
            value = np.asarray(value, dtype=float)
        out[key] = value
    return out


def _topic_summary(bag):
    items = [f'{name} ({t.type}, {t.count})' for name, t in sorted(bag.topics.items())]
    if len(items) > 8:
        items = items[:8] + [f'... {len(bag.topics) - 8} more']
    return ', '.join(items) or 'none'


def _namespace(bag, namespace):
    if namespace is not None:
        ns = namespace.rstrip('/')
        if ns and not ns.startswith('/'):
            ns = '/' + ns
        return ns
    found = sorted(t[:-len('/uav/rss')] for t in bag.topics if t.endswith('/uav/rss'))
    if not found:
        raise NotATrackingRun(f'{bag.path}: not a tracking run (no /uav/rss topic); '
                              f'topics: {_topic_summary(bag)}')
    if len(found) > 1:
        raise BagError(f'{bag.path}: several tracking runs (namespaces '
                       f'{", ".join(repr(n) for n in found)}); choose one with --namespace '
                       '(namespace= in Python)')
    return found[0]


def _times(td):
    return np.where(td.publish_time != 0, td.publish_time, td.log_time)


def _ranks(datas):
    """Rank every message of the given topics by (publish/log time, file order)."""
    names = [n for n, td in datas.items() if len(td.log_time)]
    if not names:
        return {}
    times = np.concatenate([_times(datas[n]) for n in names])
    orders = np.concatenate([datas[n].order for n in names])
    sort = np.lexsort((orders, times))
    ranks = np.empty(len(sort), dtype=np.int64)
    ranks[sort] = np.arange(len(sort))
    out = {}
    at = 0
    for n in names:
        k = len(datas[n].log_time)
        out[n] = ranks[at:at + k]
        at += k
    return out


def _rows_of(payloads):
    if isinstance(payloads, np.ndarray):
        return [row.tobytes() for row in payloads]
    return payloads


def _decode_rss(path, td):
    """-> (episode ids, slots, rss rows, moves flown (n, 2) or None, usable (n,) bool).

    The moves are there where the layout carries them (data_offset 4: [episode, slot, z,
    theta], sim_node's); with data_offset 2 ([episode, slot], older recordings) None. A
    message that is no such row (another publisher's, a stray `ros2 topic pub`) is not
    usable: its entries are NaN and the caller leaves it out, as the nodes do live.
    """
    first = td.payloads[0]
    first = first.tobytes() if isinstance(first, np.ndarray) else first
    try:
        offset = decode_float64_multiarray(first).data_offset
        data = decode_float64_multiarray_rows(td.payloads) if offset in (2, 4) else None
    except CdrError:
        data = None
    if data is not None and data.shape[1] >= offset:      # every row alike: one block
        return (data[:, 0], data[:, 1], data[:, offset:],
                data[:, 2:4] if offset == 4 else None, np.isfinite(data[:, :2]).all(axis=1))
    rows = []
    for payload in _rows_of(td.payloads):
        try:
            r = decode_float64_multiarray(payload)
        except CdrError:
            r = None
        rows.append(r if r is not None and r.data_offset in (2, 4)
                    and r.data.size >= r.data_offset and np.isfinite(r.data[:2]).all()
                    else None)
    usable = np.array([r is not None for r in rows])
    if not usable.any():
        raise BagError(f'{path}: no /uav/rss message is an [episode, slot, ...] row '
                       f'(data_offset 4 or 2)')
    good = [r for r in rows if r is not None]
    eps = np.array([r.data[0] if r is not None else np.nan for r in rows])
    slots = np.array([r.data[1] if r is not None else np.nan for r in rows])
    moves = None
    if all(r.data_offset == 4 for r in good):
        moves = np.array([r.data[2:4] if r is not None else (np.nan, np.nan) for r in rows],
                         float).reshape(-1, 2)
    return (eps, slots, [np.array(r.data[r.data_offset:]) if r is not None else np.zeros(0)
                         for r in rows], moves, usable)


def _events(path, td, ranks):
    """-> {episode id: ([ranks], [events])} per kind ('start'/'end'), rank-sorted."""
    out = {'start': {}, 'end': {}}
    if td is None or not len(td.log_time):
        return out
    items = sorted(zip(ranks.tolist(), _rows_of(td.payloads)))
    for rank, payload in items:
        try:
            event = json.loads(decode_string(payload))
        except (ValueError, CdrError):
            log.warning('%s: skipped a /uav/episode message that is not JSON', path)
            continue
        if not isinstance(event, dict) or event.get('event') not in out:
            continue
        try:
            ep = int(event.get('episode'))
        except (TypeError, ValueError):
            continue
        lists = out[event['event']].setdefault(ep, ([], []))
        lists[0].append(rank)
        lists[1].append(event)
    return out


def _last_per_row(js, n, first=False):
    """Return indices into sorted ``js`` that keep one entry per row: the last or first."""
    if len(js) == 0:
        return np.zeros(0, dtype=np.int64)
    if first:
        keep = np.r_[True, js[1:] != js[:-1]]
    else:
        keep = np.r_[js[1:] != js[:-1], True]
    keep &= (js >= 0) & (js < n)
    return np.nonzero(keep)[0]


def _first_new_move(js, moves, n):
    """Return the indices of the move kept for each row: the first one, except a late copy.

    After a retransmission policy_node answers each copy of an rss with the same move,
    and those answers may be recorded after the next rss (see msg_docs/topics.md). So in
    a row whose first move repeats the move kept for the row before, the first move that
    differs is the row's own; if none differs, every candidate has the same value.
    """
    keep = _last_per_row(js, n, first=True)
    if len(keep) == 0:
        return keep
    row_end = np.r_[keep[1:], len(js)]
    crowded = np.nonzero(row_end - keep > 1)[0]          # rows with more than one move
    for i in crowded.tolist():
        if i == 0 or js[keep[i]] != js[keep[i - 1]] + 1:
            continue
        prev = moves[keep[i - 1]]
        for j in range(keep[i], row_end[i]):
            if not np.array_equal(moves[j], prev):
                keep[i] = j
                break
    return keep


def read_tracking_run(path, *, namespace=None) -> list:
    """Read a tracking-run bag -> list of Episode, in recording order.

    ``namespace`` is the node namespace of the run (``''`` for ``/uav/...``); by default
    the one namespace holding a ``/uav/rss``. Raises NotATrackingRun for a bag without
    tracking topics, BagError for an unreadable one.
    """
    with open_bag(path) as bag:
        ns = _namespace(bag, namespace)
        names = {key: f'{ns}/{key}' for key in TOPIC_TYPES}
        rss_name = names['uav/rss']
        info = bag.topics.get(rss_name)
        if info is None or info.type != TOPIC_TYPES['uav/rss']:
            what = 'no' if info is None else f'{info.type} on'
            raise NotATrackingRun(f'{bag.path}: not a tracking run ({what} {rss_name}); '
                                  f'topics: {_topic_summary(bag)}')
        present = {}
        for key, name in names.items():
            topic = bag.topics.get(name)
            if topic is None:
                continue
            if topic.type != TOPIC_TYPES[key]:
                log.warning('%s: ignored %s of type %s (expected %s)', bag.path, name,
                            topic.type, TOPIC_TYPES[key])
                continue
            if topic.message_encoding != 'cdr':   # rosbag2 writes cdr; mcap also allows json etc.
                raise BagError(f'{bag.path}: topic {name} has message encoding '
                               f'{topic.message_encoding!r}; a tracking run is read as cdr')
            present[key] = name
        datas = bag.read_topics(list(present.values()))
        truth = {}
        for record in bag.metadata:
            if record.name.startswith(EPISODE_METADATA_PREFIX):
                try:
                    ep = int(record.name[len(EPISODE_METADATA_PREFIX):])
                except ValueError:
                    continue
                truth.setdefault(ep, []).append(record.data)
        if not truth:   # recorded by `ros2 bag record`: the truth is a topic, not metadata
            truth = _truth_from_topic(bag, f'{ns}/{TRUTH_TOPIC}')
        return _episodes(bag.path, {k: datas[v] for k, v in present.items()}, truth)


def _episodes(path, datas, truth):
    rss_td = datas['uav/rss']
    if not len(rss_td.log_time):
        return []
    ranks = _ranks(datas)
    sort = np.argsort(ranks['uav/rss'], kind='stable')
    rss_rank = ranks['uav/rss'][sort]
    eps, slots, values, flown, usable = _decode_rss(path, rss_td)
    if not usable.all():
        log.warning('%s: skipped %d /uav/rss message(s) that are no [episode, slot, ...] row',
                    path, int((~usable).sum()))
        sort = sort[usable[sort]]
        rss_rank = ranks['uav/rss'][sort]
    eps = eps[sort].astype(np.int64)
    slots = slots[sort].astype(np.int64)
    values = values[sort] if isinstance(values, np.ndarray) else [values[i] for i in sort]
    flown = None if flown is None else flown[sort]
    rss_log = rss_td.log_time[sort]
    # A repeated (episode, slot) is sim_node re-sending a slot nobody answered yet
    # (lockstep retransmit, kept by e.g. `ros2 bag record`): keep the first copy only.
    keep = np.r_[True, (eps[1:] != eps[:-1]) | (slots[1:] != slots[:-1])]
    if not keep.all():
        eps, slots, rss_rank, rss_log = eps[keep], slots[keep], rss_rank[keep], rss_log[keep]
        values = (values[keep] if isinstance(values, np.ndarray)
                  else [v for v, k in zip(values, keep) if k])
        flown = None if flown is None else flown[keep]
    n = len(rss_rank)

    reward_row = np.full(n, np.nan)
    if 'uav/reward' in datas and len(datas['uav/reward'].log_time):
        order = np.argsort(ranks['uav/reward'], kind='stable')
        vals = decode_float64_rows(datas['uav/reward'].payloads)[order]
        js = np.searchsorted(rss_rank, ranks['uav/reward'][order], side='right')
        keep = _last_per_row(js, n)
        reward_row[js[keep]] = vals[keep]

    pose_row = np.full((n, 2), np.nan)
    if 'uav/pose' in datas and len(datas['uav/pose'].log_time):
        order = np.argsort(ranks['uav/pose'], kind='stable')
        xyz = decode_point_stamped_rows(datas['uav/pose'].payloads)[1][order]
        js = np.searchsorted(rss_rank, ranks['uav/pose'][order], side='right')
        keep = _last_per_row(js, n)
        pose_row[js[keep]] = xyz[keep, :2]

    move_row = np.full((n, 2), np.nan)
    if 'uav/cmd_move' in datas and len(datas['uav/cmd_move'].log_time):
        order = np.argsort(ranks['uav/cmd_move'], kind='stable')
        twist = decode_twist_rows(datas['uav/cmd_move'].payloads)[order]
        js = np.searchsorted(rss_rank, ranks['uav/cmd_move'][order], side='right') - 1
        keep = _first_new_move(js, twist[:, [0, 5]], n)
        move_row[js[keep], 0] = twist[keep, 0]
        move_row[js[keep], 1] = twist[keep, 5]
    if flown is not None:
        # The move flown from a slot is the one the next slot's rss carries: by its stamp,
        # where the Twists are matched by recording order (a lost one would shift them).
        nxt = np.r_[(eps[1:] == eps[:-1]) & (slots[1:] == slots[:-1] + 1), False]
        move_row[nxt] = flown[1:][nxt[:-1]]

    events = _events(path, datas.get('uav/episode'),
                     ranks.get('uav/episode', np.zeros(0, dtype=np.int64)))

    starts = np.r_[0, np.nonzero((eps[1:] != eps[:-1]) | (slots[1:] <= slots[:-1]))[0] + 1]
    stops = np.r_[starts[1:], n]
    seen = {}
    episodes = []
    for index, (a, b) in enumerate(zip(starts.tolist(), stops.tolist())):
        ep = int(eps[a])
        # Event windows are wide enough for events logged a little out of order
        # (cross-topic races in a recorder without publish times).
        lo = rss_rank[starts[index - 1]] if index else -1
        hi = rss_rank[a + 1] if a + 1 < n else np.iinfo(np.int64).max
        start_event = _pick(events['start'].get(ep), lo, hi, last=True)
        if episodes and start_event is not None and start_event is episodes[-1].start_event:
            start_event = None
        end_lo = rss_rank[a]
        end_hi = rss_rank[stops[index]] if index + 1 < len(starts) else np.iinfo(np.int64).max
        end_event = _pick(events['end'].get(ep), end_lo, end_hi, last=False)
        k = seen.get(ep, 0)
        seen[ep] = k + 1
        records = truth.get(ep, [])
        rows = values[a:b]
        if not isinstance(rows, np.ndarray):
            if len({len(r) for r in rows}) > 1:
                raise BagError(f'{path}: episode {ep} changes its number of users')
            rows = np.array(rows)
        horizon = _int(start_event, 'horizon') if start_event else None
        if horizon is None and end_event:
            horizon = _int(end_event, 'horizon')
        slot = slots[a:b].copy()
        complete = (start_event is not None and end_event is not None
                    and horizon is not None and b - a == horizon + 1
                    and bool((slot == np.arange(horizon + 1)).all()))
        ret = end_event.get('return') if end_event else None
        episodes.append(Episode(
            episode=ep, rss_db=rows.copy(), slot=slot, reward=reward_row[a + 1:b].copy(),
            reward0=float(reward_row[a]) if slot[0] == 0 else float('nan'),
            moves=move_row[a:b - 1].copy(), pose=pose_row[a:b].copy(),
            log_time_ns=rss_log[a:b].copy(), horizon=horizon,
            num_users=int(rows.shape[1]), ret=float(ret) if _is_number(ret) else None,
            complete=complete, start_event=start_event, end_event=end_event,
            truth_record=records[k] if k < len(records) else None))
    partial = [e.episode for e in episodes if not e.complete]
    if partial:
        log.info('%s: %d of %d episodes partial (ids %s)', path, len(partial), len(episodes),
                 partial[:5])
    return episodes


def _pick(lists, lo, hi, last):
    """Return the last (or first) event of ``lists`` with lo < rank < hi, or None."""
    if not lists:
        return None
    ranks, events = lists
    i = bisect_right(ranks, lo)
    j = bisect_left(ranks, hi)
    if i >= j:
        return None
    return events[j - 1] if last else events[i]


def _int(event, key):
    try:
        return int(event[key])
    except (KeyError, TypeError, ValueError):
        return None


def _is_number(value):
    return isinstance(value, (int, float)) and not isinstance(value, bool)
