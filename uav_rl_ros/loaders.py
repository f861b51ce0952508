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

"""Reading the files users write: one YAML loader, one-line parse errors, a memory check.

Low level on purpose (it imports nothing of the package), so the scenario loader and the
training configuration share it.

YAML 1.1, which PyYAML implements, reads `1e-3` and `1E5` as strings (its floats need a
dot); YAML 1.2 and JSON read them as numbers, and so does `load_yaml`.
"""
from __future__ import annotations

import os
import re

import yaml


class _Loader(yaml.SafeLoader):
    """yaml.SafeLoader with YAML 1.2's floats (1e-3, 1E+5, .5, 6.02e23) and no duplicate keys.

    PyYAML keeps the last of two equal keys (`horizon: 50` then `horizon: 60` is 60); YAML
    says keys are unique, and a second one is almost always an edit that went wrong.
    """

    def construct_mapping(self, node, deep=False):
        seen = set()
        for key_node, _ in node.value:
            if key_node.tag == "tag:yaml.org,2002:merge":
                continue            # `<<: *base`: later keys override merged ones by design
            key = self.construct_object(key_node, deep=True)
            try:
                duplicate = key in seen
                seen.add(key)
            except TypeError:
                continue            # an unhashable key: the base class says so
            if duplicate:
                raise yaml.constructor.ConstructorError(
                    "while constructing a mapping", node.start_mark,
                    f"found duplicate key {key!r}", key_node.start_mark)
        return super().construct_mapping(node, deep=deep)


_FLOAT = re.compile(r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
                    |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
                    |\.[0-9_]+(?:[eE][-+]?[0-9]+)?
                    |[-+]?[0-9][0-9_]*(?::[0-5]?[0-9])+\.[0-9_]*
                    |[-+]?\.(?:inf|Inf|INF)
                    |\.(?:nan|NaN|NAN))$""", re.X)
# Replace the float resolver (same first characters as PyYAML's, plus the exponent forms).
_Loader.yaml_implicit_resolvers = {
    ch: [(tag, rx) for tag, rx in resolvers if tag != "tag:yaml.org,2002:float"]
    for ch, resolvers in yaml.SafeLoader.yaml_implicit_resolvers.items()}
_Loader.add_implicit_resolver("tag:yaml.org,2002:float", _FLOAT, list("-+0123456789."))


def load_yaml(text: str):
    """Parse YAML text safely, with YAML 1.2 numbers; raises yaml.YAMLError."""
    return yaml.load(text, Loader=_Loader)


def parse_problem(e: Exception) -> str:
    """One line saying what is wrong where; YAML's own message spans several lines."""
    mark = getattr(e, "problem_mark", None)
    if isinstance(e, yaml.MarkedYAMLError) and e.problem and mark is not None:
        return f"{e.problem} at line {mark.line + 1}, column {mark.column + 1}"
    text = " ".join(str(e).split())
    return text or type(e).__name__


def memory_limit_bytes() -> int:
    """Return what one allocation sized by a file may take: half the physical memory."""
    try:
        return os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE") // 2
    except (ValueError, OSError, AttributeError):
        return 8 << 30


def format_bytes(n: float) -> str:
    """1536 -> '1.5 KiB'."""
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if abs(n) < 1024 or unit == "PiB":
            return f"{n:.3g} {unit}" if unit != "B" else f"{int(n)} B"
        n /= 1024.0
    return f"{n:.3g} EiB"


def too_big(nbytes: float, limit: int | None = None) -> str | None:
    """None if nbytes fits, else 'needs X, more than the Y this machine allows'."""
    limit = memory_limit_bytes() if limit is None else limit
    if nbytes <= limit:
        return None
    return (f"needs {format_bytes(nbytes)} of memory, more than the {format_bytes(limit)} "
            "allowed here")


RSS_LIMIT_DBW = 1e3
"""Largest |RSS| in dBW a node or a recording takes as a reading (10^100 W): a finite 1e308
is a broken publisher's, not a receiver's, and would swamp the rate fit for the episode."""

MAX_AREA_M = 1e7
"""Largest |coordinate| of an area read from a message or a recording, metres (1e300 made
the slope feature inf)."""


def json_area(value) -> tuple | None:
    """((xmin, xmax), (ymin, ymax)) from a JSON [[xmin, xmax], [ymin, ymax]], else None.

    Finite numbers (not booleans, not strings), xmin < xmax and ymin < ymax, within
    MAX_AREA_M: one check for the nodes' start events and the recordings read back.
    """
    def number(x):
        if isinstance(x, bool) or not isinstance(x, (int, float)):
            return False
        try:
            return -MAX_AREA_M <= float(x) <= MAX_AREA_M
        except OverflowError:
            return False
    if not (isinstance(value, list) and len(value) == 2
            and all(isinstance(a, list) and len(a) == 2 and all(map(number, a))
                    and a[0] < a[1] for a in value)):
        return None
    return tuple((float(a[0]), float(a[1])) for a in value)


def json_altitude(value) -> float | None:
    """Return the UAV's altitude from a JSON number: finite, > 0, within MAX_AREA_M; else None.

    The one check for the nodes' start events and the recordings read back (None: not told,
    and the step gain is the area's alone, features.gain_scale).
    """
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    try:
        v = float(value)
    except OverflowError:
        return None
    return v if 0.0 < v <= MAX_AREA_M else None
