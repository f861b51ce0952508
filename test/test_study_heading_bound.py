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

"""bench/study_heading_bound.py: its Cramer-Rao bound is what an efficient fit achieves."""
from __future__ import annotations


import numpy as np
import pytest
from scipy.optimize import least_squares



@pytest.fixture(scope="module")
def study(bench_script):
    return bench_script("study_heading_bound")


def test_one_user_bound_matches_the_spread_of_a_least_squares_fit(study):
    # One user: the gradient points at it, so the heading is its bearing. A maximum-
    # likelihood fit of (a, w) on many noisy draws must spread its bearing by the bound.
    h2, beta, snr, var_ln = 30.0 ** 2, 2.0, 1.0, 0.05 ** 2
    w, p = np.array([[40.0, 20.0]]), np.array([1.0])
    t = np.arange(25)
    path = np.stack([2.0 * t, 3.0 * np.sin(t / 2.0)], -1)      # a weave towards the user
    bound = study.heading_bound(path, w, p, beta, h2, snr, var_ln)

    def ln_rss(theta, q):
        return theta[0] - beta / 2 * np.log(h2 + ((q - theta[1:]) ** 2).sum(-1))

    rng = np.random.default_rng(3)
    clean = ln_rss(np.array([0.0, *w[0]]), path)
    q = path[-1]
    bearings = []
    for _ in range(300):
        y = clean + rng.normal(0.0, np.sqrt(var_ln), clean.shape)
        fit = least_squares(lambda th: ln_rss(th, path) - y, x0=[0.0, *w[0]])
        d = fit.x[1:] - q
        bearings.append(np.arctan2(d[1], d[0]))
    d = w[0] - q
    err = np.angle(np.exp(1j * (np.array(bearings) - np.arctan2(d[1], d[0]))))
    assert 0.005 < bound < 0.2
    assert np.std(err) == pytest.approx(bound, rel=0.15)


def test_bound_scales_with_the_reading_noise_and_falls_with_more_readings(study):
    h2, beta, snr = 30.0 ** 2, 2.0, 1.0
    w = np.array([[80.0, 40.0], [75.0, 45.0]])
    p = np.array([1.0, 2.0])
    t = np.arange(30)
    path = np.stack([10 + 1.8 * t, 10 + 0.8 * t + np.sin(t)], -1)
    b1 = study.heading_bound(path, w, p, beta, h2, snr, 0.01)
    b2 = study.heading_bound(path, w, p, beta, h2, snr, 0.04)
    assert b2 == pytest.approx(2 * b1, rel=1e-6)
    assert study.heading_bound(path[:15], w, p, beta, h2, snr, 0.01) > b1
    assert study.heading_bound(path[:2], w, p, beta, h2, snr, 0.01) == np.inf


def test_the_heard_rate_adds_its_own_information(study):
    # Both readings noisy, independently: the joint bound is what a fit of both achieves,
    # lies below the RSS's alone, and tends to it as the rate's noise grows.
    h2, beta, snr, var_ln, var_rate = 30.0 ** 2, 2.0, 1.0, 0.08 ** 2, 0.03 ** 2
    w, p = np.array([[40.0, 20.0]]), np.array([1.0])
    t = np.arange(25)
    path = np.stack([2.0 * t, 3.0 * np.sin(t / 2.0)], -1)
    rss_only = study.heading_bound(path, w, p, beta, h2, snr, var_ln)
    both = study.heading_bound(path, w, p, beta, h2, snr, var_ln, var_rate)
    assert both < 0.95 * rss_only
    assert study.heading_bound(path, w, p, beta, h2, snr, var_ln, 1e12) == pytest.approx(
        rss_only, rel=1e-4)

    def readings(theta, q):
        s = h2 + ((q - theta[1:]) ** 2).sum(-1)
        ln_rss = theta[0] - beta / 2 * np.log(s)
        return ln_rss, np.log(np.log1p(snr * np.exp(theta[0]) * s ** (-beta / 2)))

    rng = np.random.default_rng(5)
    truth = np.array([0.0, *w[0]])
    clean_rss, clean_rate = readings(truth, path)
    q, bearings = path[-1], []
    for _ in range(300):
        y = clean_rss + rng.normal(0.0, np.sqrt(var_ln), clean_rss.shape)
        yr = clean_rate + rng.normal(0.0, np.sqrt(var_rate), clean_rate.shape)

        def resid(th):
            a, b = readings(th, path)
            return np.concatenate([(a - y) / np.sqrt(var_ln), (b - yr) / np.sqrt(var_rate)])
        d = least_squares(resid, x0=truth).x[1:] - q
        bearings.append(np.arctan2(d[1], d[0]))
    d = w[0] - q
    err = np.angle(np.exp(1j * (np.array(bearings) - np.arctan2(d[1], d[0]))))
    assert np.std(err) == pytest.approx(both, rel=0.15)
