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

"""The SCA optimiser of problem (1) against closed forms, grid searches and simple baselines.

Every test runs real cvxpy solves; nothing is mocked.
"""
import numpy as np
import pytest
from scipy.optimize import minimize

from uav_rl_ros import channel
from uav_rl_ros.optimal import OptimalSolveError, _surrogate, solve_optimal, sum_rate

H, V = 30.0, 2.0
START = np.array([10.0, 10.0])


def exact_j(traj, users, powers, beta=2.0, snr=1.0):
    """J = sum_{t=1}^T R_t written out independently of the module (loops, no broadcasting tricks)."""
    horizon = len(traj) - 1
    w = np.broadcast_to(users, (horizon + 1,) + np.shape(users)[-2:]) if np.ndim(users) == 2 else users
    total = 0.0
    for t in range(1, horizon + 1):
        for k in range(len(powers)):
            d2 = np.sum((traj[t] - w[t, k]) ** 2) + H * H
            total += np.log2(1.0 + powers[k] * snr / d2 ** (beta / 2.0))
    return total


def circle(centre, radius, n):
    """n users evenly on a circle."""
    a = 2 * np.pi * np.arange(n) / n
    return np.asarray(centre) + radius * np.c_[np.cos(a), np.sin(a)]


def assert_feasible(traj, start=START, max_step=V):
    np.testing.assert_array_equal(traj[0], start)
    moves = np.linalg.norm(np.diff(traj, axis=0), axis=1)
    assert moves.max() <= max_step, f"a move of {moves.max()!r} m exceeds V"


def pursue(targets, start=START, max_step=V):
    """Baseline: fly at V towards targets[t-1] each slot, hover once there."""
    traj = [np.asarray(start, float)]
    for g in targets:
        step = g - traj[-1]
        n = np.linalg.norm(step)
        traj.append(g.copy() if n <= max_step else traj[-1] + step * max_step / n)
    return np.array(traj)


def static_argmax(users, powers, beta=2.0, snr=1.0, lo=None, hi=None):
    """Maximiser of the static sum rate by successively finer grids (final spacing 1 mm)."""
    lo = users.min(axis=0) - 5.0 if lo is None else lo
    hi = users.max(axis=0) + 5.0 if hi is None else hi
    best = None
    for n, half in ((401, None), (101, 1.0), (101, 0.05)):
        if half is not None:
            lo, hi = best - half, best + half
        g = np.stack(np.meshgrid(np.linspace(lo[0], hi[0], n), np.linspace(lo[1], hi[1], n),
                                 indexing="ij"), axis=-1).reshape(-1, 2)
        best = g[np.argmax(sum_rate(g, users, powers, H, beta, snr))]
    return best


def test_sum_rate_matches_the_formula_and_the_simulator_channel():
    rng = np.random.default_rng(0)
    users = rng.uniform(0, 100, (7, 2))
    powers = rng.uniform(0.1, 3, 7)
    q = np.array([40.0, 60.0])
    by_hand = sum(np.log2(1 + powers[k] * 5.0 / (np.sum((q - users[k]) ** 2) + H * H) ** 1.5) for k in range(7))
    r = sum_rate(q, users, powers, H, 3.0, 5.0)
    assert isinstance(r, float)
    assert r == pytest.approx(by_hand, rel=1e-12)
    ch = channel.ChannelParams(altitude=H, path_loss_exponent=3.0, ref_gain_db=10 * np.log10(5.0))
    grid = rng.uniform(0, 100, (11, 2))
    np.testing.assert_allclose(sum_rate(grid, users, powers, H, 3.0, 5.0),
                               channel.sum_rate(grid, users, powers, ch), rtol=1e-10)
    # Per-slot users broadcast slot by slot.
    tracks = rng.uniform(0, 100, (11, 7, 2))
    per_slot = sum_rate(grid, tracks, powers, H, 3.0, 5.0)
    assert per_slot.shape == (11,)
    assert per_slot[4] == pytest.approx(sum_rate(grid[4], tracks[4], powers, H, 3.0, 5.0), rel=1e-12)


@pytest.mark.parametrize("beta,snr", [(2.0, 1.0), (3.0, 1e4), (2.5, 1e6)])
def test_single_user_closed_form(beta, snr):
    # With one user, each slot is best as close to it as the speed limit allows: fly straight at V, hover above.
    user = np.array([[90.0, 80.0]])
    horizon = 75
    dist = np.linalg.norm(user[0] - START)
    t = np.arange(horizon + 1)[:, None]
    closed = START + np.minimum(t * V, dist) * (user[0] - START) / dist
    res = solve_optimal(user, [1.0], START, horizon, V, H, beta, snr)
    assert res.status == "optimal"
    assert_feasible(res.trajectory)
    assert res.objective == pytest.approx(exact_j(closed, user, [1.0], beta, snr), rel=1e-6)
    assert res.objective == pytest.approx(exact_j(res.trajectory, user, [1.0], beta, snr), rel=1e-12)
    assert np.linalg.norm(res.trajectory[-1] - user[0]) < 0.03
    assert np.abs(res.trajectory - closed).max() < 0.05


@pytest.mark.parametrize("name,users,powers,beta,snr", [
    ("ring", circle((60.0, 50.0), 12.0, 6),
     np.ones(6), 2.0, 1.0),
    ("square, unequal powers", np.array([[40.0, 40.0], [80.0, 40.0], [80.0, 80.0], [40.0, 80.0]]),
     np.array([1.0, 2.0, 3.0, 4.0]), 3.0, 1e4),
    ("square, paper channel", np.array([[40.0, 40.0], [80.0, 40.0], [80.0, 80.0], [40.0, 80.0]]),
     np.array([1.0, 2.0, 3.0, 4.0]), 2.0, 1.0),
])
def test_hover_point_matches_a_fine_grid_search(name, users, powers, beta, snr):
    res = solve_optimal(users, powers, START, 100, V, H, beta, snr)
    best = static_argmax(users, powers, beta, snr)
    # Long enough to arrive and hover: the last slots sit on the static maximiser.
    assert np.linalg.norm(res.trajectory[-10:] - best, axis=1).max() < 0.5, name
    assert_feasible(res.trajectory)


def test_history_is_non_decreasing_and_ends_at_the_objective():
    rng = np.random.default_rng(1)
    several = 0
    for draw in range(6):
        users = rng.uniform(0, 120, (15, 2))     # spread out: several iterations
        powers = rng.uniform(0.5, 2.0, 15)
        res = solve_optimal(users, powers, START, 75, V, H, (2.0, 3.0)[draw % 2], (1.0, 1e4)[draw % 2])
        h = np.array(res.history)
        assert len(h) == res.iterations + 1
        assert np.all(np.diff(h) >= -1e-9 * abs(h[-1])), h
        assert res.objective == pytest.approx(h.max(), rel=1e-9)
        several += res.iterations >= 3
    assert several >= 2, "the draws should exercise more than a couple of iterations"


def test_beta3_beats_the_straight_line_and_is_a_local_optimum():
    rng = np.random.default_rng(0)
    users = rng.uniform(20, 100, (5, 2))
    powers = np.array([0.3, 3.0, 1.0, 0.5, 2.0])
    beta, snr, horizon = 3.0, 1e4, 40
    start = np.zeros(2)
    res = solve_optimal(users, powers, start, horizon, V, H, beta, snr)
    assert_feasible(res.trajectory, start)
    centroid = powers @ users / powers.sum()
    straight = exact_j(pursue([centroid] * horizon, start), users, powers, beta, snr)
    assert res.objective > straight * 1.05
    # An independent local solver (SLSQP, analytic gradients), from our answer and from random
    # feasible walks, finds nothing better.
    c = powers * snr

    def neg_j(flat):
        diff = flat.reshape(horizon, 1, 2) - users
        u = np.sum(diff ** 2, axis=2) + H * H
        r = c * u ** (-beta / 2)
        du = -(beta / 2) * r / (u * (1 + r) * np.log(2))
        return -np.sum(np.log2(1 + r)), -np.sum(2 * du[..., None] * diff, axis=1).ravel()

    def speed(flat):
        return V * V - np.sum(np.diff(np.vstack([start, flat.reshape(horizon, 2)]), axis=0) ** 2, axis=1)

    def speed_jac(flat):
        moves = np.diff(np.vstack([start, flat.reshape(horizon, 2)]), axis=0)
        jac = np.zeros((horizon, horizon, 2))
        idx = np.arange(horizon)
        jac[idx, idx] = -2 * moves
        jac[idx[1:], idx[:-1]] = 2 * moves[1:]
        return jac.reshape(horizon, -1)
    guesses = [res.trajectory[1:]] + [np.cumsum(rng.uniform(-1.4, 1.4, (horizon, 2)), axis=0) for _ in range(2)]
    for guess in guesses:
        m = minimize(neg_j, guess.ravel(), jac=True, method="SLSQP",
                     constraints=[{"type": "ineq", "fun": speed, "jac": speed_jac}],
                     options={"maxiter": 500, "ftol": 1e-12})
        if np.all(speed(m.x) >= -1e-9):
            assert -m.fun <= res.objective * (1 + 1e-6)


def test_time_varying_users_are_followed():
    rng = np.random.default_rng(3)
    horizon, switch = 100, 40
    first = rng.uniform([70, 30], [90, 50], (15, 2))
    second = rng.uniform([80, 80], [100, 100], (15, 2))
    tracks = np.empty((horizon + 1, 15, 2))
    tracks[:switch], tracks[switch:] = first, second
    powers = np.ones(15)
    res = solve_optimal(tracks, powers, START, horizon, V, H)
    assert_feasible(res.trajectory)
    assert res.objective == pytest.approx(exact_j(res.trajectory, tracks, powers), rel=1e-12)
    two_leg = pursue(tracks[1:].mean(axis=1))      # centroid of the current users, slot by slot
    assert res.objective >= exact_j(two_leg, tracks, powers)
    assert np.linalg.norm(res.trajectory[-20:] - static_argmax(second, powers), axis=1).max() < 0.5
    # It visits the first cluster before the switch, which a plan for the second cluster alone never does.
    near_first = np.linalg.norm(res.trajectory[:switch + 1] - static_argmax(first, powers), axis=1).min()
    only_second = solve_optimal(second, powers, START, horizon, V, H).trajectory
    assert near_first < 12.0
    assert np.linalg.norm(only_second[:switch + 1] - static_argmax(first, powers), axis=1).min() > 25.0
    assert res.objective > exact_j(only_second, tracks, powers)


def test_users_moving_every_slot():
    rng = np.random.default_rng(7)
    w0 = rng.uniform(60, 100, (15, 2))
    tracks = np.concatenate([w0[None], w0 + np.cumsum(rng.normal(0, 0.7, (75, 15, 2)), axis=0)])
    powers = np.ones(15)
    res = solve_optimal(tracks, powers, START, 75, V, H, 3.0, 1e4)
    assert_feasible(res.trajectory)
    assert res.objective == pytest.approx(exact_j(res.trajectory, tracks, powers, 3.0, 1e4), rel=1e-12)
    assert res.objective >= exact_j(pursue(tracks[1:].mean(axis=1)), tracks, powers, 3.0, 1e4)
    # Planned for the users' first positions only, the same flight is worse on the moving truth.
    frozen = solve_optimal(tracks[0], powers, START, 75, V, H, 3.0, 1e4).trajectory
    assert res.objective > exact_j(frozen, tracks, powers, 3.0, 1e4)


@pytest.mark.parametrize("end", [(10.0, 10.0), (50.0, 120.0), (150.0, 20.0)])
def test_end_point_is_honoured(end):
    rng = np.random.default_rng(4)
    users = rng.uniform(80, 100, (15, 2))
    powers = np.ones(15)
    free = solve_optimal(users, powers, START, 75, V, H)
    res = solve_optimal(users, powers, START, 75, V, H, end=end)
    assert_feasible(res.trajectory)
    assert np.linalg.norm(res.trajectory[-1] - np.asarray(end)) < 1e-5
    assert res.objective < free.objective
    # A feasible hand-made plan: head for the users, turning back exactly when the end requires it.
    assert res.objective >= exact_j(_pursue_then_end(users.mean(axis=0), np.asarray(end), 75), users, powers)


def _pursue_then_end(goal, end, horizon):
    traj = [START.copy()]
    for t in range(1, horizon + 1):
        nxt = pursue([goal], traj[-1])[1]
        if np.linalg.norm(nxt - end) > (horizon - t) * V:
            nxt = pursue([end], traj[-1])[1]
        traj.append(nxt)
    return np.array(traj)


def test_unreachable_end_raises():
    users = np.array([[90.0, 90.0]])
    with pytest.raises(OptimalSolveError, match="infeasible"):
        solve_optimal(users, [1.0], START, 20, V, H, end=(10.0, 60.0))       # 50 m > T V = 40 m
    # The solver-status path on its own: the cached surrogate with an out-of-reach end.
    surrogate = _surrogate(20, True)
    with pytest.raises(OptimalSolveError, match="infeasible"):
        surrogate.solve(np.ones(20), np.zeros((20, 2)), np.array([25.0, 0.0]))   # 25 V > 20 V


def test_non_convergence_is_an_error_not_a_trajectory():
    rng = np.random.default_rng(5)
    users = rng.uniform(0, 120, (15, 2))
    with pytest.raises(OptimalSolveError, match="did not converge"):
        solve_optimal(users, rng.uniform(0.5, 2, 15), START, 75, V, H, 3.0, 1e4, max_iters=1)


def test_flat_ridge_still_converges_within_max_iters():
    # A wide ring at high SNR: the centroid start lands in the middle and must creep off a flat
    # ridge towards one user; the plain MM step needs ~500 iterations here, over-relaxation far fewer.
    ring = circle((60.0, 50.0), 60.0, 6)
    res = solve_optimal(ring, np.ones(6), np.zeros(2), 100, V, H, 2.0, 1e4, multi_start=False)
    assert res.iterations <= 100
    h = np.array(res.history)
    assert np.all(np.diff(h) >= -1e-9 * abs(h[-1]))
    assert np.linalg.norm(res.trajectory[-1] - [60.0, 50.0]) > 15.0      # it did leave the centre
    all_starts = solve_optimal(ring, np.ones(6), np.zeros(2), 100, V, H, 2.0, 1e4)
    assert res.objective == pytest.approx(all_starts.objective, rel=1e-5)


def test_multi_start_finds_the_near_cluster():
    # 3 users near the start, 12 far away: the far ones pull the centroid start there, the near ones win.
    near = np.array([[30.0, 35.0], [38.0, 30.0], [35.0, 40.0]])
    far = circle((140.0, 140.0), 8.0, 12)
    users, powers = np.vstack([near, far]), np.ones(15)
    single = solve_optimal(users, powers, START, 75, V, H, 3.0, 1e4, multi_start=False)
    multi = solve_optimal(users, powers, START, 75, V, H, 3.0, 1e4)
    assert multi.objective > 1.2 * single.objective
    assert np.linalg.norm(multi.trajectory[-1] - near.mean(axis=0)) < 5.0


def test_beats_simple_baselines_on_random_draws():
    rng = np.random.default_rng(6)
    horizon = 75
    for draw in range(20):
        k = int(rng.integers(3, 16))
        lo = rng.uniform(0, 80, 2)
        users = rng.uniform(lo, lo + rng.uniform(10, 60, 2), (k, 2))
        powers = rng.uniform(0.2, 2.0, k)
        beta, snr = (2.0, 1.0) if draw % 2 == 0 else (float(rng.uniform(2, 4)), 10.0 ** rng.uniform(0, 6))
        res = solve_optimal(users, powers, START, horizon, V, H, beta, snr)
        assert_feasible(res.trajectory)
        j = exact_j(res.trajectory, users, powers, beta, snr)
        assert res.objective == pytest.approx(j, rel=1e-12)
        centroid = powers @ users / powers.sum()
        baselines = {
            "hover at start": np.tile(START, (horizon + 1, 1)),
            "straight to centroid": pursue([centroid] * horizon),
            "straight to strongest user": pursue([users[np.argmax(powers)]] * horizon),
        }
        for i in range(3):
            heading = rng.uniform(0, 2 * np.pi, horizon)
            moves = rng.uniform(0, V, horizon)[:, None] * np.c_[np.cos(heading), np.sin(heading)]
            baselines[f"random moves {i}"] = np.vstack([START, START + np.cumsum(moves, axis=0)])
        for name, traj in baselines.items():
            assert j >= exact_j(traj, users, powers, beta, snr), (draw, name)


@pytest.mark.parametrize("kwargs,match", [
    (dict(horizon=0), "horizon"),
    (dict(max_step=-1.0), "max_step"),
    (dict(altitude=0.0), "altitude"),
    (dict(path_loss_exponent=float("nan")), "path_loss_exponent"),
    (dict(powers=[1.0, -1.0]), "powers"),
    (dict(powers=[1.0]), "powers"),
    (dict(users=np.zeros((5, 2, 2))), "users"),
    (dict(start=[1.0, 2.0, 3.0]), "start"),
    (dict(end=[1.0]), "end"),
    (dict(max_iters=0), "max_iters"),
    (dict(tol=-1.0), "tol"),
])
def test_bad_input_is_a_one_line_value_error(kwargs, match):
    args = dict(users=np.array([[50.0, 50.0], [60.0, 40.0]]), powers=[1.0, 1.0], start=START, horizon=10,
                max_step=V, altitude=H)
    args.update(kwargs)
    with pytest.raises(ValueError, match=match) as info:
        solve_optimal(**args)
    assert "\n" not in str(info.value)


def test_grids_over_a_large_area_are_bounded_and_chunking_changes_nothing(monkeypatch):
    xs, ys, spacing = channel.area_grid(((0, 100), (0, 100)), 2.0)
    assert spacing == 2.0 and len(xs) == len(ys) == 51            # the paper's area: as it was
    xs, ys, spacing = channel.area_grid(((0, 3000), (0, 3000)), 2.0)
    assert len(xs) * len(ys) <= channel.GRID_MAX_POINTS and spacing > 2.0
    ch = channel.ChannelParams(shadowing_model="correlated", shadowing_std_db=4.0)
    draw = channel.draw_episode_channel(ch, 1, 3, np.random.default_rng(0))
    q = np.random.default_rng(1).uniform(0, 100, (500, 2))
    users = np.array([[20.0, 30.0], [70.0, 60.0], [50.0, 90.0]])
    powers = np.ones(3)
    whole = channel.grid_gain_reduce(q, users, powers, ch, draw, lambda g: g.sum(-1))
    monkeypatch.setattr(channel, "GRID_CHUNK", 3 * 256 * 7)         # 7 points at a time
    assert np.array_equal(channel.grid_gain_reduce(q, users, powers, ch, draw,
                                                   lambda g: g.sum(-1)), whole)


def test_the_optimum_of_a_3_km_shadowed_area_fits_in_memory(tmp_path, cli_env):
    # Its best-hover grid at 2 m asked for 21.5 GiB at once (a new user's 3 km x 3 km map).
    import resource
    import subprocess
    import sys
    scn = tmp_path / "big.yaml"
    scn.write_text("name: big\narea: [[0, 3000], [0, 3000]]\nstart: [100, 100]\nhorizon: 75\n"
                   "users: {count: 5, region: [[150, 200], [150, 200]], powers: 1.0}\n"
                   "channel: {shadowing: {model: correlated, std_db: 4, decorrelation_m: 50}}\n")

    def limit():
        resource.setrlimit(resource.RLIMIT_AS, (4 << 30, 4 << 30))

    env = dict(cli_env, UAV_RL_CACHE=str(tmp_path / "cache"))     # solved here, not cached
    out = subprocess.run([sys.executable, "-m", "uav_rl_ros.cli", "optimal", "--scenario",
                          str(scn), "--seed", "1"], capture_output=True, text=True,
                         env=env, timeout=280, preexec_fn=limit)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "hover point" in out.stdout


def test_eval_says_when_a_yardstick_is_the_path_loss_sca_alone(tmp_path, monkeypatch):
    """A walkthrough's: users moving over a shadowed map are beyond GRID_BUDGET, so the
    yardstick is the SCA's path on path loss alone (es scored 1.86 of it) -- eval said
    nothing of it. The count of such episodes is in the summary; none on a static map."""
    from dataclasses import replace

    from uav_rl_ros import evaluate as ev
    from uav_rl_ros.baselines import make_baseline
    from uav_rl_ros.scenarios import scenario_from_dict

    monkeypatch.setenv("UAV_RL_CACHE", str(tmp_path))     # nothing solved here is reused
    data = {"horizon": 8, "users": {"count": 3, "region": [[70, 90], [30, 50]]},
            "channel": {"shadowing": {"model": "correlated", "std_db": 8,
                                      "decorrelation_m": 20}}}
    moving = scenario_from_dict(dict(data, mobility={"model": "random_waypoint",
                                                     "speed": 1.0, "pause": 0}))
    assert "path_loss_only_optima" not in ev.evaluate(make_baseline("es", moving), moving, 2, 1).summary()
    monkeypatch.setattr(ev, "GRID_BUDGET", 1.0)
    assert ev.evaluate(make_baseline("es", moving), moving, 2, 1).summary()["path_loss_only_optima"] == 2
    static = scenario_from_dict(data)
    assert "path_loss_only_optima" not in ev.evaluate(make_baseline("es", static), static, 2, 1).summary()
    paper = replace(static, channel=replace(static.channel, shadowing_model="none",
                                            shadowing_std_db=0.0))
    assert not ev.path_loss_only(paper, np.zeros((9, 3, 2)), None)


def test_optimal_says_when_its_trajectory_is_the_path_loss_sca_alone(tmp_path, monkeypatch, capsys):
    """A walkthrough's: `uav-rl optimal` called that J "on the episode's true channel" and
    said nothing of its being the path-loss SCA's path, as eval now does."""
    import json

    import yaml

    from uav_rl_ros import cli
    from uav_rl_ros import evaluate as ev

    monkeypatch.setenv("UAV_RL_CACHE", str(tmp_path / "cache"))
    data = {"horizon": 8, "users": {"count": 3, "region": [[70, 90], [30, 50]]},
            "channel": {"shadowing": {"model": "correlated", "std_db": 8, "decorrelation_m": 20}},
            "mobility": {"model": "random_waypoint", "speed": 1.0, "pause": 0}}
    path = tmp_path / "moving.yaml"
    path.write_text(yaml.safe_dump(data))
    assert cli.main(["optimal", "--scenario", str(path), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["path_loss_only"] is False
    monkeypatch.setattr(ev, "GRID_BUDGET", 1.0)
    assert cli.main(["optimal", "--scenario", str(path), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["path_loss_only"] is True
    assert cli.main(["optimal", "--scenario", str(path)]) == 0
    assert "SCA's on path loss only" in capsys.readouterr().out
