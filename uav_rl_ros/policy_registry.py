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

"""The policy registry: which policies there are, and how a spec becomes one.

A spec is a name (`hover`, `random`, `oracle`, `es`, `optimal`, `dpg`) or `dpg:PATH` /
`dpg:NAME` (a checkpoint file, or a policy shipped with the package). The command line,
the figures and the nodes all build their policies here; it sits below all of them, so
none of them imports back up into the command line.
"""
from __future__ import annotations

import os

import numpy as np

from .baselines import BASELINES, SCENARIO, Policy, make_baseline
from .scenarios import Scenario

__all__ = ["POLICIES", "Policy", "PolicySpecError", "check_policy_spec", "make_policy",
           "policy_seed", "file_problem"]

NAMES = tuple(BASELINES) + ("optimal", "dpg")
POLICIES = NAMES + ("dpg:PATH", "dpg:NAME")
"""What `--policy` accepts, as `uav-rl --help` lists it."""


class PolicySpecError(ValueError):
    """A spec that names no policy, or a checkpoint that cannot be loaded (one line)."""


def file_problem(path: str) -> str | None:
    """Why `path` cannot be read as a file ('no such file', 'is a directory'), or None."""
    if os.path.isdir(path):
        return "is a directory, not a file"
    if not os.path.isfile(path):
        return "no such file"
    return None


def _checkpoint_file(path: str) -> str:
    from .learner.agent import resolve_checkpoint
    return resolve_checkpoint(path)


def shipped_names() -> list:
    from .learner.agent import shipped_policy_names
    return shipped_policy_names()


def check_policy_spec(text: str) -> str:
    """`text` if it names a policy (and a dpg checkpoint that is a file); else PolicySpecError."""
    name, _, path = text.partition(":")
    if name not in NAMES or (path and name != "dpg"):
        raise PolicySpecError(f"unknown policy {text!r} (choose from {', '.join(POLICIES)})")
    if name == "dpg" and ":" in text:
        if not path:
            raise PolicySpecError(f"policy {text!r}: dpg:PATH needs a checkpoint path")
        why = file_problem(_checkpoint_file(path))
        if why:
            raise PolicySpecError(f"checkpoint file {path!r}: {why} (nor a shipped policy: "
                                  f"{', '.join(shipped_names())})")
    return text


def check_dpg_spec(text: str, why: str) -> str:
    """`text` if it names a learned policy (dpg, dpg:PATH, dpg:NAME); else PolicySpecError.

    ``why``: what the caller does with it, for the refusal of any other policy.
    """
    spec = check_policy_spec(text)
    if spec.partition(":")[0] != "dpg":
        raise PolicySpecError(f"{text!r}: {why}; give dpg, dpg:PATH or dpg:NAME")
    return spec


def policy_seed(seed: int) -> int:
    """Return a policy's own seed: a stream of randomness apart from the user draws of `seed`."""
    return int(np.random.SeedSequence([seed, 2]).generate_state(1)[0])


def make_policy(spec: str, scenario: Scenario, seed: int = 0, altitude=SCENARIO):
    """Make the policy named by `spec`; 'optimal' is returned as the string itself.

    `altitude`: the UAV's, for es_filtered's step gain (default: the scenario's; None: not
    told, the area's gain alone); dpg flies at the scenario's (policy_node builds its own).
    """
    name, _, path = spec.partition(":")
    if name in BASELINES and not path:
        return make_baseline(name, scenario, seed=policy_seed(seed), altitude=altitude)
    if spec == "optimal":
        return "optimal"
    if name != "dpg":
        raise PolicySpecError(f"unknown policy {spec!r} (choose from {', '.join(POLICIES)})")
    try:
        from .learner.agent import load_dpg_policy
    except ImportError as e:   # torch missing or broken: say so rather than trace back
        raise PolicySpecError(f"dpg policy unavailable: {e}") from None

    where = f"checkpoint file {path!r}" if path else "the shipped dpg policy"
    try:
        return load_dpg_policy(_checkpoint_file(path) or None, scenario, policy_seed(seed))
    except OSError as e:
        raise PolicySpecError(f"{where}: cannot be read: {e.strerror or e}") from None
    except (ValueError, KeyError, RuntimeError) as e:
        # The loader's own errors (CheckpointError) already name the file.
        text = " ".join(str(e).split())
        raise PolicySpecError(text if (path and path in text) else f"{where}: {text}") from None
