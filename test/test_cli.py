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

"""The `uav-rl` command line, run for real in subprocesses (and in-process for the registry)."""
from __future__ import annotations

import argparse
import io
import json
import os
import sys

import numpy as np
import pytest
import yaml

from uav_rl_ros import channel, cli
from uav_rl_ros.commands.common import positive_int
from uav_rl_ros.evaluate import eval_users
from uav_rl_ros.progress import Progress, progress_enabled
from uav_rl_ros.scenarios import config_dir, load_scenario

from conftest import uav_rl_executable


def _one_line_error(proc, *needles):
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    for n in needles:
        assert n in lines[0], lines[0]
    assert proc.stdout == ""


# ---------------------------------------------------------------------------- entry points and help

def test_console_script_and_module_both_run(run_cli):
    if uav_rl_executable() is None:
        pytest.skip("uav-rl console script not installed (pip install -e .)")
    a = run_cli("--help")
    b = run_cli("--help", module=True)
    assert a.returncode == 0 and b.returncode == 0
    assert a.stdout == b.stdout
    for name in ("optimal", "eval"):
        assert name in a.stdout


@pytest.mark.parametrize("name", sorted(cli.SUBCOMMANDS))
def test_every_subcommand_help_says_what_and_shows_an_example(name, capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main([name, "--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    sub = cli.SUBCOMMANDS[name]
    assert sub.description.splitlines()[0] in out
    assert "example:" in out and f"uav-rl {name}" in out.split("example:")[1]


def test_no_command_and_unknown_command(run_cli):
    _one_line_error(run_cli(), "COMMAND")
    _one_line_error(run_cli("fly"), "'fly'")


# ---------------------------------------------------------------------------- optimal

def test_optimal_json_is_one_feasible_trajectory(run_cli):
    proc = run_cli("optimal", "--scenario", "heterogeneous", "--seed", "3", "--json")
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    scn = load_scenario("heterogeneous")
    q = np.array(out["trajectory"])
    assert q.shape == (scn.horizon + 1, 2)
    np.testing.assert_array_equal(q[0], scn.start)
    assert np.all(np.linalg.norm(np.diff(q, axis=0), axis=1) <= scn.max_step * (1 + 1e-9))
    # J is the sim's return of that trajectory for the users of seed 3.
    users = eval_users(scn, 1, 3)
    np.testing.assert_allclose(out["users"]["positions"], users.tracks[0, 0])
    j = channel.sum_rate(q[1:], users.tracks[0, 1:], users.powers[0], scn.channel).sum()
    assert out["objective"] == pytest.approx(j, rel=1e-9)
    assert out["hover_point"] == q[-1].tolist()
    assert out["iterations"] >= 1 and out["status"].startswith("optimal") and out["solve_time_s"] > 0
    assert out["history"][-1] == pytest.approx(out["objective"])
    # The optimum sits among the users, not at the start.
    assert np.linalg.norm(q[-1] - users.tracks[0, 0].mean(0)) < 5


@pytest.mark.parametrize("chan", [
    {"shadowing": {"model": "correlated", "std_db": 8, "decorrelation_m": 20}},
    {"los": {"model": "realised", "environment": "high_rise"}}])
def test_optimal_prints_the_trajectory_that_earns_its_j(run_cli, tmp_path, chan):
    # Off the paper's channel the yardstick may be the true map's best hover point: the
    # trajectory printed must be the one whose return on the episode's channel is J.
    data = yaml.safe_load((config_dir() / "scenario_heterogeneous.yaml").read_text())
    data["channel"] = {**data["channel"], **chan}
    data["channel"].pop("shadowing_std_db", None)
    f = tmp_path / "s.yaml"
    f.write_text(yaml.safe_dump(data))
    proc = run_cli("optimal", "--scenario", str(f), "--seed", "1", "--json")
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    scn = load_scenario(str(f))
    users = eval_users(scn, 1, 1)
    draw = users.channel.select(slice(0, 1)) if users.channel is not None else None
    q = np.array(out["trajectory"])
    j = channel.large_scale_return(q, users.tracks[0], users.powers[0], scn.channel, draw)
    assert out["objective"] == pytest.approx(float(j), rel=1e-9)
    assert out["hover_point"] == q[-1].tolist()
    assert out["trajectory_source"] in ("sca", "best_hover")
    # Found by a researcher: where the hover point won, the SCA's iterations, status and time
    # were printed as if they were the printed trajectory's.
    text = run_cli("optimal", "--scenario", str(f), "--seed", "1").stdout
    if out["trajectory_source"] == "best_hover":
        assert "beaten SCA  the path-loss SCA's:" in text and "\n  iterations" not in text
    else:
        assert "\n  iterations" in text and "beaten SCA" not in text


def test_optimal_human_output(run_cli):
    proc = run_cli("optimal", "--scenario", "two-stage", "--seed", "1")
    assert proc.returncode == 0, proc.stderr
    j = json.loads(run_cli("optimal", "--scenario", "two-stage", "--seed", "1", "--json").stdout)
    for word in ("J", "iterations", "status", "solve time", "hover point"):
        assert word in proc.stdout
    assert f"{j['objective']:.6g}" in proc.stdout
    assert f"({j['hover_point'][0]:.2f}, {j['hover_point'][1]:.2f})" in proc.stdout


# ---------------------------------------------------------------------------- eval

def test_eval_json_summary(run_cli):
    proc = run_cli("eval", "--policy", "oracle", "--scenario", "homogeneous", "--episodes", "4", "--seed", "2",
                   "--json")
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.count("\n") == 1
    out = json.loads(proc.stdout)
    for key in ("scenario", "policy", "episodes", "seed", "mean_return", "mean_ratio", "median_ratio",
                "p05_ratio", "per_episode"):
        assert key in out
    assert (out["scenario"], out["policy"], out["episodes"], out["seed"]) == ("homogeneous", "oracle", 4, 2)
    eps = out["per_episode"]
    assert len(eps) == 4
    r = np.array([e["ratio"] for e in eps])
    np.testing.assert_allclose(r, [e["return"] / e["optimal_return"] for e in eps])
    assert out["mean_ratio"] == pytest.approx(r.mean()) and out["p05_ratio"] == pytest.approx(np.percentile(r, 5))
    assert np.all(r <= 1 + 1e-9) and np.all(r > 0.9)


def test_eval_human_table(run_cli):
    proc = run_cli("eval", "--policy", "hover", "--scenario", "spread", "--episodes", "3", "--seed", "0")
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == ""          # no progress bar on a pipe
    j = json.loads(run_cli("eval", "--policy", "hover", "--scenario", "spread", "--episodes", "3", "--seed", "0",
                           "--json").stdout)
    rows = [line.split() for line in proc.stdout.splitlines() if line.split() and line.split()[0].isdigit()]
    assert [int(r[0]) for r in rows] == [0, 1, 2]
    for row, ep in zip(rows, j["per_episode"]):
        assert float(row[1]) == pytest.approx(ep["return"], abs=1e-5)
        assert float(row[3]) == pytest.approx(ep["ratio"], abs=1e-4)
    assert f"mean {j['mean_ratio']:.4f}" in proc.stdout and f"p05 {j['p05_ratio']:.4f}" in proc.stdout
    assert proc.stdout.startswith("policy hover on scenario spread: 3 episodes, seed 0")


def test_eval_of_a_checkpoint_file_names_the_file(run_cli):
    ckpt = "uav_rl_ros/policies/two-stage.safetensors"
    proc = run_cli("eval", "--policy", f"dpg:{ckpt}", "--scenario", "spread", "--episodes", "1")
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith(f"policy dpg:{ckpt} on scenario spread"), proc.stdout


def test_same_seed_same_users_for_every_policy_through_the_cli(run_cli):
    opt = {}
    for p in ("hover", "random", "oracle", "es", "optimal"):
        proc = run_cli("eval", "--policy", p, "--scenario", "two-stage", "--episodes", "3", "--seed", "9", "--json")
        assert proc.returncode == 0, proc.stderr
        opt[p] = [e["optimal_return"] for e in json.loads(proc.stdout)["per_episode"]]
    assert all(v == opt["hover"] for v in opt.values())
    other = json.loads(run_cli("eval", "--policy", "hover", "--scenario", "two-stage", "--episodes", "3",
                               "--seed", "10", "--json").stdout)
    assert [e["optimal_return"] for e in other["per_episode"]] != opt["hover"]


def test_eval_of_several_policies_flies_each_on_the_same_episodes(run_cli):
    # A second --policy was dropped in silence (argparse kept the last): no paired figures.
    args = ("--scenario", "two-stage", "--episodes", "3", "--seed", "9", "--json")
    alone = {p: json.loads(run_cli("eval", "--policy", p, *args).stdout) for p in ("es", "hover")}
    proc = run_cli("eval", "--policy", "es", "--policy", "hover", *args)
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    assert [s["policy"] for s in out["policies"]] == ["es", "hover"]
    for s in out["policies"]:
        assert s == alone[s["policy"]]
    d = (np.array([e["ratio"] for e in alone["hover"]["per_episode"]])
         - [e["ratio"] for e in alone["es"]["per_episode"]])
    (pair,) = out["paired"]
    assert (pair["policy"], pair["vs"]) == ("hover", "es")
    assert pair["mean_diff"] == pytest.approx(d.mean()) and pair["mean_diff"] < 0
    assert pair["se"] == pytest.approx(d.std(ddof=1) / np.sqrt(3))
    table = run_cli("eval", "--policy", "es", "--policy", "hover", *args[:-1]).stdout
    assert table.startswith("policies es, hover on scenario two-stage: 3 episodes")
    assert f"hover - es: {pair['mean_diff']:+.4f} (s.e. {pair['se']:.4f}" in table
    _one_line_error(run_cli("eval", "--policy", "es", "--policy", "es", *args), "es given twice")


def test_eval_optimal_policy_has_ratio_one(run_cli):
    out = json.loads(run_cli("eval", "--policy", "optimal", "--scenario", "anywhere", "--episodes", "3",
                             "--json").stdout)
    assert out["min_ratio"] == pytest.approx(1.0, rel=1e-9) and out["mean_ratio"] == pytest.approx(1.0, rel=1e-9)


@pytest.mark.parametrize("episodes", [10, 50])
def test_es_mean_ratio_heterogeneous(run_cli, episodes):
    proc = run_cli("eval", "--policy", "es", "--scenario", "heterogeneous", "--episodes", str(episodes),
                   "--seed", "1", "--json")
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    assert out["episodes"] == episodes and len(out["per_episode"]) == episodes
    assert out["mean_ratio"] >= 0.85


@pytest.mark.parametrize("fmt", ["json", "yaml"])
def test_user_scenario_files_with_explicit_users(run_cli, explicit_files, explicit_users, fmt):
    proc = run_cli("optimal", "--scenario", explicit_files[fmt], "--json")
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    q = np.array(out["trajectory"])
    assert q.shape == (explicit_users["horizon"] + 1, 2)
    np.testing.assert_array_equal(q[0], explicit_users["start"])
    assert np.all(np.linalg.norm(np.diff(q, axis=0), axis=1) <= explicit_users["max_step"] * (1 + 1e-9))
    assert out["users"]["positions"] == explicit_users["users"]["positions"]
    assert out["users"]["powers"] == explicit_users["users"]["powers"]
    ev = run_cli("eval", "--policy", "es", "--scenario", explicit_files[fmt], "--episodes", "2", "--json")
    assert ev.returncode == 0, ev.stderr
    e = json.loads(ev.stdout)
    assert e["scenario"] == "explicit"
    # Explicit users are the same in every episode, so every episode has the same optimum.
    assert {round(x["optimal_return"], 12) for x in e["per_episode"]} == {round(out["objective"], 12)}


# ---------------------------------------------------------------------------- bad input

BAD_FILES = {
    "negative_V.yaml": ("max_step: -2\n", "max_step", "-2"),
    "k0.yaml": ("users: {count: 0}\n", "users.count", "0"),
    "l0.yaml": ("window: 0\n", "window", "0"),
    "nan.yaml": ("users: {positions: [[1, .nan], [2, 3]]}\n", "users.positions[0][1]", "nan"),
    "nan.json": ('{"users": {"positions": [[1, NaN]]}}', "users.positions[0][1]", "nan"),
    "unknown.yaml": ("speed_of_light: 3e8\n", "speed_of_light", "unknown key"),
    "malformed.yaml": ("users: {count: 3\nhorizon: 5\n", "cannot be parsed", "line"),
    "malformed.json": ('{"horizon": 5,,}', "cannot be parsed", "malformed.json"),
    # a walkthrough's: accepted, then cvxpy called the SCA's surrogate problem unbounded
    "tiny_V.yaml": ("max_step: 1.0e-6\n", "max_step", "1e-06 m is below"),
    "tiny_V_wide_area.yaml": ("area: [[0, 5.0e+6], [0, 10]]\nstart: [5, 5]\n"
                              "users: {region: [[0, 10], [0, 10]]}\n", "max_step", "(5e+06 m)"),
}


@pytest.mark.parametrize("fname", sorted(BAD_FILES))
@pytest.mark.parametrize("cmd", ["eval", "optimal"])
def test_bad_scenario_files(run_cli, tmp_path, fname, cmd):
    text, field, value = BAD_FILES[fname]
    path = tmp_path / fname
    path.write_text(text)
    extra = ["--policy", "hover", "--episodes", "2"] if cmd == "eval" else []
    _one_line_error(run_cli(cmd, "--scenario", path, *extra), field, value, "--scenario")


def test_missing_scenario_file(run_cli, tmp_path):
    missing = tmp_path / "nope.yaml"
    _one_line_error(run_cli("optimal", "--scenario", missing), str(missing))


@pytest.mark.parametrize("arg, needle", [("", "empty; give"), ("/dev/null", "is empty")])
def test_an_empty_scenario_argument_or_file_says_so(run_cli, arg, needle):
    # A walkthrough's: '' was called a directory and /dev/null "no such file"
    if arg and not os.path.exists(arg):
        pytest.skip(f"no {arg} here")
    _one_line_error(run_cli("optimal", "--scenario", arg), needle)


def test_a_scenario_from_a_pipe_is_read(run_cli, tmp_path):
    """`--scenario <(...)` names a pipe, not a regular file: it is read like one."""
    if not hasattr(os, "mkfifo"):
        pytest.skip("no named pipes here")
    fifo = tmp_path / "scenario.fifo"
    os.mkfifo(fifo)
    import threading

    def feed():
        with open(fifo, "w") as f:
            f.write("horizon: 5\nusers: {count: 2}\n")
    t = threading.Thread(target=feed)
    t.start()
    proc = run_cli("optimal", "--scenario", fifo)
    t.join(timeout=30)
    assert proc.returncode == 0, proc.stderr


@pytest.mark.parametrize("episodes", ["0", "-4", "2.5", "ten", ""])
def test_bad_episodes(run_cli, episodes):
    proc = run_cli("eval", "--policy", "hover", "--scenario", "heterogeneous", "--episodes", episodes)
    _one_line_error(proc, "--episodes", repr(episodes))


def test_bad_seed(run_cli):
    _one_line_error(run_cli("optimal", "--scenario", "spread", "--seed", "-1"), "--seed", "'-1'")


@pytest.mark.parametrize("policy", ["teleport", "es:fast", "DPG", "dpg:"])
def test_unknown_policy(run_cli, policy):
    _one_line_error(run_cli("eval", "--policy", policy, "--scenario", "heterogeneous", "--episodes", "1"),
                    "--policy", repr(policy))


def test_missing_checkpoint_file(run_cli, tmp_path):
    missing = tmp_path / "absent.safetensors"
    _one_line_error(run_cli("eval", "--policy", f"dpg:{missing}", "--scenario", "heterogeneous", "--episodes", "1"),
                    "checkpoint", str(missing))


def test_shipped_policy_by_name(run_cli, tmp_path, monkeypatch):
    from uav_rl_ros.learner.agent import resolve_checkpoint, shipped_policy_names

    names = shipped_policy_names()
    assert {"default", "two-stage"} <= set(names)
    args = ("eval", "--scenario", "two-stage", "--episodes", "2", "--seed", "5", "--json")
    by_name = json.loads(run_cli(*args, "--policy", "dpg:two-stage").stdout)
    generic = json.loads(run_cli(*args, "--policy", "dpg").stdout)
    assert by_name["mean_ratio"] != generic["mean_ratio"]
    _one_line_error(run_cli(*args, "--policy", "dpg:no-such-policy"), "'no-such-policy'", "two-stage")
    # A file of that name in the working directory wins over the shipped policy.
    monkeypatch.chdir(tmp_path)
    (tmp_path / "two-stage").write_bytes(b"x")
    assert resolve_checkpoint("two-stage") == "two-stage"


def test_unreadable_checkpoint_file(run_cli, tmp_path):
    junk = tmp_path / "junk.safetensors"
    junk.write_bytes(b"this is not a checkpoint")
    proc = run_cli("eval", "--policy", f"dpg:{junk}", "--scenario", "heterogeneous", "--episodes", "1")
    _one_line_error(proc, str(junk))


def test_dpg_unavailable_is_one_line(monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "uav_rl_ros.learner.agent", None)   # import now raises ImportError
    rc = cli.main(["eval", "--policy", "dpg", "--scenario", "heterogeneous", "--episodes", "1"])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and "dpg policy unavailable:" in err


# ---------------------------------------------------------------------------- registry and progress

def test_a_subcommand_added_to_the_table_runs(monkeypatch, capsys):
    seen = {}

    def add(p: argparse.ArgumentParser):
        p.add_argument("--n", type=positive_int, required=True)

    def run(args):
        seen["n"] = args.n
        if args.n == 13:
            raise cli.CliError("unlucky --n 13")
        return 0

    monkeypatch.setitem(cli.SUBCOMMANDS, "count", cli.Subcommand(
        "count", "count things", "Count things.", "uav-rl count --n 3", add, run))
    assert cli.main(["count", "--n", "3"]) == 0 and seen["n"] == 3
    assert cli.main(["count", "--n", "13"]) == 2
    assert capsys.readouterr().err.strip() == "uav-rl count: error: unlucky --n 13"
    with pytest.raises(SystemExit) as exc:
        cli.main(["count", "--n", "0"])
    assert exc.value.code == 2


def test_progress_is_quiet_off_a_terminal_and_draws_on_one(monkeypatch):
    monkeypatch.delenv("UAV_RL_PROGRESS", raising=False)
    buf = io.StringIO()
    assert not progress_enabled(buf)
    with Progress(5, "solves", stream=buf) as p:
        for _ in range(5):
            p(1)
    assert p.count == 5 and buf.getvalue() == ""
    buf = io.StringIO()
    with Progress(5, "solves", enabled=True, stream=buf) as p:
        p(3)
    assert "solves" in buf.getvalue() and "/5" in buf.getvalue()
    monkeypatch.setenv("UAV_RL_PROGRESS", "1")
    assert progress_enabled(io.StringIO())


def test_optimal_on_a_map_too_far_to_reach_says_so(run_cli, tmp_path):
    # Users 21 km away: J is tiny but not 0.000000, and the UAV never reaches a hover point.
    f = tmp_path / "far.yaml"
    f.write_text("name: far\narea: [[0, 20000], [0, 20000]]\nstart: [10, 10]\nhorizon: 20\n"
                 "users: {count: 3, region: [[15000, 15100], [15000, 15100]], powers: 1.0}\n")
    proc = run_cli("optimal", "--scenario", str(f), "--seed", "1")
    assert proc.returncode == 0, proc.stderr
    j = json.loads(run_cli("optimal", "--scenario", str(f), "--seed", "1", "--json").stdout)
    assert 0 < j["objective"] < 1e-3 and f"{j['objective']:.6g}" in proc.stdout
    assert "0.000000" not in proc.stdout
    assert "reached at slot" not in proc.stdout and "still flying at slot 20" in proc.stdout


def test_the_demo_table_keeps_its_columns_for_a_long_scenario_path():
    # A walkthrough's: '/tmp/wr/offset.yaml dpg   0.1564' ran its columns together.
    from uav_rl_ros.demo import results_table

    pols = {"dpg": {"return": 0.1564, "ratio": 0.99}, "es": {"return": 0.15, "ratio": 0.95}}
    rows = results_table([{"scenario": "heterogeneous", "policies": pols},
                          {"scenario": "/tmp/a/very/long/path/offset.yaml", "policies": pols}])
    lines = rows.splitlines()
    starts = {line.index(" dpg ") for line in lines if " dpg " in line}
    assert len(lines) == 5 and len(starts) == 1           # the policy column lines up
    assert len({len(line) for line in lines}) == 1
    # A newcomer's: two-stage's row said dpg for the policy flown, dpg:two-stage.
    rows = results_table([{"scenario": "two-stage", "policies": pols, "flown": "dpg:two-stage"}])
    assert rows.splitlines()[1].split()[:2] == ["two-stage", "dpg:two-stage"]
