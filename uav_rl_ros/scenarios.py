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

"""Scenarios: where the users are, how they move, and the system parameters.

A scenario is a YAML or JSON file (built-ins live in the package's `config/`
directory as `scenario_<name>.yaml`). Loading validates every field and raises
`ScenarioError` with one line naming the field and the bad value.
"""
from __future__ import annotations

import json
import math
import os
import sys
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np
import yaml

from . import channel as _ch
from .channel import ChannelDraw, ChannelParams
from .loaders import load_yaml, parse_problem, too_big

BUILTIN = ("homogeneous", "heterogeneous", "two-stage", "anywhere", "spread")
MOBILITY_MODELS = ("static", "two_stage", "random_waypoint", "gauss_markov")
_MOBILITY_USES = {"switch_slot": ("two_stage",), "region": ("two_stage",),
                  "speed": ("random_waypoint", "gauss_markov"), "pause": ("random_waypoint",),
                  "alpha": ("gauss_markov",)}
"""Which mobility models read each mobility field (any other is refused: it would do nothing)."""
MAX_WINDOW = 1000
"""Largest L (slots in the difference window): the state is L x K numbers per slot."""
MAX_HORIZON = 10_000
"""Largest T: the SCA's optimum of one episode takes ~95 s at 10,000 slots and more memory
than a machine has beyond (50,000 slots asked for 75 GB)."""
MAX_COORD_M = 1e7
"""Area coordinates and max_step beyond this (10,000 km) are refused: no real flight, and the
optimum's arithmetic degenerates (an area of 1e200 m, a step of 1e300 m)."""
MAX_POWER_DB = 300.0
MAX_POWER_W = 1e30
"""User powers: +-300 dB (a range) or at most 1e30 W, as the link-budget fields (dB +-300)."""
MIN_STEP_FRACTION = 1e-6
"""max_step below this fraction of the area's longer side is refused: the SCA's surrogate
problem turns unbounded in cvxpy from ~3e-8 (a 3 um step on 100 m); 1e-7 still solves."""
MAX_USERS = 10_000
"""Largest K: 20x the K = 500 the nodes are benchmarked at over DDS (msg_docs/faults.md); a
/uav/rss of 10,000 users is 80 kB and the policy's state ~4 MB. policy_node and trainer_node
refuse a /uav/rss with more (2,000,000 users took 744 MB of state)."""
MAX_SEED = 2**32 - 1
"""Largest seed taken (the CLI's --seed, a training config's seed): numpy takes any, but
torch's generator overflows past 2^64, and seeds are offset per episode and per worker."""
FADING = ("none", "rayleigh", "rician")


class ScenarioError(ValueError):
    """A scenario that cannot be used; the message is one line naming the field."""


@dataclass(frozen=True)
class Mobility:
    """How users move during an episode (positions are pre-rolled at reset)."""

    model: str = "static"
    """'static', 'two_stage' (relocate once), 'random_waypoint' or 'gauss_markov'."""
    switch_slot: int = 40
    """two_stage: first slot at which users are in the second region."""
    region: tuple = ((80.0, 100.0), (80.0, 100.0))
    """two_stage: the second region [[xmin, xmax], [ymin, ymax]], metres."""
    speed: float = 0.5
    """random_waypoint / gauss_markov: mean user speed, metres per slot."""
    pause: int = 5
    """random_waypoint: slots a user rests at each waypoint."""
    alpha: float = 0.9
    """gauss_markov: memory of the velocity process in [0, 1)."""


@dataclass(frozen=True)
class Scenario:
    """Everything the simulator needs; the agent sees none of it except start and V."""

    name: str = "custom"
    area: tuple = ((0.0, 100.0), (0.0, 100.0))
    """The flight and user area [[xmin, xmax], [ymin, ymax]], metres."""
    num_users: int = 15
    """K, the number of ground users."""
    placement: str = "region"
    """'region' (uniform in `region`), 'cluster' (a cluster_size square placed uniformly in
    the area), 'uniform' (whole area) or 'explicit' (`positions`)."""
    region: tuple = ((80.0, 100.0), (80.0, 100.0))
    cluster_size: float = 20.0
    clusters: int = 1
    """placement 'cluster': how many cluster_size squares, each placed uniformly in the area;
    every user joins one of them at random (`users: {cluster: 15, clusters: 3}`)."""
    positions: tuple | None = None
    """Explicit user positions, K x 2, metres (placement 'explicit')."""
    powers: tuple | float = 1.0
    """p_k in W: one number for all, a list of K, or ('db_range', low_db, high_db) drawn
    per episode."""
    start: tuple = (10.0, 10.0)
    """q_0, metres (the start of every episode unless `random_start`)."""
    random_start: bool = False
    """Draw q_0 per episode, uniform in `area`, from the episode's seed (`start: uniform`)."""
    horizon: int = 75
    """T, moves per episode."""
    window: int = 3
    """L, slots of RSS differences in the paper's state."""
    max_step: float = 2.0
    """V, the longest move in one slot, metres."""
    bounds: bool = True
    """Keep the UAV inside `area` (a move that would leave it is clipped)."""
    channel: ChannelParams = field(default_factory=ChannelParams)
    mobility: Mobility = field(default_factory=Mobility)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["channel"] = asdict(self.channel)
        d["mobility"] = asdict(self.mobility)
        return json.loads(json.dumps(d))


def config_dir() -> Path:
    """Find the package's config/ directory: a source tree, a pip or a colcon install."""
    here = Path(__file__).resolve().parent
    candidates = [here.parent / "config",
                  Path(sys.prefix) / "share" / "uav_rl_ros" / "config"]
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        if prefix:
            candidates.append(Path(prefix) / "share" / "uav_rl_ros" / "config")
    for c in candidates:
        if (c / "scenario_heterogeneous.yaml").is_file():
            return c
    return candidates[0]


def load_scenario(name_or_path: str | os.PathLike | dict) -> Scenario:
    """Load a built-in name, a path to a YAML/JSON file, or an already-parsed dict."""
    if isinstance(name_or_path, dict):
        return scenario_from_dict(name_or_path)
    s = str(name_or_path)
    if not s.strip():
        raise ScenarioError(f"scenario {s!r}: empty; give a YAML/JSON scenario file or a "
                            f"built-in name ({', '.join(BUILTIN)})")
    if s in BUILTIN:
        path = config_dir() / f"scenario_{s}.yaml"
    else:
        path = Path(s)
        if path.is_dir():
            raise ScenarioError(f"scenario {s!r}: is a directory; give a YAML/JSON scenario "
                                f"file or a built-in name ({', '.join(BUILTIN)})")
        # exists(), not is_file(): a pipe (--scenario <(...)) is a file to read too
        if not path.exists():
            raise ScenarioError(f"scenario {s!r}: no such built-in ({', '.join(BUILTIN)}) or file")
    try:
        text = path.read_text()
        data = json.loads(text) if path.suffix == ".json" else load_yaml(text)
    except (OSError, UnicodeDecodeError, yaml.YAMLError, ValueError, RecursionError) as e:
        raise ScenarioError(f"scenario file {str(path)!r}: cannot be parsed: "
                            f"{parse_problem(e)}") from None
    if not text.strip():
        raise ScenarioError(f"scenario file {str(path)!r}: is empty (start from a built-in "
                            f"one: config/scenario_heterogeneous.yaml)")
    if not isinstance(data, dict):
        raise ScenarioError(f"scenario file {str(path)!r}: top level must be a mapping")
    data.setdefault("name", path.stem.replace("scenario_", ""))
    try:
        return scenario_from_dict(data)
    except ScenarioError as e:
        raise ScenarioError(f"{path}: {e}") from None   # which file, when the user passed several


# ---------------------------------------------------------------------------- validation

_TOP_KEYS = {"name", "description", "area", "users", "start", "horizon", "window", "max_step",
             "altitude", "path_loss_exponent", "ref_gain_db", "noise_power_db", "bounds",
             "channel", "mobility"}
_USER_KEYS = {"count", "region", "cluster", "clusters", "uniform", "positions", "powers"}
_CHANNEL_KEYS = {"shadowing_std_db", "shadowing", "los", "fading", "rician_k_db", "fading_samples",
                 "rss_noise_std_db", "rate_noise_std_rel"}
_SHADOWING_KEYS = {"model", "std_db", "decorrelation_m"}
_LOS_KEYS = {"model", "environment"}
MAX_FADING_SAMPLES = 10000
"""Most pilot samples per slot a scenario may ask for (each is a draw per user and episode)."""
_MOBILITY_KEYS = {"model", *_MOBILITY_USES}


MAX_STD = {"shadowing_std_db": 30.0, "rss_noise_std_db": 30.0, "rate_noise_std_rel": 10.0}
"""Spreads beyond any measured channel (shadowing is 2-12 dB); 1000 dB drove every J to 0."""


def _num(v, name, lo=None, hi=None, lo_open=False, integer=False):
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ScenarioError(f"scenario field {name!r}: expected a number, got {v!r}")
    try:
        f = float(v)
    except OverflowError:
        raise ScenarioError(f"scenario field {name!r}: number too large") from None
    if not math.isfinite(f):
        raise ScenarioError(f"scenario field {name!r}: must be finite, got {v!r}")
    if integer and int(v) != v:
        raise ScenarioError(f"scenario field {name!r}: expected an integer, got {v!r}")
    if lo is not None and (f <= lo if lo_open else f < lo):
        raise ScenarioError(f"scenario field {name!r}: must be {'>' if lo_open else '>='} {lo}, "
                            f"got {v!r}")
    if hi is not None and f > hi:
        raise ScenarioError(f"scenario field {name!r}: must be <= {hi}, got {v!r}")
    return int(v) if integer else f


def _point(v, name):
    if not isinstance(v, (list, tuple)) or len(v) != 2:
        raise ScenarioError(f"scenario field {name!r}: expected [x, y], got {v!r}")
    return (_num(v[0], f"{name}[0]"), _num(v[1], f"{name}[1]"))


def _box(v, name):
    if not isinstance(v, (list, tuple)) or len(v) != 2:
        raise ScenarioError(f"scenario field {name!r}: expected [[xmin, xmax], [ymin, ymax]], "
                            f"got {v!r}")
    out = []
    for i, axis in enumerate(v):
        lo, hi = _point(axis, f"{name}[{i}]")
        if hi < lo:
            raise ScenarioError(f"scenario field {name!r}: min > max in {list(axis)!r}")
        out.append((lo, hi))
    return tuple(out)


def _unknown(d, allowed, where):
    for k in d:
        if k not in allowed:
            raise ScenarioError(f"scenario field {where + str(k)!r}: unknown key "
                                f"(allowed: {', '.join(sorted(allowed))})")


def _section(v, name, allowed, shape=""):
    """Check that field ``name`` is a mapping with only ``allowed`` keys; return it."""
    if not isinstance(v, dict):
        raise ScenarioError(f"scenario field {name!r}: expected a mapping{shape}, got {v!r}")
    _unknown(v, allowed, name + ".")
    return v


def _given(data: dict, name: str):
    """Return section ``name`` of ``data``: {} where absent or empty, else as written.

    ``channel:`` with nothing after it is empty; a [] or false is a mistake for _section to
    name, not an empty section.
    """
    v = data.get(name)
    return {} if v is None else v


def _choice(v, name, allowed):
    if v not in allowed:
        raise ScenarioError(f"scenario field {name!r}: expected one of {allowed}, got {v!r}")
    return v


def scenario_from_dict(data: dict) -> Scenario:
    _unknown(data, _TOP_KEYS, "")
    d = Scenario()
    if "name" in data and not isinstance(data["name"], str):
        raise ScenarioError(f"scenario field 'name': expected a string, got {data['name']!r}")
    kw: dict = {"name": str(data.get("name", d.name))}
    if "area" in data:
        kw["area"] = _box(data["area"], "area")
        if any(abs(c) > MAX_COORD_M for axis in kw["area"] for c in axis):
            raise ScenarioError(f"scenario field 'area': {data['area']!r} reaches beyond "
                                f"{MAX_COORD_M:g} m from the origin")
        if any(hi <= lo for lo, hi in kw["area"]):
            raise ScenarioError(f"scenario field 'area': {data['area']!r} has no extent "
                                f"(each axis needs min < max)")
    area = kw.get("area", d.area)
    if "start" in data:
        s = data["start"]
        if s == "uniform" or (isinstance(s, dict) and set(s) == {"uniform"}
                              and s["uniform"] is True):
            kw["random_start"] = True
        elif isinstance(s, dict):
            raise ScenarioError(f"scenario field 'start': expected [x, y], 'uniform' or "
                                f"{{uniform: true}}, got {s!r}")
        else:
            kw["start"] = _point(s, "start")
    for key, lo, integer, lo_open in (("horizon", 1, True, False), ("window", 1, True, False),
                                      ("max_step", 0, False, True)):
        if key in data:
            kw[key] = _num(data[key], key, lo=lo, integer=integer, lo_open=lo_open,
                           hi={"max_step": MAX_COORD_M, "window": MAX_WINDOW,
                               "horizon": MAX_HORIZON}.get(key))
    if "max_step" in kw or "area" in kw:
        side = max(hi - lo for lo, hi in area)
        step = kw.get("max_step", d.max_step)
        if step < MIN_STEP_FRACTION * side:
            raise ScenarioError(f"scenario field 'max_step': {step!r} m is below "
                                f"{MIN_STEP_FRACTION:g} of the area's side ({side:g} m): the "
                                f"optimum's solver cannot resolve so small a move")
    if "bounds" in data:
        if not isinstance(data["bounds"], bool):
            raise ScenarioError(f"scenario field 'bounds': expected true/false, "
                                f"got {data['bounds']!r}")
        kw["bounds"] = data["bounds"]

    ch = {}
    # Bounds wide enough for any real link budget and narrow enough that every rate, SNR and
    # J stays a finite float (10 ** (5000 / 10) overflows; an altitude of 1e-300 m gives inf).
    for key, lo, hi in (("altitude", 1e-3, 1e5), ("path_loss_exponent", 0.5, 10.0),
                        ("ref_gain_db", -300.0, 300.0), ("noise_power_db", -300.0, 300.0)):
        if key in data:
            ch[key] = _num(data[key], key, lo=lo, hi=hi)
    chan = _section(_given(data, "channel"), "channel", _CHANNEL_KEYS)
    for key in ("shadowing_std_db", "rss_noise_std_db", "rate_noise_std_rel"):
        if key in chan:
            ch[key] = _num(chan[key], f"channel.{key}", lo=0, hi=MAX_STD[key])
    ch.update(_shadowing(chan))
    ch.update(_los(chan))
    if "fading_samples" in chan:
        ch["fading_samples"] = _num(chan["fading_samples"], "channel.fading_samples", lo=1,
                                    hi=MAX_FADING_SAMPLES, integer=True)
    if "rician_k_db" in chan:
        ch["rician_k_db"] = _num(chan["rician_k_db"], "channel.rician_k_db", lo=-100.0, hi=100.0)
    if "fading" in chan:
        ch["fading"] = _choice(chan["fading"], "channel.fading", FADING)
    fading = ch.get("fading", "none")
    for key, uses in (("fading_samples", ("rayleigh", "rician")), ("rician_k_db", ("rician",))):
        if key in chan and fading not in uses:
            raise ScenarioError(f"scenario field 'channel.{key}': only with channel.fading "
                                f"{' or '.join(uses)} (fading is {fading!r})")
    kw["channel"] = ChannelParams(**ch)

    users = _section(_given(data, "users"), "users", _USER_KEYS)
    if "positions" in users:
        pos = users["positions"]
        if not isinstance(pos, (list, tuple)) or not pos:
            raise ScenarioError(f"scenario field 'users.positions': expected a non-empty list "
                                f"of [x, y], got {pos!r}")
        also = sorted({"region", "cluster", "clusters", "uniform"} & set(users))
        if also:
            raise ScenarioError(f"scenario field 'users.{also[0]}': cannot be combined with "
                                f"users.positions (explicit positions place every user)")
        kw["positions"] = tuple(_point(p, f"users.positions[{i}]") for i, p in enumerate(pos))
        kw["placement"] = "explicit"
        kw["num_users"] = len(kw["positions"])
        if len(pos) > MAX_USERS:
            raise ScenarioError(f"scenario field 'users.positions': {len(pos)} users, more than "
                                f"{MAX_USERS}")
        if "count" in users and (_num(users["count"], "users.count", lo=1, integer=True)
                                 != len(pos)):
            raise ScenarioError(f"scenario field 'users.count': {users['count']!r} does not match "
                                f"{len(pos)} positions")
    else:
        if "count" in users:
            kw["num_users"] = _num(users["count"], "users.count", lo=1, hi=MAX_USERS,
                                   integer=True)
        if "cluster" in users:
            also = sorted({"region", "uniform"} & set(users))
            if also:
                raise ScenarioError(f"scenario field 'users.{also[0]}': cannot be combined with "
                                    f"users.cluster (clusters are placed anywhere in the area)")
            kw["placement"] = "cluster"
            kw["cluster_size"] = _num(users["cluster"], "users.cluster", lo=0)
            if kw["cluster_size"] > min(a[1] - a[0] for a in area):
                raise ScenarioError(f"scenario field 'users.cluster': {kw['cluster_size']} m "
                                    f"does not fit the area")
            if "clusters" in users:
                kw["clusters"] = _num(users["clusters"], "users.clusters", lo=1, hi=100,
                                      integer=True)
        elif "clusters" in users:
            raise ScenarioError("scenario field 'users.clusters': needs users.cluster "
                                "(the size of each, metres)")
        elif "uniform" in users and not isinstance(users["uniform"], bool):
            raise ScenarioError(f"scenario field 'users.uniform': expected true/false, "
                                f"got {users['uniform']!r}")
        elif users.get("uniform"):
            if "region" in users:
                raise ScenarioError("scenario field 'users.region': cannot be combined with "
                                    "users.uniform: true (uniform places users over the area)")
            kw["placement"] = "uniform"
        elif "region" in users:
            kw["region"] = _box(users["region"], "users.region")
    k = kw.get("num_users", d.num_users)
    if "powers" in users:
        p = users["powers"]
        if isinstance(p, dict):
            _unknown(p, {"low_db", "high_db"}, "users.powers.")
            lo = _num(p.get("low_db", 0.0), "users.powers.low_db", lo=-MAX_POWER_DB,
                      hi=MAX_POWER_DB)
            hi = _num(p.get("high_db", 0.0), "users.powers.high_db", lo=-MAX_POWER_DB,
                      hi=MAX_POWER_DB)
            if hi < lo:
                raise ScenarioError(f"scenario field 'users.powers': low_db {lo} > high_db {hi}")
            kw["powers"] = ("db_range", lo, hi)
        elif isinstance(p, (list, tuple)):
            if len(p) != k:
                raise ScenarioError(f"scenario field 'users.powers': {len(p)} values "
                                    f"for {k} users")
            kw["powers"] = tuple(_num(x, f"users.powers[{i}]", lo=0, lo_open=True,
                                      hi=MAX_POWER_W) for i, x in enumerate(p))
        else:
            kw["powers"] = _num(p, "users.powers", lo=0, lo_open=True, hi=MAX_POWER_W)

    mob = _given(data, "mobility")
    if isinstance(mob, str):
        mob = {"model": mob}
    _section(mob, "mobility", _MOBILITY_KEYS)
    mkw = {}
    if "model" in mob:
        mkw["model"] = _choice(mob["model"], "mobility.model", MOBILITY_MODELS)
    if "switch_slot" in mob:
        mkw["switch_slot"] = _num(mob["switch_slot"], "mobility.switch_slot", lo=1, integer=True)
    if "region" in mob:
        mkw["region"] = _box(mob["region"], "mobility.region")
    if "speed" in mob:
        # A step beyond the area's shorter side crosses it in one slot: the edge reflection
        # no longer holds (the clip bites) and the users just teleport.
        mkw["speed"] = _num(mob["speed"], "mobility.speed", lo=0)
        narrow = min(hi - lo for lo, hi in area)
        if mkw["speed"] > narrow:
            raise ScenarioError(f"scenario field 'mobility.speed': {mob['speed']!r} m per slot "
                                f"is more than the area's shorter side ({narrow:g} m): a user "
                                f"would cross the area in one slot")
    if "pause" in mob:
        mkw["pause"] = _num(mob["pause"], "mobility.pause", lo=0, integer=True)
    if "alpha" in mob:
        mkw["alpha"] = _num(mob["alpha"], "mobility.alpha", lo=0, hi=0.999)
    model = mkw.get("model", Mobility.model)
    for key in ("switch_slot", "region", "speed", "pause", "alpha"):
        if key in mob and model not in _MOBILITY_USES[key]:
            raise ScenarioError(f"scenario field 'mobility.{key}': only for model "
                                f"{' or '.join(repr(m) for m in _MOBILITY_USES[key])} "
                                f"(model is {model!r})")
    kw["mobility"] = Mobility(**mkw)
    horizon = kw.get("horizon", d.horizon)
    if kw["mobility"].model == "two_stage" and kw["mobility"].switch_slot > horizon:
        raise ScenarioError(f"scenario field 'mobility.switch_slot': {kw['mobility'].switch_slot} "
                            f"is after the last slot (horizon {horizon}): the users would never "
                            f"move")
    start = kw.get("start", d.start)
    if (kw.get("bounds", d.bounds) and not kw.get("random_start")
            and not all(lo <= c <= hi for c, (lo, hi) in zip(start, area))):
        # The first move would clip the UAV into the area, so q_0 would not be where J starts.
        raise ScenarioError(f"scenario field 'start': {list(start)!r} is outside the area "
                            f"{[list(a) for a in area]!r}")
    if kw.get("bounds", d.bounds):
        # The SCA optimum is not confined to the area; with every user inside it, it need not
        # be (moving towards the users' box shortens every distance), so refuse users outside.
        places = []
        if kw.get("positions"):
            places += [(f"users.positions[{i}]", ((x, x), (y, y)), True, [x, y])
                       for i, (x, y) in enumerate(kw["positions"])]
        elif kw.get("placement", d.placement) == "region":
            places.append(("users.region", kw.get("region", d.region), "region" in kw, None))
        if kw["mobility"].model == "two_stage":
            places.append(("mobility.region", kw["mobility"].region, "region" in mob, None))
        for name, box, given, point in places:
            if not all(alo <= lo and hi <= ahi for (lo, hi), (alo, ahi) in zip(box, area)):
                shown = point if point is not None else [list(b) for b in box]
                raise ScenarioError(
                    f"scenario field {name!r}: {shown!r}"
                    f"{'' if given else ' (the default)'} is outside the area "
                    f"{[list(a) for a in area]!r} the UAV may fly in (bounds: true): the "
                    f"optimum would lie outside it too; move the users or set bounds: false")
    scn = replace(d, **kw)
    problem = episode_memory_problem(scn, 1)
    if problem:
        raise ScenarioError(problem)
    return scn


def _shadowing(chan: dict) -> dict:
    """channel.shadowing: {model: iid|correlated, std_db: S, decorrelation_m: D}."""
    if "shadowing" not in chan:
        return {}
    sh = _section(chan["shadowing"], "channel.shadowing", _SHADOWING_KEYS,
                  " {model, std_db, decorrelation_m}")
    if "shadowing_std_db" in chan:
        raise ScenarioError("scenario field 'channel.shadowing_std_db': give either it "
                            "(the i.i.d. shadowing) or channel.shadowing, not both")
    model = _choice(sh.get("model", "iid"), "channel.shadowing.model", _ch.SHADOWING_MODELS)
    if "std_db" not in sh:
        raise ScenarioError("scenario field 'channel.shadowing.std_db': required (the "
                            "shadowing's standard deviation, dB; without it there is none)")
    out = {"shadowing_model": model}
    if "std_db" in sh:
        out["shadowing_std_db"] = _num(sh["std_db"], "channel.shadowing.std_db", lo=0,
                                       hi=MAX_STD["shadowing_std_db"])
    if "decorrelation_m" in sh:
        if model != "correlated":
            raise ScenarioError("scenario field 'channel.shadowing.decorrelation_m': only for "
                                "model 'correlated'")
        out["decorrelation_m"] = _num(sh["decorrelation_m"], "channel.shadowing.decorrelation_m",
                                      lo=0, lo_open=True)
    return out


def _los(chan: dict) -> dict:
    """Read channel.los (model and environment) into keyword arguments.

    {model: none|mean_excess|realised, environment: suburban|urban|dense_urban|high_rise}.
    """
    if "los" not in chan:
        return {}
    los = _section(chan["los"], "channel.los", _LOS_KEYS, " {model, environment}")
    if "model" not in los:
        raise ScenarioError("scenario field 'channel.los.model': required (none, mean_excess "
                            "or realised; without it there is no LoS model)")
    out = {"los_model": _choice(los["model"], "channel.los.model", _ch.LOS_MODELS)}
    if "environment" in los and out["los_model"] == "none":
        raise ScenarioError(f"scenario field 'channel.los.environment': "
                            f"{los['environment']!r} with model none (no LoS model reads it)")
    if "environment" in los:
        out["los_environment"] = _choice(los["environment"], "channel.los.environment",
                                         tuple(_ch.LOS_ENVIRONMENTS))
    return out


def episode_memory_problem(scn: Scenario, episodes: int) -> str | None:
    """None if `episodes` episodes of users and channel fit in memory, else a line naming it."""
    t_len, k = scn.horizon + 1, scn.num_users
    tracks = 16.0 * t_len * k * episodes              # (N, T+1, K, 2) float64
    draw = float(_ch.episode_draw_bytes(scn.channel, k)) * episodes
    why = too_big(tracks + draw)
    if why is None:
        return None
    if episodes > 1 and episode_memory_problem(scn, 1) is None:
        # One episode fits: it is the number of episodes, not the scenario, that is too big.
        what = ("their channel draws" if draw > tracks
                else f"their user tracks ({t_len} slots x {k} users each)")
        return f"{episodes} episodes: {what} would take {why.removeprefix('needs ')}"
    per = f"{episodes} episodes of " if episodes > 1 else ""
    if draw > tracks:
        return (f"scenario field 'users.count': {k} users with correlated shadowing "
                f"({_ch.SHADOWING_SINUSOIDS} sinusoids each): {per}the channel draw {why}")
    field, value = ("horizon", scn.horizon) if t_len >= k else ("users.count", k)
    return (f"scenario field {field!r}: {value} ({t_len} slots x {k} users): "
            f"{per}the user tracks {why}")


# ---------------------------------------------------------------------------- user draws

@dataclass
class UserDraw:
    """The hidden truth of N episodes: user positions and powers, start and channel draw."""

    tracks: np.ndarray
    """(N, T+1, K, 2) user positions; slot t (after t moves) uses tracks[:, t]."""
    powers: np.ndarray
    """(N, K) transmit powers p_k, W."""
    starts: np.ndarray | None = None
    """(N, 2) q_0 of each episode, metres (None: the scenario's `start`)."""
    channel: ChannelDraw | None = None
    """The large-scale channel of each episode (None: nothing drawn, e.g. the paper's channel)."""

    def select(self, idx) -> "UserDraw":
        """Select some episodes (a slice or an index array), with all they carry."""
        return UserDraw(self.tracks[idx], self.powers[idx],
                        None if self.starts is None else self.starts[idx],
                        None if self.channel is None else self.channel.select(idx))

    def start_points(self, scn: Scenario) -> np.ndarray:
        """(N, 2) q_0 of every episode."""
        if self.starts is not None:
            return np.asarray(self.starts, float)
        return np.broadcast_to(np.asarray(scn.start, float), (self.powers.shape[0], 2)).copy()


def _uniform_in(box, shape, rng):
    lo = np.array([box[0][0], box[1][0]])
    hi = np.array([box[0][1], box[1][1]])
    return lo + (hi - lo) * rng.random(shape + (2,))


def draw_users(scn: Scenario, n: int, rng: np.random.Generator) -> UserDraw:
    """Draw N episodes' users (placement, powers, the whole mobility track), starts and channel.

    The random start and the episode's channel draw come after the users from the same
    generator, and only when the scenario has them: the paper's scenarios draw exactly
    what they always drew.
    """
    k, t_len = scn.num_users, scn.horizon + 1
    problem = episode_memory_problem(scn, n)
    if problem:
        raise ScenarioError(problem)
    area = np.array(scn.area)
    if scn.placement == "explicit":
        w0 = np.broadcast_to(np.array(scn.positions, float), (n, k, 2)).copy()
    elif scn.placement == "cluster":
        c = scn.cluster_size
        corner = _uniform_in(((area[0, 0], area[0, 1] - c), (area[1, 0], area[1, 1] - c)),
                             (n, scn.clusters), rng)
        if scn.clusters > 1:
            # (one cluster draws exactly what it always drew)
            corner = np.take_along_axis(corner, rng.integers(0, scn.clusters, (n, k))[..., None],
                                        axis=1)
        w0 = corner + c * rng.random((n, k, 2))
    elif scn.placement == "uniform":
        w0 = _uniform_in(scn.area, (n, k), rng)
    else:
        w0 = _uniform_in(scn.region, (n, k), rng)

    if isinstance(scn.powers, tuple) and scn.powers and scn.powers[0] == "db_range":
        _, lo, hi = scn.powers
        powers = 10.0 ** (rng.uniform(lo, hi, (n, k)) / 10.0)
    else:
        powers = np.broadcast_to(np.asarray(scn.powers, float), (n, k)).copy()

    m = scn.mobility
    tracks = np.repeat(w0[:, None], t_len, axis=1)
    if m.model == "two_stage":
        w1 = _uniform_in(m.region, (n, k), rng)
        tracks[:, min(m.switch_slot, t_len):] = w1[:, None]
    elif m.model == "random_waypoint":
        tracks = _random_waypoint(w0, t_len, m, area, rng)
    elif m.model == "gauss_markov":
        tracks = _gauss_markov(w0, t_len, m, area, rng)
    starts = draw_starts(scn, n, rng)
    draw = _ch.draw_episode_channel(scn.channel, n, k, rng)
    return UserDraw(tracks=tracks, powers=powers, starts=starts, channel=draw)


def draw_starts(scn: Scenario, n: int, rng: np.random.Generator) -> np.ndarray:
    """(N, 2) q_0 per episode: uniform in the area if `random_start` (from rng), else `start`."""
    if scn.random_start:
        return _uniform_in(scn.area, (n,), rng)
    return np.broadcast_to(np.asarray(scn.start, float), (n, 2)).copy()


def _random_waypoint(w0, t_len, m: Mobility, area, rng):
    n, k, _ = w0.shape
    pos = w0.copy()
    goal = _uniform_in(tuple(map(tuple, area)), (n, k), rng)
    rest = np.zeros((n, k), int)
    out = np.empty((n, t_len, k, 2))
    out[:, 0] = pos
    for t in range(1, t_len):  # loop over time only; users and episodes are vectorised
        delta = goal - pos
        dist = np.linalg.norm(delta, axis=-1)
        moving = rest == 0
        step = np.minimum(dist, m.speed)
        pos = pos + np.where(moving[..., None],
                             delta / np.maximum(dist, 1e-9)[..., None] * step[..., None], 0.0)
        arrived = moving & (dist <= m.speed)
        rest = np.where(arrived, m.pause, np.maximum(rest - 1, 0))
        # The next waypoint is chosen on arrival; the pause only delays leaving for it.
        goal = np.where(arrived[..., None], _uniform_in(tuple(map(tuple, area)), (n, k), rng),
                        goal)
        out[:, t] = pos
    return out


GM_SPEED_STD = 0.2
"""gauss_markov: std of the speed process, as a fraction of the mean speed."""
GM_HEADING_STD = np.pi / 4
"""gauss_markov: std of the heading process, radians."""


def _gauss_markov(w0, t_len, m: Mobility, area, rng):
    # Speed and heading are separate AR(1) processes around their means (Camp et al.'s
    # Gauss-Markov model), so the mean speed is m.speed; an AR(1) on the velocity vector
    # with that std per axis would move users about 1.5x faster than configured.
    n, k, _ = w0.shape
    pos = w0.copy()
    mean_heading = rng.uniform(0, 2 * np.pi, (n, k))
    heading = mean_heading.copy()
    speed = np.full((n, k), float(m.speed))
    out = np.empty((n, t_len, k, 2))
    out[:, 0] = pos
    a = m.alpha
    innov = np.sqrt(1 - a * a)
    lo, hi = area[:, 0], area[:, 1]
    for t in range(1, t_len):
        speed = (a * speed + (1 - a) * m.speed
                 + innov * GM_SPEED_STD * m.speed * rng.standard_normal((n, k)))
        speed = np.maximum(speed, 0.0)
        heading = (a * heading + (1 - a) * mean_heading
                   + innov * GM_HEADING_STD * rng.standard_normal((n, k)))
        pos = pos + speed[..., None] * np.stack([np.cos(heading), np.sin(heading)], -1)
        # Reflect at the area's edges so users stay inside (the clip only bites on a step
        # longer than the area is wide); mirror the heading and its mean with the position.
        below, above = pos < lo, pos > hi
        pos = np.clip(np.where(below, 2 * lo - pos, np.where(above, 2 * hi - pos, pos)), lo, hi)
        fx = below[..., 0] | above[..., 0]
        fy = below[..., 1] | above[..., 1]
        heading = np.where(fx, np.pi - heading, heading)
        mean_heading = np.where(fx, np.pi - mean_heading, mean_heading)
        heading = np.where(fy, -heading, heading)
        mean_heading = np.where(fy, -mean_heading, mean_heading)
        out[:, t] = pos
    return out
