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

"""Bench scripts refuse a bad argument in one line with exit code 2, before any work."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[1] / "bench"


@pytest.mark.parametrize("script, args, word", [
    ("bench_optimal.py", ["--draws", "-1"], "--draws -1"),
    ("bench_optimal.py", ["--solvers", "NOPE"], "'NOPE'"),
    ("bench_env.py", ["--steps", "-5"], "--steps -5"),
    ("bench_env.py", ["--num-envs", "16", "0"], "--num-envs 0"),
    ("bench_env.py", ["--scenario", "nope"], "'nope'"),
    ("bench_env.py", ["--state", "x"], "'x'"),
])
def test_bad_argument_is_one_line_and_exit_2(script, args, word):
    proc = subprocess.run([sys.executable, str(BENCH / script), *args], capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 2, proc.stderr
    assert word in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
