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

"""Helpers for tests and benchmarks that run real DDS between processes on one machine.

``loopback_env()`` returns environment variables for a child process (or this one):
Cyclone DDS on the loopback interface only, multicast off, a ROS domain id that no other
process on this machine holds (claimed with an flock'ed file, released when this process
exits), and ``UAV_RL_TRANSPORT=dds``.
"""

import fcntl
import os
import tempfile

__all__ = ['LOOPBACK_CYCLONEDDS_URI', 'claim_domain_id', 'loopback_env']

LOOPBACK_CYCLONEDDS_URI = (
    '<CycloneDDS><Domain><General><Interfaces><NetworkInterface name="lo"/></Interfaces>'
    '<AllowMulticast>false</AllowMulticast></General><Discovery>'
    '<ParticipantIndex>auto</ParticipantIndex>'
    '<MaxAutoParticipantIndex>30</MaxAutoParticipantIndex>'
    '<Peers><Peer address="127.0.0.1"/></Peers></Discovery></Domain></CycloneDDS>'
)

_held: dict[int, int] = {}  # domain id -> open lock fd (kept for the process lifetime)
_counter = [0]


def claim_domain_id(low: int = 1, high: int = 200) -> int:
    """Claim a domain id in [low, high] that no other live process here holds."""
    span = high - low + 1
    start = (os.getpid() * 7 + _counter[0] * 13) % span
    _counter[0] += 1
    lock_dir = os.path.join(tempfile.gettempdir(), 'uav_rl_ros_dds_domains')
    os.makedirs(lock_dir, exist_ok=True)
    for k in range(span):
        domain = low + (start + k) % span
        if domain in _held:
            continue
        fd = os.open(os.path.join(lock_dir, f'{domain}.lock'), os.O_CREAT | os.O_RDWR, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            continue
        _held[domain] = fd
        return domain
    raise RuntimeError(f'no free ROS domain id in {low}..{high}')


def loopback_env(domain_id: int | None = None, base: dict | None = None) -> dict:
    """Return ``base`` (default os.environ) plus loopback Cyclone settings and a domain id."""
    env = dict(os.environ if base is None else base)
    env['CYCLONEDDS_URI'] = LOOPBACK_CYCLONEDDS_URI
    env['ROS_DOMAIN_ID'] = str(claim_domain_id() if domain_id is None else domain_id)
    env['UAV_RL_TRANSPORT'] = 'dds'
    return env
