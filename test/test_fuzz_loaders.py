"""Hostile files: random and mutated bytes and documents into every loader.

The scenario loader may only answer a Scenario or a ScenarioError, the MCAP reader and
the tracking reader a Bag / episodes or a BagError, the checkpoint loaders an agent or a
CheckpointError (policy_node's factory a PolicyError) -- never another exception, never
a hang (a per-example deadline). The inputs are random text and bytes, and real files
(the built-in scenarios, a recorded run, a trained checkpoint) with random damage.

Bugs this suite found are fixed and kept as regression tests (test_fixed_bug_*); any
new known bug would be listed in ``KNOWN`` and tolerated by the property tests until fixed.
"""
from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import example, given
from hypothesis import strategies as st

from uav_rl_ros.bag import BagError, open_bag, read_tracking_run
from uav_rl_ros.learner.agent import load_agent
from uav_rl_ros.learner.checkpoint import CheckpointError, read_checkpoint
from uav_rl_ros.scenarios import BUILTIN, Scenario, ScenarioError, config_dir, load_scenario

from helpers.fuzz import ANY_FLOAT, JSONISH, fuzz
from helpers.nodes import make_checkpoint, write_tracking_bag

pytestmark = pytest.mark.timeout(240)

# (exception type, message pattern) of known, unfixed bugs that the property tests tolerate.
# All bugs this suite found are fixed; their regression tests are below (test_fixed_bug_*).
KNOWN: dict = {}


class Blobs(list):
    """The bytes of real files, with a short repr (hypothesis prints its arguments)."""

    def __repr__(self):
        return f"<{len(self)} real files, {sum(map(len, self))} bytes>"


def _known(kind: str, exc: BaseException) -> bool:
    return any(isinstance(exc, t) and re.search(rx, str(exc)) for t, rx in KNOWN.get(kind, []))


# --- scenarios ---------------------------------------------------------------------------

BUILTIN_DICTS = [yaml.safe_load((config_dir() / f"scenario_{n}.yaml").read_text()) for n in BUILTIN]


def _load_scenario(arg):
    """load_scenario(arg); the Scenario, or None for a ScenarioError (or a known bug)."""
    try:
        scn = load_scenario(arg)
    except ScenarioError as exc:
        assert "\n" not in str(exc), "a user error is one line"
        return None
    except Exception as exc:  # noqa: BLE001 -- anything else is the finding
        if _known("scenario", exc):
            return None
        raise
    assert isinstance(scn, Scenario)
    return scn


def _set_path(doc, path, value):
    """``doc`` with the value at key/index ``path`` (a list of draws) replaced."""
    node = doc
    for i, step in enumerate(path):
        if isinstance(node, dict) and node:
            key = sorted(node, key=str)[step % len(node)]
        elif isinstance(node, list) and node:
            key = step % len(node)
        else:
            return doc
        if i == len(path) - 1 or not isinstance(node[key], (dict, list)):
            node[key] = value
            return doc
        node = node[key]
    return doc


@st.composite
def mutated_scenarios(draw):
    doc = json.loads(json.dumps(draw(st.sampled_from(BUILTIN_DICTS))))
    for _ in range(draw(st.integers(1, 3))):
        how = draw(st.sampled_from(["set", "set", "set", "drop", "add"]))
        if how == "set":
            doc = _set_path(doc, draw(st.lists(st.integers(0, 50), min_size=1, max_size=3)),
                            draw(JSONISH))
        elif how == "drop" and doc:
            doc.pop(sorted(doc, key=str)[draw(st.integers(0, len(doc) - 1))])
        else:
            doc[draw(st.text(max_size=8))] = draw(JSONISH)
    return doc


@fuzz(300)
@given(st.one_of(mutated_scenarios(), st.dictionaries(st.text(max_size=10), JSONISH, max_size=6)))
def test_scenario_dicts_load_or_raise_scenario_error(doc):
    scn = _load_scenario(doc)
    if scn is not None:
        assert scn.num_users >= 1 and scn.horizon >= 1 and scn.max_step > 0


def _yaml_or_json(doc, as_json: bool) -> str:
    try:
        return json.dumps(doc) if as_json else yaml.safe_dump(doc)
    except (ValueError, TypeError, yaml.YAMLError):
        return repr(doc)


@st.composite
def scenario_texts(draw):
    as_json = draw(st.booleans())
    kind = draw(st.sampled_from(["doc", "doc", "text", "spliced"]))
    if kind == "text":
        text = draw(st.text(max_size=200))
    else:
        text = _yaml_or_json(draw(mutated_scenarios()), as_json)
        if kind == "spliced":      # a random cut and insertion in a real document
            cut = draw(st.integers(0, len(text)))
            text = text[:cut] + draw(st.text(max_size=20)) + text[cut + draw(st.integers(0, 20)):]
    return (".json" if as_json else ".yaml"), text


@fuzz(200)
@given(scenario_texts())
@example((".yaml", "horizon: .nan\n"))
@example((".yaml", "users: {count: .inf}\n"))
@example((".json", '{"horizon": 1' + "0" * 400 + "}"))
@example((".json", "[" * 100_000))
@example((".yaml", "[" * 100_000))
@example((".yaml", "a: &a [*a]\n"))
@example((".yaml", "!!python/object/apply:os.system ['true']\n"))
@example((".yaml", "\x00\xff"))
def test_scenario_files_load_or_raise_scenario_error(tmp_path_factory, case):
    suffix, text = case
    path = tmp_path_factory.mktemp("scn") / f"fuzz{suffix}"
    path.write_text(text, errors="surrogatepass")
    _load_scenario(str(path))


@pytest.mark.parametrize("doc", [{"horizon": float("nan")}, {"users": {"count": float("inf")}},
                                 {"mobility": {"pause": float("nan")}}])
def test_fixed_bug_nonfinite_integer_field(doc):
    with pytest.raises(ScenarioError):
        load_scenario(doc)


def test_fixed_bug_huge_integer():
    with pytest.raises(ScenarioError):
        load_scenario({"max_step": 10**400})


@pytest.mark.parametrize("suffix, text", [(".yaml", "[" * 100_000), (".json", "[" * 100_000),
                                          (".json", '{"horizon": 1' + "0" * 5000 + "}")])
def test_fixed_bug_parser_errors(tmp_path, suffix, text):
    path = tmp_path / f"s{suffix}"
    path.write_text(text)
    with pytest.raises(ScenarioError):
        load_scenario(str(path))


def test_fixed_bug_reaches_sim_node_as_a_traceback(tmp_path):
    from helpers.nodes import node_env

    bad = tmp_path / "bad.yaml"
    bad.write_text("horizon: .nan\n")
    r = subprocess.run([sys.executable, "-m", "uav_rl_ros.nodes.sim_node", "--ros-args",
                        "-p", f"scenario:={bad}"], capture_output=True, text=True, timeout=60,
                       env=node_env())
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr[-300:]


# --- MCAP bags ---------------------------------------------------------------------------

MAGIC = b"\x89MCAP0\r\n"


@pytest.fixture(scope="module")
def real_bags(tmp_path_factory):
    """Bytes of small recorded runs: zstd and uncompressed chunks."""
    import dataclasses

    from uav_rl_ros.bag import writer as bag_writer

    scn = dataclasses.replace(load_scenario("heterogeneous"), horizon=5, num_users=3)
    rng = np.random.default_rng(0)
    moves = list(zip(rng.uniform(0, 2, 10).tolist(), rng.uniform(0, 6, 10).tolist()))
    d = tmp_path_factory.mktemp("bags")
    out = [write_tracking_bag(d / "a.mcap", scn, 1, 2, moves).read_bytes()]
    # The same run with uncompressed chunks (another decoding path).
    path = d / "b.mcap"
    with open_bag(d / "a.mcap") as src, bag_writer.BagWriter(path, compression="none") as w:
        for name, info in src.topics.items():
            w.add_topic(name, info.type, "reliable")
        for topic, log_time, data in src.messages():
            w.write(topic, data, log_time, log_time)
    out.append(path.read_bytes())
    return Blobs(out)


def _read_all(path):
    """Open a bag and read everything it offers; BagError is the only allowed failure."""
    n = None
    try:
        with open_bag(path) as b:
            _ = b.topics, b.metadata, b.truncated
            n = sum(1 for _ in b.messages())
            b.read_topics()
    except BagError as exc:
        assert str(exc)
    except Exception as exc:  # noqa: BLE001 -- anything else is the finding
        if not _known("bag", exc):
            raise
    try:
        read_tracking_run(path)
    except BagError:
        pass
    except Exception as exc:  # noqa: BLE001
        if not _known("bag", exc):
            raise
    return n


@st.composite
def damaged(draw, bags):
    data = bytearray(bags[draw(st.integers(0, len(bags) - 1))])
    for _ in range(draw(st.integers(1, 4))):
        if not data:
            break
        how = draw(st.sampled_from(["flip", "flip", "overwrite", "truncate", "insert", "delete"]))
        pos = draw(st.integers(0, max(0, len(data) - 1)))
        if how == "flip":
            data[pos] ^= 1 << draw(st.integers(0, 7))
        elif how == "overwrite":
            junk = draw(st.binary(min_size=1, max_size=16))
            data[pos:pos + len(junk)] = junk
        elif how == "truncate":
            del data[pos:]
        elif how == "insert":
            data[pos:pos] = draw(st.binary(min_size=1, max_size=16))
        else:
            del data[pos:pos + draw(st.integers(1, 64))]
    return bytes(data)


def test_bag_fuzz_inputs_are_real_bags(real_bags, tmp_path):
    """The undamaged inputs read back whole (so the damage below starts from real files)."""
    for i, data in enumerate(real_bags):
        p = tmp_path / f"{i}.mcap"
        p.write_bytes(data)
        assert _read_all(p) > 0 and len(read_tracking_run(p)) == 2


@fuzz(150)
@given(data=st.data())
def test_damaged_bags_read_or_raise_bag_error(real_bags, tmp_path_factory, data):
    path = tmp_path_factory.mktemp("bag") / "d.mcap"
    path.write_bytes(data.draw(damaged(real_bags)))
    _read_all(path)


@fuzz(100)
@given(st.one_of(st.binary(max_size=300), st.binary(max_size=300).map(lambda b: MAGIC + b),
                 st.binary(max_size=300).map(lambda b: MAGIC + b + MAGIC)))
def test_random_bytes_are_not_a_bag(tmp_path_factory, raw):
    path = tmp_path_factory.mktemp("bag") / "r.mcap"
    path.write_bytes(raw)
    assert _read_all(path) in (None, 0)


@pytest.fixture(scope="module")
def real_bag_dir(real_bags, tmp_path_factory):
    """A bag directory as ``ros2 bag record`` makes it: (metadata.yaml dict, .mcap bytes)."""
    from uav_rl_ros.bag import writer as bag_writer

    d = tmp_path_factory.mktemp("bagdir") / "run"
    src = tmp_path_factory.mktemp("src") / "a.mcap"
    src.write_bytes(real_bags[0])
    with open_bag(src) as b, bag_writer.BagWriter(d, bag_dir=True) as w:
        for name, info in b.topics.items():
            w.add_topic(name, info.type, "reliable")
        for topic, log_time, data in b.messages():
            w.write(topic, data, log_time, log_time)
    meta = yaml.safe_load((d / "metadata.yaml").read_text())
    (name,) = meta["rosbag2_bagfile_information"]["relative_file_paths"]
    return meta, name, (d / name).read_bytes()


@fuzz(80)
@given(data=st.data())
def test_bag_directory_with_damaged_metadata(real_bag_dir, tmp_path_factory, data):
    meta, name, mcap = real_bag_dir
    kind = data.draw(st.sampled_from(["mutated", "mutated", "mutated", "text", "random"]))
    if kind == "text":
        text = data.draw(st.text(max_size=200))
    elif kind == "random":
        text = _yaml_or_json({"rosbag2_bagfile_information": data.draw(JSONISH)}, False)
    else:
        doc = json.loads(json.dumps(meta))
        for _ in range(data.draw(st.integers(1, 3))):
            doc = _set_path(doc, data.draw(st.lists(st.integers(0, 50), min_size=1, max_size=4)),
                            data.draw(JSONISH))
        text = _yaml_or_json(doc, False)
    d = tmp_path_factory.mktemp("bagdir")
    (d / "metadata.yaml").write_text(text, errors="surrogatepass")
    (d / name).write_bytes(mcap)
    _read_all(d)


@pytest.mark.parametrize("info", ["", "[1]", "{storage_identifier: mcap, relative_file_paths: 5}",
                                  "{storage_identifier: mcap, relative_file_paths: [5]}",
                                  "{storage_identifier: mcap, relative_file_paths: []}"])
def test_fixed_bug_bag_metadata_shapes(tmp_path, info):
    (tmp_path / "metadata.yaml").write_text(f"rosbag2_bagfile_information: {info}\n")
    with pytest.raises(BagError):
        open_bag(tmp_path)


@pytest.mark.parametrize("entry", ["[true]", "[{topic_metadata: true}]", "[[1]]",
                                   "[{topic_metadata: {name: [1]}}]", "7"])
def test_fixed_bug_bag_metadata_topics(real_bag_dir, tmp_path, entry):
    meta, name, mcap = real_bag_dir
    info = dict(meta["rosbag2_bagfile_information"])
    info["topics_with_message_count"] = yaml.safe_load(entry)
    (tmp_path / "metadata.yaml").write_text(yaml.safe_dump({"rosbag2_bagfile_information": info}))
    (tmp_path / name).write_bytes(mcap)
    # metadata.yaml only adds type hashes to what the MCAP file itself says, so malformed
    # topic entries are skipped: the bag opens with the topics of its .mcap file.
    with open_bag(tmp_path) as b:
        assert b.topics and all(isinstance(t.type_hash, str) for t in b.topics.values())


# --- checkpoints -------------------------------------------------------------------------

@pytest.fixture(scope="module")
def real_ckpts(tmp_path_factory):
    """Bytes of a policy-only and of a full (resumable) checkpoint."""
    from uav_rl_ros.learner.checkpoint import save_checkpoint
    from uav_rl_ros.learner.config import TrainConfig
    from uav_rl_ros.learner.dpg import DPGAgent
    from uav_rl_ros.features import state_dim

    d = tmp_path_factory.mktemp("ckpt")
    policy = make_checkpoint(d / "policy.safetensors", hidden=(16, 16)).read_bytes()
    cfg = TrainConfig(hidden=[16, 16])
    save_checkpoint(d / "full.safetensors", DPGAgent(cfg, state_dim(cfg.state, cfg.window, 15)),
                    {"episodes": 1, "updates": 2}, full=True)
    return Blobs([policy, (d / "full.safetensors").read_bytes()])


def _load_ckpt(path):
    """Both loaders on ``path``: results or CheckpointError only; the factory PolicyError."""
    from uav_rl_ros.nodes.policy_core import PolicyError, PolicyFactory

    for fn in (read_checkpoint, load_agent, lambda p: PolicyFactory("dpg", str(p))):
        try:
            fn(path)
        except (CheckpointError, PolicyError) as exc:
            assert "\n" not in str(exc)
        except Exception as exc:  # noqa: BLE001 -- anything else is the finding
            if not _known("checkpoint", exc):
                raise


SAFE_INTS = st.integers(-3, 64)   # small sizes, so a fuzzed checkpoint stays cheap to build
SAFE_JSON = st.recursive(st.one_of(st.none(), st.booleans(), SAFE_INTS, ANY_FLOAT,
                                   st.text(max_size=8)),
                         lambda inner: st.lists(inner, max_size=3), max_leaves=6)


@st.composite
def damaged_headers(draw, ckpts):
    """A real checkpoint whose safetensors header (metadata, tensor table) is edited."""
    data = ckpts[draw(st.integers(0, len(ckpts) - 1))]
    n = int.from_bytes(data[:8], "little")
    header = json.loads(data[8:8 + n])
    body = data[8 + n:]
    meta = header["__metadata__"]
    target = draw(st.sampled_from(["config", "config", "state_dim", "progress", "format",
                                   "format_version", "kind", "tensor", "drop"]))
    if target == "config":
        cfg = json.loads(meta["config"])
        key = draw(st.sampled_from(sorted(cfg)))
        cfg[key] = draw(SAFE_JSON)
        meta["config"] = json.dumps(cfg)
    elif target == "state_dim":
        meta["state_dim"] = draw(st.one_of(SAFE_INTS.map(str), st.text(max_size=6)))
    elif target == "tensor":
        name = draw(st.sampled_from(sorted(k for k in header if k != "__metadata__")))
        field = draw(st.sampled_from(["dtype", "shape", "data_offsets"]))
        header[name][field] = draw(st.one_of(
            st.sampled_from(["F16", "F64", "I64", "BOOL", "U8", "junk"]),
            st.lists(st.integers(-2, 10**6), max_size=3)))
    elif target == "drop":
        meta.pop(draw(st.sampled_from(sorted(meta))))
    else:
        meta[target] = draw(st.text(max_size=20))
    raw = json.dumps(header).encode()
    return len(raw).to_bytes(8, "little") + raw + body


@fuzz(120)
@given(data=st.data())
def test_damaged_checkpoints_load_or_raise_checkpoint_error(real_ckpts, tmp_path_factory, data):
    blob = data.draw(st.one_of(damaged_headers(real_ckpts), damaged(real_ckpts)))
    path = tmp_path_factory.mktemp("ck") / "c.safetensors"
    path.write_bytes(blob)
    _load_ckpt(path)


@fuzz(80)
@given(st.one_of(st.binary(max_size=200),
                 st.tuples(st.integers(0, 2**64 - 1), st.binary(max_size=200)).map(
                     lambda t: t[0].to_bytes(8, "little") + t[1]),
                 JSONISH.map(lambda d: (lambda raw: len(raw).to_bytes(8, "little") + raw)(
                     _yaml_or_json(d, True).encode()))))
def test_random_bytes_are_not_a_checkpoint(tmp_path_factory, raw):
    path = tmp_path_factory.mktemp("ck") / "r.safetensors"
    path.write_bytes(raw)
    with pytest.raises(CheckpointError):
        load_agent(path)
    _load_ckpt(path)


_HOSTILE = r"""
import json, resource, sys
resource.setrlimit(resource.RLIMIT_AS, (6 * 2**30, 6 * 2**30))   # never the whole machine
from safetensors.torch import load, save
from uav_rl_ros.learner.agent import load_agent
from uav_rl_ros.learner.checkpoint import CheckpointError
src, dst = sys.argv[1:]
data = open(src, 'rb').read()
n = int.from_bytes(data[:8], 'little')
meta = json.loads(data[8:8 + n])['__metadata__']
cfg = json.loads(meta['config'])
cfg['hidden'] = [100000, 100000]      # tensors stay small: only the metadata lies
meta['config'] = json.dumps(cfg)
open(dst, 'wb').write(save(load(data), metadata=meta))
try:
    load_agent(dst)
except CheckpointError as exc:
    print('CheckpointError', exc)
except BaseException as exc:
    print('CRASH', type(exc).__name__, str(exc).splitlines()[0][:160])
"""


def test_fixed_bug_checkpoint_metadata_sizes_are_checked_before_allocating(real_ckpts, tmp_path):
    """(Run in a child process under a 6 GB address-space limit: it must never take the
    machine's memory.)"""
    src = tmp_path / "real.safetensors"
    src.write_bytes(real_ckpts[0])
    r = subprocess.run([sys.executable, "-c", _HOSTILE, str(src), str(tmp_path / "h.safetensors")],
                       capture_output=True, text=True, timeout=120,
                       env={**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])})
    print(r.stdout, r.stderr[-500:])
    assert r.stdout.startswith("CheckpointError"), r.stdout


def test_fixed_bug_negative_state_dim(real_ckpts, tmp_path):
    from safetensors.torch import load, save

    data = real_ckpts[0]
    n = int.from_bytes(data[:8], "little")
    meta = json.loads(data[8:8 + n])["__metadata__"]
    meta["state_dim"] = "-1"
    path = tmp_path / "neg.safetensors"
    path.write_bytes(save(load(data), metadata=meta))
    with pytest.raises(CheckpointError):
        load_agent(path)
