"""Shared pieces of the fault, loss and two-host tests (this module holds no tests).

- ``short_scenario``: the heterogeneous users with a shorter horizon, as a scenario file;
- ``Observer``: raw cyclonedds readers drained by a background thread, so that a test
  can wait on the wire while nothing it sees is lost to a reader's history depth;
- ``check_twists``: every /uav/cmd_move seen is finite, with 0 <= z <= V and the
  unused fields 0;
- ``Relay``: a dropping relay between two topics (drops a seeded share of samples);
- ``reference_returns``: J of the same episodes flown in one process (SimCore ->
  PolicyCore, no middleware), what a lossless lockstep run must reproduce.
"""

import math
import threading
import time
from pathlib import Path

import numpy as np
import yaml

from helpers.nodes import Wire, fly, take

V = 2.0


def short_scenario(folder, horizon: int = 40, users: int = 15, name: str = 'short') -> Path:
    """The heterogeneous scenario with ``horizon`` slots and ``users`` users, as YAML."""
    from uav_rl_ros.scenarios import config_dir

    data = yaml.safe_load((config_dir() / 'scenario_heterogeneous.yaml').read_text())
    data.update(name=name, horizon=int(horizon))
    data['users']['count'] = int(users)
    path = Path(folder) / f'{name}.yaml'
    path.write_text(yaml.safe_dump(data))
    return path


def reference_returns(scenario_path, seed: int, episodes: int, checkpoint) -> list:
    """J of ``episodes`` episodes of ``seed`` flown by a fresh dpg PolicyCore in-process."""
    from uav_rl_ros.nodes.policy_core import PolicyCore, PolicyFactory
    from uav_rl_ros.nodes.sim_core import SimCore
    from uav_rl_ros.scenarios import load_scenario

    scn = load_scenario(str(scenario_path))
    returns, _ = fly(SimCore(scn, seed, episodes), PolicyCore(PolicyFactory('dpg', str(checkpoint))))
    return returns


def optimal_ratio(scenario_path, seed: int, episodes: int, returns) -> list:
    """J / J* for each episode of ``seed`` (J* the SCA optimum, cached per session)."""
    from uav_rl_ros.evaluate import eval_users, optimal_returns
    from uav_rl_ros.scenarios import load_scenario

    scn = load_scenario(str(scenario_path))
    j_opt, _ = optimal_returns(scn, eval_users(scn, episodes, seed))
    return [float(j) / float(o) for j, o in zip(returns, j_opt)]


def check_twists(samples, max_step: float = V):
    """Assert every Twist is finite, 0 <= z <= V, and uses only linear.x and angular.z."""
    for s in samples:
        values = (s.linear.x, s.linear.y, s.linear.z, s.angular.x, s.angular.y, s.angular.z)
        assert all(math.isfinite(v) for v in values), f'non-finite Twist {values}'
        assert 0.0 <= s.linear.x <= max_step, f'step z = {s.linear.x} outside [0, {max_step}]'
        assert (s.linear.y, s.linear.z, s.angular.x, s.angular.y) == (0.0, 0.0, 0.0, 0.0)
    return len(samples)


class Observer:
    """Raw readers on one domain, drained every few ms into lists (with arrival times)."""

    def __init__(self, wire: Wire):
        self.wire = wire
        self._readers = {}
        self._got = {}
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = None

    def add(self, name: str, topic: str, type_name: str, latched: bool = False):
        self._readers[name] = self.wire.reader(topic, type_name, latched=latched, depth=100000)
        self._got[name] = []
        return self._readers[name]

    def start(self):
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()
        return self

    def _run(self):
        while not self._stop.is_set():
            for name, reader in self._readers.items():
                samples = take(reader, 5000)
                if samples:
                    now = time.monotonic()
                    with self._lock:
                        self._got[name].extend((now, s) for s in samples)
            time.sleep(0.005)

    def samples(self, name: str, since: float = -math.inf) -> list:
        with self._lock:
            return [s for t, s in self._got[name] if t >= since]

    def timed(self, name: str) -> list:
        with self._lock:
            return list(self._got[name])

    def wait(self, fn, timeout: float = 30.0, what: str = 'condition'):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            got = fn(self)
            if got:
                return got
            time.sleep(0.02)
        raise AssertionError(f'timed out waiting for {what}')

    def stop(self):
        self._stop.set()
        if self._thread is not None:
            self._thread.join(5)


def rss_key(sample) -> tuple:
    return int(sample.data[0]), int(sample.data[1])


class Relay:
    """Forward samples from ``src`` to ``dst`` (same type), dropping a share ``p`` of them.

    The decision for the n-th sample is the n-th draw of a seeded generator, so a run's
    drop pattern is fixed by its seed (which slot it hits still depends on timing).
    Forwarding runs in Cyclone's listener thread, as the samples arrive.
    """

    def __init__(self, wire: Wire, src: str, dst: str, type_name: str, p: float, seed: int):
        from cyclonedds.core import Listener
        from cyclonedds.sub import DataReader

        self.p = float(p)
        self.rng = np.random.default_rng(seed)
        self.forwarded = 0
        self.dropped = 0
        self._lock = threading.Lock()
        self.writer = wire.writer(dst, type_name)
        self.reader = DataReader(wire.dp, wire._topic(src, wire.t[type_name]),
                                 qos=wire.qos(False, 1000),
                                 listener=Listener(on_data_available=self._on_data))

    def _on_data(self, reader):
        for s in take(reader, 1000):
            with self._lock:
                drop = self.rng.random() < self.p
                if drop:
                    self.dropped += 1
                else:
                    self.forwarded += 1
            if not drop:
                self.writer.write(s)

    def close(self):
        """Detach the listener first: a callback must not run into a deleted reader."""
        self.reader.set_listener(None)

    def set_loss(self, p: float):
        with self._lock:
            self.p = float(p)
            self.forwarded = self.dropped = 0
