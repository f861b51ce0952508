# Copyright 2025 uav_rl_ros maintainers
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

"""Plain helpers the node cores and wrappers share: the /uav/rss layout, episode events.

Nothing here touches a middleware: the functions take and return lists, floats and
dicts, so the cores that use them are tested with plain pytest. (``bad_parameter``, for
the wrappers, imports the transport only when it has an error to raise.)
"""

import contextlib
from dataclasses import dataclass
import functools
import json
import logging
import math

import numpy as np

from ..loaders import MAX_AREA_M, RSS_LIMIT_DBW, json_altitude, json_area
from ..scenarios import MAX_USERS

__all__ = [
    'RSS_OFFSET', 'RSS_MOVE_OFFSET', 'THROTTLE_S', 'BadMessage', 'RssSample', 'parse_rss',
    'rss_data', 'layout_mismatch',
    'parse_event', 'EpisodeStart', 'parse_episode_start', 'MAX_STEP_LIMIT', 'guarded',
    'LateCopies', 'bad_parameter',
]

RSS_OFFSET = 2
"""``layout.data_offset`` of a /uav/rss without the flown move: ``[episode, slot, rss_1 ..]``
(older recordings, other publishers)."""
RSS_MOVE_OFFSET = 4
"""``layout.data_offset`` of sim_node's /uav/rss: ``[episode, slot, z, theta, rss_1 .. rss_K]``,
where (z, theta) is the move flown into the slot ((0, 0) at slot 0). A /uav/cmd_move has no
slot stamp, so a reader that pairs moves with slots by order is shifted by one lost move
for the rest of its run; the move carried with the slot's own stamp cannot be."""
THROTTLE_S = 5.0
"""A warning about one kind of bad input is logged at most once per this many seconds."""


class BadMessage(ValueError):
    """A message that breaks its topic contract; the text says how, in one line.

    ``key`` names the kind of breach ('layout', 'length', 'size', 'stamp', 'json', 'event'), so
    that throttled warnings of different kinds do not hide each other.
    """

    def __init__(self, text: str, key: str = 'bad'):
        super().__init__(text)
        self.key = key


@dataclass(frozen=True)
class RssSample:
    """One /uav/rss message, checked: its slot stamp and the K per-user values in dBW."""

    episode: int
    slot: int
    rss_dbw: np.ndarray
    """(K,) float64; may hold NaN, inf or absurd values (``unusable`` says which)."""
    move: tuple | None = None
    """(z, theta) flown into this slot, as sim_node sent it (RSS_MOVE_OFFSET); None: not sent."""

    @property
    def key(self) -> tuple:
        return (self.episode, self.slot)

    @property
    def num_users(self) -> int:
        return int(self.rss_dbw.shape[0])

    @property
    def finite(self) -> bool:
        return bool(np.isfinite(self.rss_dbw).all())

    @property
    def unusable(self) -> tuple | None:
        """(warning key, why) the values cannot be flown on, or None.

        Two keys, so that the throttled warning for a NaN does not hide a later 1e300.
        """
        if not self.finite:
            return 'rss_nonfinite', 'holds NaN or inf'
        worst = float(np.max(np.abs(self.rss_dbw)))
        if worst > RSS_LIMIT_DBW:
            return 'rss_range', f'holds {worst:g} dBW, beyond +-{RSS_LIMIT_DBW:g} dBW'
        return None


def _stamp(value, name: str) -> int:
    if not math.isfinite(value) or value < 0 or value != int(value) or value > 2**53:
        raise BadMessage(f'/uav/rss {name} stamp {float(value)!r} is not a whole number >= 0',
                         'stamp')
    return int(value)


def parse_rss(data, data_offset: int = RSS_OFFSET) -> RssSample:
    """Check a /uav/rss ``data`` array and its ``layout.data_offset``; raise BadMessage."""
    if data_offset not in (RSS_OFFSET, RSS_MOVE_OFFSET):
        raise BadMessage(f'/uav/rss layout.data_offset is {data_offset}, the contract '
                         f'says {RSS_MOVE_OFFSET} ([episode, slot, z, theta] first) or '
                         f'{RSS_OFFSET} ([episode, slot])', 'layout')
    values = np.asarray(data, dtype=float)
    if values.ndim != 1 or values.shape[0] < data_offset + 1:
        raise BadMessage(f'/uav/rss carries {values.size} values, needs the {data_offset} '
                         'leading values and at least one user', 'length')
    if values.shape[0] - data_offset > MAX_USERS:
        # As a scenario's K: 2,000,000 users were flown, on 744 MB of state
        raise BadMessage(f'/uav/rss carries {values.shape[0] - data_offset} users, more than '
                         f'the {MAX_USERS} a scenario may have', 'size')
    move = None
    if data_offset == RSS_MOVE_OFFSET:
        z, theta = float(values[2]), float(values[3])
        # A step beyond MAX_AREA_M is no move (1e308 made the dead-reckoned position inf)
        if not (math.isfinite(z) and math.isfinite(theta) and 0 <= z <= MAX_AREA_M):
            raise BadMessage(f'/uav/rss move ({z!r}, {theta!r}) is not a step in '
                             f'[0, {MAX_AREA_M:g}] m and a finite heading', 'move')
        move = (z, theta)
    return RssSample(_stamp(values[0], 'episode'), _stamp(values[1], 'slot'),
                     values[data_offset:].copy(), move)


def layout_mismatch(dims, sample: RssSample) -> str | None:
    """Say what is wrong with a /uav/rss ``layout.dim`` for ``sample`` (None: nothing).

    ``dims``: (label, size) of each dimension. The contract's one dimension is the users;
    an empty ``dim`` (a hand-made message) is allowed. The values decide K either way: this
    only says that the publisher's layout disagrees with what it sent.
    """
    dims = list(dims)
    if not dims or (len(dims) == 1 and int(dims[0][1]) == sample.num_users):
        return None
    shown = ', '.join(f'{label!r}: {int(size)}' for label, size in dims[:3])
    return (f'/uav/rss layout.dim ({shown}) disagrees with its {sample.num_users} user '
            'values: the values decide K')


def rss_data(episode: int, slot: int, rss_dbw, move=None) -> list:
    """Build the ``data`` field of a /uav/rss message, as plain floats.

    With ``move`` (z, theta), the layout is RSS_MOVE_OFFSET's, else RSS_OFFSET's.
    """
    head = [float(episode), float(slot)]
    if move is not None:
        head += [float(move[0]), float(move[1])]
    return head + [float(v) for v in rss_dbw]


def parse_event(text: str) -> dict:
    """Decode a /uav/episode JSON event; raise BadMessage unless it is a start or end."""
    try:
        event = json.loads(text)
    except ValueError:
        raise BadMessage(f'/uav/episode message is not JSON: {text[:60]!r}', 'json') from None
    if not isinstance(event, dict) or event.get('event') not in ('start', 'end'):
        raise BadMessage(f'/uav/episode message is not a start or end event: {text[:60]!r}',
                         'event')
    return event


MAX_STEP_LIMIT = 1e4
"""Largest V (metres per slot) an episode start event may set; beyond it is a bad value."""


def _number(x) -> bool:
    """Tell a finite JSON number: not a bool (JSON true), not an int beyond the double range."""
    if isinstance(x, bool) or not isinstance(x, (int, float)):
        return False
    try:
        return math.isfinite(x)
    except OverflowError:
        return False


@dataclass(frozen=True)
class EpisodeStart:
    """What a /uav/episode start event tells of the episode to come; None where it did not.

    ``bad`` lists ``(field, value)`` of what was given but refused, for a warning.
    """

    start: tuple | None
    """q_0 (x, y) in metres, when the event names one."""
    horizon: int | None
    """T, an int in [1, MAX_HORIZON]."""
    max_step: float | None
    """V in metres per slot, 0 < V <= MAX_STEP_LIMIT."""
    bad: tuple = ()
    episode: int | None = None
    """The episode id the event starts (None: not a whole number >= 0)."""
    area: tuple | None = None
    """((xmin, xmax), (ymin, ymax)) the UAV flies in, metres, when the event names it."""
    altitude: float | None = None
    """The UAV's altitude, metres, when the event names it (for features.gain_scale)."""


MAX_HORIZON = 10 ** 9
"""The largest T a start event may give: a JSON integer has no bound, and 10**400 slots made
every later comparison with a float fail (OverflowError on each /uav/rss and /uav/reward)."""


def _optional(event: dict, key: str, parse, bad: list):
    """Return the event's `key` through `parse`, None when absent; a refused value is bad."""
    value = event.get(key)
    if value is None:
        return None
    parsed = parse(value)
    if parsed is None:
        bad.append((key, value))
    return parsed


def parse_episode_start(event: dict):
    """Check the fields of a start event (from parse_event); None for an end event.

    The policy and the trainer both read T, V and q_0 here, so they agree on the episode.
    """
    if event.get('event') != 'start':
        return None
    bad = []
    start = event.get('start')
    if not (isinstance(start, list) and len(start) == 2 and all(map(_number, start))
            and all(abs(v) <= MAX_AREA_M for v in start)):
        if start is not None:
            bad.append(('start', start))
        start = None
    horizon = event.get('horizon')
    if not (isinstance(horizon, int) and not isinstance(horizon, bool)
            and 1 <= horizon <= MAX_HORIZON):
        bad.append(('horizon', horizon))
        horizon = None
    max_step = event.get('max_step')
    if max_step is not None and not (_number(max_step) and 0 < max_step <= MAX_STEP_LIMIT):
        bad.append(('max_step', max_step))
        max_step = None
    episode = event.get('episode')
    if not (isinstance(episode, int) and not isinstance(episode, bool) and 0 <= episode <= 2**53):
        episode = None
    area, altitude = (_optional(event, key, parse, bad)
                      for key, parse in (('area', json_area), ('altitude', json_altitude)))
    return EpisodeStart(None if start is None else (float(start[0]), float(start[1])),
                        horizon, None if max_step is None else float(max_step), tuple(bad),
                        episode, area, altitude)


class LateCopies:
    """Tells the late copies of a move already flown from the next slot's move.

    In lockstep sim_node re-publishes a /uav/rss that got no move in time, and
    policy_node answers every copy it hears with the move it gave for that slot. So once
    slot t's move is taken, up to (copies of rss t - 1) more of it may still be on the
    way, and a Twist carries no slot number to tell them by. It does not need one: the
    copies come from one writer, in order, all before any move made for a later slot
    (that needs rss t+1, published after them), and they repeat the move bit for bit.
    A move equal to the one taken is therefore a late copy, until a different move comes
    or the copies are used up. If the next slot's move really was identical, dropping it
    costs one more retransmission, never a wrong flight. At most MAX_LATE copies are
    expected: the topics keep the last 10 samples, so no more than that can reach
    policy_node in one burst after an outage (this bounds the cost for a policy that
    really repeats its move, such as hover).
    """

    MAX_LATE = 10

    def __init__(self):
        self._move = None
        self._left = 0
        self.dropped = 0

    def taken(self, step: float, heading: float, copies: int):
        """Note the move taken for a slot whose rss went out (or came in) ``copies`` times."""
        self._move = (step, heading)
        self._left = min(self.MAX_LATE, max(0, int(copies) - 1))

    def is_late_copy(self, step: float, heading: float) -> bool:
        """Tell (and count) whether this move repeats the one taken while copies are due."""
        if self._left > 0 and step == self._move[0] and heading == self._move[1]:
            self._left -= 1
            self.dropped += 1
            return True
        self._left = 0              # a different move: no copy can follow it
        return False


def guarded(key: str):
    """Wrap a node callback so that an exception becomes a throttled warning.

    A bad message must never take a node down. The wrapped method's object needs a
    ``logger`` with ``warn_throttled`` (the transport's loggers have it).
    """
    def wrap(method):
        @functools.wraps(method)
        def callback(self, *args):
            try:
                return method(self, *args)
            except Exception as exc:  # noqa: B902 -- reported, the node keeps running
                self.logger.warn_throttled(
                    f'{key}:{type(exc).__name__}', THROTTLE_S,
                    f'{key}: {type(exc).__name__}: {exc} (ignored)')
                return None
        return callback
    return wrap


@contextlib.contextmanager
def bad_parameter(name: str, value, *errors):
    """Turn ``errors`` raised in the block into a ParameterError about parameter ``name``.

    run_node prints it as one line, ``parameter 'name' = value: why``, and exits 2.
    """
    try:
        yield
    except errors as exc:
        from ..transport import ParameterError   # here: the cores import no middleware
        raise ParameterError(f"parameter {name!r} = {value!r}: "
                             f"{' '.join(str(exc).split())}") from None


@contextlib.contextmanager
def bag_notices_to(logger):
    """Route the bag reader's notices (a truncated file) to the node's logger.

    The reader speaks through Python's logging, which a node does not configure: its
    warning reached stderr as a bare line, without the node's prefix and not on /rosout.
    """
    class _Forward(logging.Handler):
        def emit(self, record):
            logger.warning(record.getMessage())

    bag_log = logging.getLogger('uav_rl_ros.bag')
    handler = _Forward(logging.WARNING)
    bag_log.addHandler(handler)
    try:
        yield
    finally:
        bag_log.removeHandler(handler)
