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

"""The RSS map of `uav-rl figures`."""
from __future__ import annotations

import numpy as np
import pytest

from uav_rl_ros import channel
from uav_rl_ros.channel_map import rss_map_figure, total_power_map
from uav_rl_ros.evaluate import eval_users
from uav_rl_ros.scenarios import load_scenario


def test_rss_map_figure_is_written(tmp_path):
    path = rss_map_figure(tmp_path / "map.png", "heterogeneous", seed=2, step_m=5.0)
    assert path.is_file() and path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and path.stat().st_size > 10_000


def test_a_long_thin_area_is_drawn_as_two_stacked_panels_not_two_slivers(tmp_path):
    # A walkthrough's 1000 x 20 m corridor: two 50:1 slivers side by side on a 10.5 x 4.8 in
    # canvas. Stacked (and stretched beyond 8:1) the canvas is taller than it is wide / 2.
    from dataclasses import replace

    import matplotlib.image

    from uav_rl_ros.scenarios import load_scenario
    scn = replace(load_scenario("heterogeneous"), area=((0.0, 1000.0), (0.0, 20.0)),
                  start=(10.0, 10.0), region=((500.0, 600.0), (0.0, 20.0)))
    h, w = matplotlib.image.imread(rss_map_figure(tmp_path / "c.png", scn, 1, step_m=5.0)).shape[:2]
    assert h > 0.55 * w
    h, w = matplotlib.image.imread(rss_map_figure(tmp_path / "s.png", "heterogeneous", 1,
                                                  step_m=5.0)).shape[:2]
    assert h < 0.5 * w                     # a square area: side by side, as before


def test_total_power_map_of_the_paper_channel_is_the_path_loss():
    scn = load_scenario("heterogeneous")
    users = eval_users(scn, 1, 2)
    xs, ys, db = total_power_map(scn, users, step_m=10.0)
    q = np.array([xs[3], ys[5]])
    expect = channel.to_dbw(channel.mean_gain(q, users.tracks[0, 0], users.powers[0], scn.channel).sum())
    assert db.shape == (len(ys), len(xs)) and db[5, 3] == expect


def test_figures_of_your_own_scenario_draw_its_own_channel(tmp_path, monkeypatch):
    # `uav-rl figures --scenario FILE`: its trajectory, rate and RSS map -- the map of its own
    # channel (here 8 dB correlated shadowing, no LoS), not the figure's default one.
    import yaml
    from uav_rl_ros import channel_map, cli
    from uav_rl_ros.scenarios import config_dir
    data = yaml.safe_load((config_dir() / "scenario_heterogeneous.yaml").read_text())
    data.update(name="mine", horizon=20)
    data["channel"] = {"shadowing": {"model": "correlated", "std_db": 8, "decorrelation_m": 20}}
    f = tmp_path / "mine.yaml"
    f.write_text(yaml.safe_dump(data))
    seen = []
    real = channel_map.total_power_map
    monkeypatch.setattr(channel_map, "total_power_map",
                        lambda scn, users, **kw: seen.append(scn.channel) or real(scn, users, **kw))
    out = tmp_path / "figs"
    assert cli.main(["figures", "--scenario", str(f), "--out", str(out)]) == 0
    assert sorted(p.name for p in out.iterdir()) == [
        "figures.json", "mine.png", "mine_rate.png", "mine_rss_map.png"]
    own = seen[-1]
    assert own.shadowing_std_db == 8.0 and own.los_model == "none"


def test_figures_of_two_files_that_share_a_name_keep_both(tmp_path):
    """Found by a researcher: a copy of a file with one field changed overwrote the first."""
    import json

    import yaml
    from uav_rl_ros import cli
    from uav_rl_ros.scenarios import config_dir
    data = yaml.safe_load((config_dir() / "scenario_heterogeneous.yaml").read_text())
    data.update(name="mine", horizon=5)
    (tmp_path / "mine.yaml").write_text(yaml.safe_dump(data))
    data.update(start=[90.0, 90.0])
    (tmp_path / "mine_v2.yaml").write_text(yaml.safe_dump(data))
    out = tmp_path / "figs"
    a, b = str(tmp_path / "mine.yaml"), str(tmp_path / "mine_v2.yaml")
    assert cli.main(["figures", "--scenario", a, "--scenario", b, "--scenario", b,
                     "--out", str(out)]) == 0
    names = sorted(p.name for p in out.iterdir())
    for stem in ("mine_mine", "mine_mine_v2", "mine_mine_v2_3"):
        assert {f"{stem}.png", f"{stem}_rate.png", f"{stem}_rss_map.png"} <= set(names), names
    summary = json.loads((out / "figures.json").read_text())
    assert list(summary) == [f"mine [{a}]", f"mine [{b}]", f"mine [{b}] (3)"]
    assert summary[f"mine [{a}]"] != summary[f"mine [{b}]"]


@pytest.mark.parametrize("fmt", ["svg", "pdf"])
def test_figures_for_a_paper_come_as_vector_files_with_es_filtered_drawn(tmp_path, fmt):
    import json

    import yaml
    from uav_rl_ros import cli
    from uav_rl_ros.scenarios import config_dir
    data = yaml.safe_load((config_dir() / "scenario_heterogeneous.yaml").read_text())
    data.update(name="mine", horizon=5)
    (tmp_path / "mine.yaml").write_text(yaml.safe_dump(data))
    out = tmp_path / "figs"
    assert cli.main(["figures", "--scenario", str(tmp_path / "mine.yaml"), "--format", fmt,
                     "--out", str(out)]) == 0
    assert sorted(p.name for p in out.iterdir()) == [
        "figures.json", f"mine.{fmt}", f"mine_rate.{fmt}", f"mine_rss_map.{fmt}"]
    head = (out / f"mine.{fmt}").read_bytes()[:400]
    assert (b"<svg" in head) if fmt == "svg" else head.startswith(b"%PDF")
    assert set(json.loads((out / "figures.json").read_text())["mine"]) == {
        "optimal", "dpg", "es", "es_filtered"}


def test_figures_draw_the_episodes_own_start_the_whole_flight_and_honest_labels(tmp_path,
                                                                                 monkeypatch):
    """Found by a new user: `start: uniform` was drawn at the scenario's fixed start, a flight
    from outside an unbounded area was cut off, users that keep moving were 'stage 1/2'."""
    from uav_rl_ros import plots
    from uav_rl_ros.figures import scenario_figures
    from uav_rl_ros.scenarios import scenario_from_dict

    drawn = []
    monkeypatch.setattr(plots, "_save", lambda fig, path, **kw: drawn.append(fig) or path)
    moving = scenario_from_dict({"name": "m", "start": "uniform", "horizon": 10,
                                 "users": {"count": 4},
                                 "mobility": {"model": "random_waypoint", "speed": 1.0}})
    scenario_figures(tmp_path, moving, "m", "m", 1, policies=("es",))
    ax = drawn[0].axes[0]
    start = eval_users(moving, 1, 1).starts[0]
    marker = [ln for ln in ax.lines if ln.get_label() == "start $q_0$"][0]
    np.testing.assert_allclose(np.ravel(marker.get_xydata()), start)
    labels = ax.get_legend_handles_labels()[1]
    assert "users at slot 0" in labels and not any("stage" in t for t in labels)
    outside = scenario_from_dict({"name": "o", "area": [[0, 50], [0, 50]], "start": [-50, -50],
                                  "bounds": False, "horizon": 10,
                                  "users": {"count": 3, "region": [[20, 40], [20, 40]]}})
    scenario_figures(tmp_path, outside, "o", "o", 1, policies=("es",))
    ax = drawn[-2].axes[0]
    assert ax.get_xlim()[0] < -50 and ax.get_ylim()[0] < -50 and ax.get_xlim()[1] >= 50


def test_figures_keep_every_run_of_one_config_apart(tmp_path, monkeypatch):
    """Two seeds of one config share its name: both curves are drawn, each named by its folder
    (the second used to overwrite the first, in the learning curve and the margin figure)."""
    import json
    from uav_rl_ros import cli, plots
    seen = {}
    monkeypatch.setattr(plots, "learning_curve_figure",
                        lambda path, curves: seen.update(curves=curves) or path)
    monkeypatch.setattr(plots, "margin_curve_figure",
                        lambda path, rows, label: seen.setdefault("margins", []).append(
                            (path.name, label)) or path)
    runs = []
    for seed, ratio in ((5, 0.97), (9, 0.98)):
        run = tmp_path / f"seed{seed}"
        run.mkdir()
        rows = [{"episodes": e, "wall_s": e, "val_mean_ratio": ratio, "val_score": 0.0}
                for e in (64, 128)]
        (run / "curve.json").write_text(json.dumps(
            {"config": {"name": "default", "val_select": "margin_es"}, "curve": rows}))
        runs += ["--run", str(run)]
    monkeypatch.setattr("uav_rl_ros.figures.FIGURES", [])
    monkeypatch.setattr("uav_rl_ros.channel_map.rss_map_figure", lambda *a, **k: None)
    assert cli.main(["figures", "--out", str(tmp_path / "figs")] + runs) == 0
    ratios = sorted(rows[0]["val_mean_ratio"] for rows in seen["curves"].values())
    assert ratios == [0.97, 0.98]
    assert all("seed5" in k or "seed9" in k for k in seen["curves"])
    assert len({name for name, _ in seen["margins"]}) == 2


def _margin_figure(scores):
    """The figure margin_curve_figure draws for validation scores `scores`, not saved."""
    from uav_rl_ros import plots
    seen = []
    real = plots._save
    try:
        plots._save = lambda fig, path, **kw: seen.append(fig) or path
        plots.margin_curve_figure("m.png", [{"episodes": e, "val_score": s}
                                            for e, s in enumerate(scores)], "default")
    finally:
        plots._save = real
    return seen[0]


def test_a_margin_figure_of_a_tie_is_drawn_as_a_tie():
    # Scores of 1e-13 (a run that ties its baseline) are not drawn on a 1e-13 axis.
    from uav_rl_ros import plots
    lo, hi = _margin_figure([-1e-13, 2e-13]).axes[0].get_ylim()
    assert hi - lo >= 2 * plots.MIN_MARGIN_SPAN * 0.99


def test_a_margin_figure_of_small_margins_has_no_multiplier_on_its_title():
    # Margins of ~1e-5 drew a '1e-5' multiplier above the axis, on top of the title.
    fig = _margin_figure([-3e-5, -1e-5, 2e-6, -4e-5])
    fig.canvas.draw()
    assert fig.axes[0].yaxis.get_offset_text().get_text() == ""


def test_a_long_area_gets_a_canvas_of_its_shape_with_the_legend_outside(tmp_path):
    """Found by a user: a 300 x 50 m area was a strip on a square canvas, under its legend."""
    import matplotlib.image as mpimg
    from uav_rl_ros.plots import trajectory_figure
    q = np.stack([np.linspace(5, 270, 101), np.linspace(1, 22, 101)], -1)
    users = np.tile(np.array([[260.0, 10.0], [280.0, 35.0]]), (101, 1, 1))
    shapes = {}
    for name, area, flip in (("wide", ((0, 300), (0, 50)), False),
                             ("tall", ((0, 50), (0, 300)), True),
                             ("square", ((0, 300), (0, 300)), False)):
        qq, uu = (q[:, ::-1], users[..., ::-1]) if flip else (q, users)
        path = trajectory_figure(tmp_path / f"{name}.png", name, {"dpg": qq}, uu, (0, 0), area)
        h, w = mpimg.imread(path).shape[:2]
        shapes[name] = w / h
    assert shapes["wide"] > 2.0 and shapes["tall"] < 0.9 and 0.9 < shapes["square"] < 1.2


def test_a_map_with_nothing_beyond_path_loss_is_one_panel(tmp_path):
    # A walkthrough's: the paper's channel drew the same "path loss only" panel twice.
    import matplotlib.image
    h1, w1 = matplotlib.image.imread(rss_map_figure(tmp_path / "one.png", "heterogeneous", 1,
                                                    channel_params={}, step_m=5.0)).shape[:2]
    h2, w2 = matplotlib.image.imread(rss_map_figure(tmp_path / "two.png", "heterogeneous", 1,
                                                    step_m=5.0)).shape[:2]
    assert w1 < 0.7 * w2 and h1 == h2
