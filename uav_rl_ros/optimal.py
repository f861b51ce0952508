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

"""The full-information optimal trajectory of the paper's problem (1), by SCA.

This is the baseline the learned trajectory is compared with (Figs. 3-5): it knows every
user position w_{k,t}, power p_k and channel parameter, and solves

    max_q  J = sum_{t=1}^{T} R_t,   R_t = sum_k log2(1 + c_k / d_{k,t}^beta),
    s.t.   ||q_t - q_{t-1}|| <= V (t = 1..T),  q_0 = start,  [q_T = end],

with c_k = p_k gamma0 / sigma and d_{k,t}^2 = ||q_t - w_{k,t}||^2 + H^2, by successive
convex approximation (the "successive optimization" of Zeng et al.'s mobile relaying).

Why the surrogate is a valid lower bound: with z = ||q_t - w_{k,t}||^2 and u = z + H^2,
one rate term is f(z) = log2(1 + c u^(-a)), a = beta/2. Its derivatives in u are
    f'  = -a r / (u (1 + r) ln 2),                 r = c u^(-a) (the SNR),
    f'' =  a c ((a + 1) u^a + c) / (u^2 (u^a + c)^2 ln 2),
so f'' > 0 for every beta > 0 and c > 0: f is convex in z, and its tangent at z^(r),
f(z^(r)) + f'(z^(r)) (z - z^(r)), is a global lower bound, affine in z with a negative
slope. Summed over k and t it is a negative weighted sum of ||q_t - w_{k,t}||^2, i.e.
concave in q, and it touches J at the linearisation point. Maximising it under the speed
cones therefore never lowers the exact J (minorise-maximise), so the exact objective is
non-decreasing from one iteration to the next.

Summed over users the surrogate of slot t is, up to a constant, A_t ||q_t||^2 - 2 q_t.B_t
with A_t = sum_k a_{k,t} and B_t = sum_k a_{k,t} w_{k,t}: the convex problem solved each
iteration has 2T variables and T second-order cones whatever K is, so one cvxpy Problem per
(T, fixed end or not) is built once, cached, and re-solved by changing its Parameters.
Positions inside the solver are (q - q_0) / V, which keeps the numbers near 1.

J is not concave in q (several users far apart give several hover spots), so the SCA runs
from several feasible starts and keeps the best: fly at V towards the power-weighted centroid
of the current users, towards the best point of a coarse grid of the static sum rate (per
stretch of motionless users), and hover at the start. After each convex step an over-relaxed
point is tried and kept only if its exact J is higher, which leaves the monotone guarantee
intact and spares hundreds of tiny steps along flat ridges of J.
"""
from __future__ import annotations

import functools
import math
import threading
import time
from dataclasses import dataclass, field

import cvxpy as cp
import numpy as np

LN2 = np.log(2.0)
SOLVER = "CLARABEL"
"""Measured fastest of the installed conic solvers on this problem (see bench/bench_optimal.py)."""
_ACCEPTED = (cp.OPTIMAL, cp.OPTIMAL_INACCURATE)
"""Statuses whose solution is used; an inaccurate one can only cost monotonicity, checked on J."""


@dataclass
class OptimalResult:
    """The best trajectory found and how the SCA got there."""

    trajectory: np.ndarray
    """(T+1, 2) positions q_0..q_T in metres, row 0 = start."""
    objective: float
    """Exact J = sum_{t=1}^T R_t of `trajectory` (bit/s/Hz over slots), not the surrogate."""
    iterations: int
    """SCA iterations (convex solves) of the winning start."""
    history: list[float] = field(default_factory=list)
    """Exact J of the winning start: history[0] initially, history[i] after iteration i."""
    status: str = ""
    """cvxpy status of the last surrogate solve of the winning start."""
    solve_time_s: float = 0.0
    """Wall time of the whole call (all starts), seconds."""


class OptimalSolveError(RuntimeError):
    """The SCA did not converge, the problem is infeasible, or the solver failed."""


def sum_rate(q, users_t, powers, altitude, beta, snr_ref):
    """R = sum_k log2(1 + p_k snr_ref / (||q - w_k||^2 + H^2)^(beta/2)), bit/s/Hz.

    q is (..., 2), users_t (..., K, 2); leading dimensions broadcast, so (T+1, 2) with
    (T+1, K, 2) gives the per-slot rates and (N, 2) with (K, 2) a grid of static rates.
    Returns a float for a single position, else an array of the leading shape.
    """
    q = np.asarray(q, float)
    diff = np.asarray(users_t, float) - q[..., None, :]
    u = np.einsum("...kc,...kc->...k", diff, diff) + altitude * altitude
    snr = np.asarray(powers, float) * snr_ref * _inverse_power(u, 0.5 * beta)
    r = np.log1p(snr).sum(axis=-1) / LN2
    return float(r) if np.ndim(r) == 0 else r


def _inverse_power(u, a):
    """u^-a; the paper's beta = 2 (a = 1) is a plain reciprocal, several times cheaper than pow."""
    return 1.0 / u if a == 1.0 else u ** -a


class _Surrogate:
    """Convex surrogate for one horizon T: min sum_t A_t||x_t||^2 - 2 x_t.B_t, x = (q - q_0)/V."""

    def __init__(self, horizon: int, fixed_end: bool):
        self.x = cp.Variable((horizon, 2))
        self.weight = cp.Parameter(horizon, nonneg=True)   # A_t, normalised to max 1
        self.pull = cp.Parameter((horizon, 2))             # B_t
        path = cp.vstack([np.zeros((1, 2)), self.x])       # x_0 = 0 is the start
        # One vectorised cone per slot: the displacement of each move is at most 1 (= V).
        constraints = [cp.norm(path[1:] - path[:-1], 2, axis=1) <= 1.0]
        self.end = None
        if fixed_end:
            self.end = cp.Parameter(2)
            constraints.append(self.x[horizon - 1] == self.end)
        objective = (cp.sum(cp.multiply(self.weight, cp.sum(cp.square(self.x), axis=1)))
                     - 2.0 * cp.sum(cp.multiply(self.x, self.pull)))
        self.problem = cp.Problem(cp.Minimize(objective), constraints)
        assert self.problem.is_dpp()
        # One cvxpy Problem must not be solved by two threads at once.
        self.lock = threading.Lock()

    def solve(self, weight, pull, end=None, solver=SOLVER):
        """Set the parameters, solve, return (x, status); raises OptimalSolveError on failure."""
        with self.lock:
            self.weight.value = weight
            self.pull.value = pull
            if self.end is not None:
                self.end.value = end
            try:
                self.problem.solve(solver=solver)
            except cp.error.SolverError as exc:
                raise OptimalSolveError(
                    f"solver {solver} failed on the surrogate problem: {exc}") from None
            status = self.problem.status
            if status not in _ACCEPTED or self.x.value is None:
                raise OptimalSolveError(f"surrogate problem not solved: cvxpy status {status!r}")
            return np.array(self.x.value), status


@functools.lru_cache(maxsize=16)
def _surrogate(horizon: int, fixed_end: bool) -> _Surrogate:
    return _Surrogate(horizon, fixed_end)


def _users_per_slot(users: np.ndarray, horizon: int) -> np.ndarray:
    """(T+1, K, 2) view of the user positions, static users repeated."""
    if users.ndim == 2:
        return np.broadcast_to(users, (horizon + 1,) + users.shape)
    return users


def _objective(traj, w, powers, altitude, beta, snr_ref) -> float:
    """Exact J: slots 1..T (slot 0 is the start, measured before any move)."""
    return float(np.sum(sum_rate(traj[1:], w[1:], powers, altitude, beta, snr_ref)))


def _clip_moves(traj: np.ndarray, max_step: float) -> np.ndarray:
    """Pull back every point whose move is longer than V, in order.

    Each move is then <= V exactly.
    """
    steps = np.diff(traj, axis=0)
    if np.all(np.einsum("tc,tc->t", steps, steps) <= max_step * max_step):
        return traj
    # Sequential by nature (a pulled-back point lengthens the next move); plain floats are fastest.
    xs, ys = traj[:, 0].tolist(), traj[:, 1].tolist()
    limit = max_step * (1.0 - 1e-12)
    for t in range(1, len(xs)):
        dx, dy = xs[t] - xs[t - 1], ys[t] - ys[t - 1]
        n = math.hypot(dx, dy)
        if n > max_step:
            xs[t] = xs[t - 1] + dx * (limit / n)
            ys[t] = ys[t - 1] + dy * (limit / n)
    return np.column_stack([xs, ys])


def _step_towards(prev, goal, max_step):
    step = goal - prev
    n = np.hypot(step[0], step[1])
    # The 1e-12 margin keeps rounding from making a full-speed move a hair longer than V.
    return goal.copy() if n <= max_step else prev + step * (max_step * (1.0 - 1e-12) / n)


def _pursue(start, targets, max_step, end=None) -> np.ndarray:
    """Fly at most V per slot towards targets[t-1], hovering once there.

    With `end`, stay able to reach it.
    """
    horizon = len(targets)
    traj = np.empty((horizon + 1, 2))
    traj[0] = start
    for t in range(1, horizon + 1):
        traj[t] = _step_towards(traj[t - 1], targets[t - 1], max_step)
        if (end is not None
                and np.linalg.norm(traj[t] - end) > (horizon - t) * max_step * (1.0 + 1e-12)):
            # Only heading for the end keeps it reachable.
            traj[t] = _step_towards(traj[t - 1], end, max_step)
    return traj


def _segments(w: np.ndarray, max_segments: int = 12) -> list[tuple[int, int]]:
    """Slot ranges [a, b) over which the users stand still (evenly spaced if they always move)."""
    moved = np.flatnonzero(np.any(w[2:] != w[1:-1], axis=(1, 2))) + 2
    bounds = [1] + moved.tolist() + [len(w)]
    if len(bounds) - 1 > max_segments:
        bounds = np.unique(np.linspace(1, len(w), max_segments + 1).astype(int)).tolist()
    return list(zip(bounds[:-1], bounds[1:]))


def _grid_best(w_k, powers, altitude, beta, snr_ref, n=41) -> np.ndarray:
    """Best point of the static sum rate on a coarse grid over the users' bounding box."""
    lo, hi = w_k.min(axis=0), w_k.max(axis=0)
    xs = np.linspace(lo[0], hi[0], n)
    ys = np.linspace(lo[1], hi[1], n)
    grid = np.stack(np.meshgrid(xs, ys, indexing="ij"), axis=-1).reshape(-1, 2)
    rates = sum_rate(grid, w_k, powers, altitude, beta, snr_ref)
    return grid[int(np.argmax(rates))]


def _initial_trajectories(w, powers, start, max_step, altitude, beta, snr_ref, end, multi_start):
    """Feasible starting points of the SCA: centroid pursuit, grid-best pursuit, hover at start."""
    horizon = len(w) - 1
    centroid = np.einsum("k,tkc->tc", powers, w[1:]) / powers.sum()
    inits = [("centroid", _pursue(start, centroid, max_step, end))]
    if multi_start:
        best = np.empty((horizon, 2))
        for a, b in _segments(w):
            best[a - 1:b - 1] = _grid_best(w[a], powers, altitude, beta, snr_ref)
        inits.append(("grid", _pursue(start, best, max_step, end)))
        inits.append(("hover", _pursue(start, np.broadcast_to(start, (horizon, 2)), max_step,
                                       end)))
    return inits


EXTRAP = (1.0, 3.0, 7.0, 15.0)
"""Over-relaxation factors tried after each SCA step, in order, while J keeps growing."""
END_TOL = 1e-6
"""How far (in units of V) a candidate's q_T may sit from a fixed end before it is off it."""


def _extrapolate(prev, new, j_new, w, powers, altitude, beta, snr_ref, max_step, end):
    """Safeguarded over-relaxation of one SCA step: the MM step alone can crawl along flat ridges.

    Tries new + a (new - prev) for a = 1, 3, 7, 15, made feasible in two ways (positions with
    over-long moves pulled back, or moves extrapolated and clipped to V), and keeps a candidate
    only if its exact J beats everything so far. Any feasible point with a higher J is a valid
    next linearisation point, so the monotone guarantee of the SCA is untouched.
    """
    d = new - prev
    best, j_best = new, j_new
    for a in EXTRAP:
        moves = np.diff(new, axis=0) + a * np.diff(d, axis=0)
        n = np.sqrt(np.einsum("tc,tc->t", moves, moves))[:, None]
        moves = moves * np.minimum(1.0, max_step * (1.0 - 1e-12) / np.maximum(n, 1e-300))
        improved = False
        for cand in (_clip_moves(new + a * d, max_step),
                     np.vstack([new[:1], new[0] + np.cumsum(moves, axis=0)])):
            if end is not None and np.linalg.norm(cand[-1] - end) > END_TOL * max_step:
                continue
            j_cand = _objective(cand, w, powers, altitude, beta, snr_ref)
            if j_cand > j_best:
                best, j_best, improved = cand, j_cand, True
        if not improved:
            break
    return best, j_best


def _sca(traj0, w, powers, start, max_step, altitude, beta, snr_ref, end, tol, max_iters,
         solver=SOLVER):
    """SCA from one feasible trajectory; returns (traj, J, history, status, converged)."""
    horizon = len(w) - 1
    problem = _surrogate(horizon, end is not None)
    c = powers * snr_ref
    users_n = (w[1:] - start) / max_step            # (T, K, 2) in solver units
    end_n = None if end is None else (end - start) / max_step
    traj, j = traj0, _objective(traj0, w, powers, altitude, beta, snr_ref)
    history, status = [j], ""
    for _ in range(max_iters):
        diff = w[1:] - traj[1:, None, :]
        u = np.einsum("tkc,tkc->tk", diff, diff) + altitude * altitude
        snr = c * _inverse_power(u, 0.5 * beta)
        # -df/dz at the current point, times V^2 because z = V^2 ||x - w_n||^2.
        slope = (0.5 * beta / LN2) * snr / (u * (1.0 + snr)) * max_step * max_step
        weight = slope.sum(axis=1)
        pull = np.einsum("tk,tkc->tc", slope, users_n)
        scale = weight.max()
        if not np.isfinite(scale) or scale <= 0.0:
            raise OptimalSolveError(
                f"surrogate weights degenerate (max {float(scale):.3g}): every user's rate "
                f"gradient is 0 or not finite here (powers 0, or SNRs beyond float range)")
        x, status = problem.solve(weight / scale, pull / scale, end_n, solver)
        new = _clip_moves(np.vstack([start, start + max_step * x]), max_step)
        j_new = _objective(new, w, powers, altitude, beta, snr_ref)
        if j_new > j:
            new, j_new = _extrapolate(traj, new, j_new, w, powers, altitude, beta, snr_ref,
                                      max_step, end)
        history.append(j_new)
        gain = j_new - j
        if j_new >= j:
            traj = new
            j = j_new
        if gain <= tol * max(abs(j), 1e-300):
            return traj, j, history, status, True
    return traj, j, history, status, False


def _check(users, powers, start, horizon, max_step, altitude, beta, snr_ref, end):
    if not (isinstance(horizon, (int, np.integer)) and horizon >= 1):
        raise ValueError(f"horizon must be an integer >= 1, got {horizon!r}")
    for name, v in (("max_step", max_step), ("altitude", altitude), ("path_loss_exponent", beta),
                    ("snr_ref", snr_ref)):
        if not (np.isscalar(v) and np.isfinite(v) and v > 0):
            raise ValueError(f"{name} must be a finite number > 0, got {v!r}")
    users = np.asarray(users, float)
    if users.ndim == 2:
        ok = users.shape[1] == 2 and users.shape[0] >= 1
    else:
        ok = (users.ndim == 3 and users.shape[0] == horizon + 1 and users.shape[2] == 2
              and users.shape[1] >= 1)
    if not ok:
        raise ValueError(f"users must have shape (K, 2) or (T+1={horizon + 1}, K, 2), "
                         f"got {users.shape}")
    k = users.shape[-2]
    powers = np.asarray(powers, float)
    if powers.shape != (k,) or np.any(powers < 0) or not np.any(powers > 0):
        raise ValueError(f"powers must be {k} values >= 0, not all 0, got {powers.tolist()}")
    start = np.asarray(start, float)
    if start.shape != (2,):
        raise ValueError(f"start must be a 2-D point, got {start.tolist()}")
    if end is not None:
        end = np.asarray(end, float)
        if end.shape != (2,):
            raise ValueError(f"end must be a 2-D point, got {end.tolist()}")
    for name, v in (("users", users), ("powers", powers), ("start", start), ("end", end)):
        if v is not None and not np.all(np.isfinite(v)):
            raise ValueError(f"{name} must be finite, got {np.asarray(v).tolist()}")
    return users, powers, start, end


SCA_TOL = 1e-6
"""Relative gain of J per SCA iteration below which it has converged (solve_optimal's default)."""


def solve_optimal(users, powers, start, horizon, max_step, altitude, path_loss_exponent=2.0,
                  snr_ref=1.0, end=None, *, tol=SCA_TOL, max_iters=100, multi_start=True,
                  solver=SOLVER) -> OptimalResult:
    """Maximise J over q_1..q_T (problem (1)) by SCA; keep the best of several starts.

    users: (K, 2) static or (T+1, K, 2) per slot (slot t uses users[t]), metres; powers (K,) W;
    start q_0 (2,); horizon T moves; max_step V metres per move; altitude H metres;
    snr_ref = gamma0 / sigma (linear); end: optional fixed q_T. Each start iterates until the
    relative gain of the exact J is <= tol. multi_start=False uses only the centroid start.
    solver: a cvxpy solver with second-order cones and quadratic objectives (CLARABEL, SCS).
    Raises ValueError on bad input, OptimalSolveError when the end is out of reach, a solve
    fails or the SCA does not converge within max_iters.
    """
    t0 = time.perf_counter()
    if not (isinstance(max_iters, (int, np.integer)) and max_iters >= 1):
        raise ValueError(f"max_iters must be an integer >= 1, got {max_iters!r}")
    if not (np.isscalar(tol) and np.isfinite(tol) and tol >= 0):
        raise ValueError(f"tol must be a finite number >= 0, got {tol!r}")
    users, powers, start, end = _check(users, powers, start, horizon, max_step, altitude,
                                       path_loss_exponent, snr_ref, end)
    if end is not None and np.linalg.norm(end - start) > horizon * max_step * (1.0 + 1e-9):
        raise OptimalSolveError(
            f"end {end.tolist()} is {np.linalg.norm(end - start):.6g} m from start, "
            f"more than T*V = {horizon * max_step:.6g} m: infeasible")
    w = _users_per_slot(users, horizon)
    args = (w, powers, start, max_step, altitude, path_loss_exponent, snr_ref, end)
    runs = [_sca(traj0, *args, tol, max_iters, solver)
            for _, traj0 in _initial_trajectories(w, powers, start, max_step, altitude,
                                                  path_loss_exponent, snr_ref, end, multi_start)]
    best = max(runs, key=lambda run: run[1])
    if not best[4]:
        # A start still climbing after max_iters is fine to drop only if a converged one beats it.
        gain = best[2][-1] - best[2][-2]
        raise OptimalSolveError(
            f"SCA did not converge in max_iters={max_iters} iterations (last relative gain "
            f"{gain / max(abs(best[1]), 1e-300):.3g} > tol={tol:g})")
    traj, j, history, status, _ = best
    if end is not None and np.linalg.norm(traj[-1] - end) > 0.0:
        # Put q_T exactly on the end when that keeps the last move within V (it is solver-close).
        snapped = traj.copy()
        snapped[-1] = end
        if np.linalg.norm(snapped[-1] - snapped[-2]) <= max_step:
            traj, j = snapped, _objective(snapped, w, powers, altitude, path_loss_exponent,
                                          snr_ref)
    return OptimalResult(trajectory=traj, objective=j, iterations=len(history) - 1,
                         history=history, status=status, solve_time_s=time.perf_counter() - t0)
