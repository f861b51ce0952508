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

"""Bad input to the command line and the nodes: one line naming the bad value, exit 2.

Every case runs the real program in a subprocess, on real files (an MCAP run written by
the package's own bag writer, a real checkpoint-shaped file, real directories).
"""
import os
import subprocess
import sys
from dataclasses import replace

import pytest

from uav_rl_ros.baselines import make_baseline
from uav_rl_ros.learner.logs import simulate_to_bag
from uav_rl_ros.scenarios import config_dir, load_scenario


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """A tracking run, the same run with its channels marked json, a file, a directory."""
    root = tmp_path_factory.mktemp("bad_input")
    scn = replace(load_scenario("heterogeneous"), horizon=10, num_users=3)
    run = root / "run.mcap"
    simulate_to_bag(run, scn, 1, make_baseline("es", scn), seed=1)
    json_run = root / "json.mcap"
    _reencode(run, json_run, "json")
    (root / "a_file").write_text("x")
    (root / "empty.yaml").write_text("\n")
    (root / "a_dir").mkdir()
    (root / "BROKEN.safetensors").write_bytes(b"\xff" * 64)
    base = (config_dir() / "train_paper.yaml").read_text()
    for name, line in (("SEEDNEG", "seed: -1"), ("SEEDFLOAT", "seed: 1.5"), ("SEEDSTR", "seed: abc"),
                       ("SEEDHUGE", "seed: 99999999999999999999999"),
                       ("THREADS", "torch_threads: 100000")):
        (root / f"{name}.yaml").write_text(base + "\n" + line + "\n")
    extra = {n: root / f"{n}.yaml" for n in ("SEEDNEG", "SEEDFLOAT", "SEEDSTR", "SEEDHUGE", "THREADS")}
    return {**extra, "RUN": run, "JSONRUN": json_run, "FILE": root / "a_file", "DIR": root / "a_dir",
            "BROKEN": root / "BROKEN.safetensors", "EMPTY": root / "empty.yaml", "CONFIG": config_dir() / "train_default.yaml"}


def _reencode(src, dst, encoding):
    """Copy an MCAP file, declaring every channel's message encoding as `encoding`."""
    from mcap.reader import make_reader
    from mcap.writer import Writer

    with open(src, "rb") as f, open(dst, "wb") as out:
        reader = make_reader(f)
        w = Writer(out)
        w.start(profile="ros2", library="test")
        sids, cids = {}, {}
        for schema, channel, msg in reader.iter_messages():
            if schema.id not in sids:
                sids[schema.id] = w.register_schema(schema.name, schema.encoding, schema.data)
            if channel.id not in cids:
                cids[channel.id] = w.register_channel(channel.topic, encoding, sids[schema.id],
                                                      channel.metadata)
            w.add_message(cids[channel.id], msg.log_time, b'{"data": 1.0}', msg.publish_time)
        w.finish()


CLI = [sys.executable, "-m", "uav_rl_ros.cli"]
POLICY_NODE = [sys.executable, "-m", "uav_rl_ros.nodes.policy_node", "--ros-args", "--log-level", "warn"]

# (id, argv with placeholders from `files`, what the one line must say)
CASES = [
    ("plot-unknown-format", CLI + ["replay", "RUN", "--no-optimal", "--plot", "x.txt"],
     ["uav-rl replay: error:", "'x.txt'", "'.txt'"]),
    ("plot-a-directory", CLI + ["replay", "RUN", "--no-optimal", "--plot", "DIR"],
     ["uav-rl replay: error:", "a_dir", "is a directory"]),
    ("figures-out-a-file", CLI + ["figures", "--out", "FILE"], ["uav-rl figures: error:", "a_file", "not a directory"]),
    ("demo-out-a-file", CLI + ["demo", "--out", "FILE"], ["uav-rl demo: error:", "a_file", "not a directory"]),
    ("train-out-a-file", CLI + ["train", "--config", "CONFIG", "--out", "FILE"],
     ["uav-rl train: error:", "a_file", "not a directory"]),
    ("train-config-a-directory", CLI + ["train", "--config", "DIR", "--out", "DIR"],
     ["uav-rl train: error:", "a_dir", "is a directory"]),
    ("eval-dpg-a-directory", CLI + ["eval", "--policy", "dpg:DIR", "--scenario", "homogeneous"],
     ["uav-rl eval: error:", "a_dir", "is a directory"]),
    ("demo-dpg-a-directory", CLI + ["demo", "--policy", "dpg:DIR"], ["uav-rl demo: error:", "a_dir", "is a directory"]),
    ("launch-params-a-directory", CLI + ["launch", "--params-dir", "DIR"],
     ["uav-rl launch: error:", "a_dir/sim_node.yaml", "is a directory"]),
    ("node-checkpoint-a-directory", POLICY_NODE + ["-p", "checkpoint:=DIR"], ["checkpoint", "a_dir", "is a directory"]),
    ("figures-negative-seed", CLI + ["figures", "--seed", "-1"], ["uav-rl figures: error:", "--seed", "'-1'"]),
    ("figures-not-a-learned-policy", CLI + ["figures", "--policy", "es"],
     ["uav-rl figures: error:", "'es'", "dpg:PATH"]),
    ("figures-out-below-a-file", CLI + ["figures", "--out", "FILE/sub", "--scenario", "heterogeneous"],
     ["uav-rl figures: error:", "a_file/sub", "is a file, not a folder"]),
    # found by a walkthrough: these made the folder only after the work, with a traceback
    ("demo-out-below-a-file", CLI + ["demo", "--out", "FILE/sub"],
     ["uav-rl demo: error:", "a_file/sub", "is a file, not a folder"]),
    ("train-out-below-a-file", CLI + ["train", "--config", "CONFIG", "--out", "FILE/sub"],
     ["uav-rl train: error:", "a_file/sub", "is a file, not a folder"]),
    ("plot-below-a-file", CLI + ["replay", "RUN", "--no-optimal", "--plot", "FILE/x.png"],
     ["uav-rl replay: error:", "a_file/x.png", "is a file, not a folder"]),
    ("train-empty-config", CLI + ["train", "--config", "EMPTY", "--out", "DIR"],
     ["uav-rl train: error:", "empty.yaml", "is empty"]),
    # checked before the figures are drawn: no folder is made (test below)
    ("figures-run-without-a-curve", CLI + ["figures", "--out", "DIR/figs", "--run", "DIR"],
     ["uav-rl figures: error:", "a_dir", "no curve.json"]),
    ("train-negative-seed", CLI + ["train", "--config", "CONFIG", "--out", "DIR", "--seed", "-1"],
     ["uav-rl train: error:", "--seed", "'-1'"]),
    ("demo-broken-checkpoint", CLI + ["demo", "--policy", "dpg:BROKEN", "--out", "DIR"],
     ["uav-rl demo: error:", "BROKEN.safetensors", "not a readable safetensors file"]),
    ("demo-negative-timeout", CLI + ["demo", "--timeout", "-1"], ["uav-rl demo: error:", "--timeout", "'-1'"]),
    ("unknown-flag-names-subcommand", CLI + ["replay", "RUN", "--bogus"],
     ["uav-rl replay: error:", "--bogus"]),
    ("json-channel", CLI + ["replay", "JSONRUN", "--no-optimal"],
     ["uav-rl replay: error:", "json.mcap", "/uav/", "'json'"]),
    # a walkthrough's: a config's seed was never checked (tracebacks from numpy and torch),
    # nor a huge --seed, nor torch_threads beyond any machine
    *[(f"train-config-{n.lower()}", CLI + ["train", "--config", n, "--out", "DIR/t"],
       ["uav-rl train: error:", "'seed'", "[0, 4294967295]"])
      for n in ("SEEDNEG", "SEEDFLOAT", "SEEDSTR", "SEEDHUGE")],
    ("train-huge-seed", CLI + ["train", "--config", "CONFIG", "--out", "DIR/t", "--seed",
                               "99999999999999999999999"],
     ["uav-rl train: error:", "--seed", "<= 4294967295"]),
    ("train-config-threads", CLI + ["train", "--config", "THREADS", "--out", "DIR/t"],
     ["uav-rl train: error:", "'torch_threads'", "<= 1024"]),
    # a walkthrough's, as root: permission bits let /proc pass, and the work then failed
    # with a traceback; a probe file says what can really be written
    *([("train-out-in-proc", CLI + ["train", "--config", "CONFIG", "--out", "/proc/self"],
        ["uav-rl train: error:", "'/proc/self'", "cannot write"]),
       ("demo-out-in-proc", CLI + ["demo", "--out", "/proc/uav-rl-demo"],
        ["uav-rl demo: error:", "'/proc/uav-rl-demo'", "cannot write in '/proc'"]),
       ("plot-in-proc", CLI + ["replay", "RUN", "--no-optimal", "--plot", "/proc/x.png"],
        ["uav-rl replay: error:", "'/proc/x.png'", "cannot write"])]
      if os.path.isdir("/proc/self") else []),
]


@pytest.mark.parametrize("argv, needles", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_bad_input_is_one_line_and_exit_2(files, argv, needles, tmp_path):
    # launch's --params-dir names the folder holding sim_node.yaml: make that a directory
    (files["DIR"] / "sim_node.yaml").mkdir(exist_ok=True)
    argv = [_fill(a, files) for a in argv]
    r = subprocess.run(argv, capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert "Traceback" not in r.stderr, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    for needle in needles:
        assert needle in lines[0], lines[0]


@pytest.mark.parametrize("curve", [None, "{not json", '{"config": [], "curve": []}',
                                   '{"config": {}, "curve": [{"episodes": 1}]}',
                                   '{"config": {"val_select": "margin_es"}, "curve": [{"episodes": 1, '
                                   '"wall_s": 1, "val_mean_ratio": 0.5, "val_score": [1]}]}'])
def test_figures_checks_its_runs_before_drawing(files, tmp_path, curve):
    run = tmp_path / "run"
    run.mkdir()
    if curve is not None:
        (run / "curve.json").write_text(curve)
    r = subprocess.run(CLI + ["figures", "--out", str(tmp_path / "figs"), "--run", str(run)],
                       capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert r.returncode == 2 and not (tmp_path / "figs").exists(), r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr


def _fill(arg, files):
    for key in sorted(files, key=len, reverse=True):   # JSONRUN before RUN
        if arg == key or arg.startswith(key + "/") or arg.startswith("dpg:" + key) \
                or arg.startswith("checkpoint:=" + key):
            return arg.replace(key, str(files[key]), 1)
    return arg


def test_version():
    r = subprocess.run(CLI + ["--version"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    from importlib.metadata import version
    assert r.stdout.strip() == f"uav-rl {version('uav_rl_ros')}"
