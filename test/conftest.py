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

"""Shared fixtures: an isolated optimum cache, scenario files, the real `uav-rl` command and
the bench scripts.

Every test session gets its own UAV_RL_CACHE directory, so no test reads optima that an
earlier run (or the user's ~/.cache) left behind; tests that must not share solves even
within a session take `fresh_cache`.
"""
from __future__ import annotations

import importlib.util
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="session", autouse=True)
def session_cache(tmp_path_factory) -> Path:
    """One optimum cache for the whole session: repeated solves of the same seeded users are free."""
    d = tmp_path_factory.mktemp("uav_rl_cache")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("UAV_RL_CACHE", str(d))
        mp.setenv("UAV_RL_PROGRESS", "0")
        yield d


@pytest.fixture
def fresh_cache(tmp_path, monkeypatch) -> Path:
    """An empty optimum cache for this test alone (in-process and for subprocesses via cli_env)."""
    d = tmp_path / "cache"
    monkeypatch.setenv("UAV_RL_CACHE", str(d))
    return d


@pytest.fixture
def cli_env() -> dict:
    """Environment for a `uav-rl` subprocess: this venv first on PATH, the current cache, no bars."""
    env = dict(os.environ)
    env["PATH"] = str(Path(sys.executable).parent) + os.pathsep + env.get("PATH", "")
    env.pop("UAV_RL_PROGRESS", None)   # progress.py must stay quiet on a pipe by itself
    env["PYTHONUNBUFFERED"] = "1"
    return env


def uav_rl_executable() -> str | None:
    """The installed console script, next to this interpreter or on PATH."""
    here = Path(sys.executable).parent / "uav-rl"
    return str(here) if here.is_file() else shutil.which("uav-rl")


@pytest.fixture
def run_cli(cli_env):
    """Run the real command line in a subprocess: run_cli(*args, module=False) -> CompletedProcess.

    Uses the `uav-rl` console script when installed (else `python -m uav_rl_ros.cli`);
    module=True always goes through `python -m`.
    """

    def run(*args: str, module: bool = False, timeout: float = 240) -> subprocess.CompletedProcess:
        exe = None if module else uav_rl_executable()
        cmd = [exe] if exe else [sys.executable, "-m", "uav_rl_ros.cli"]
        return subprocess.run(cmd + [str(a) for a in args], capture_output=True, text=True,
                              env=cli_env, timeout=timeout, cwd=REPO)

    return run


@pytest.fixture
def explicit_users() -> dict:
    """A user-written scenario with explicit users and its own system parameters."""
    return {
        "name": "explicit",
        "start": [5.0, 50.0],
        "horizon": 30,
        "altitude": 20.0,
        "max_step": 3.0,
        "path_loss_exponent": 2.5,
        "users": {"positions": [[60.0, 55.0], [70.0, 40.0], [65.0, 70.0], [90.0, 90.0]],
                  "powers": [1.0, 2.0, 0.5, 4.0]},
    }


@pytest.fixture
def explicit_files(tmp_path, explicit_users) -> dict:
    """The same explicit-users scenario written as JSON and as YAML: {'json': path, 'yaml': path}."""
    import yaml

    pj = tmp_path / "explicit.json"
    pj.write_text(json.dumps(explicit_users))
    py = tmp_path / "explicit.yaml"
    py.write_text(yaml.safe_dump(explicit_users))
    return {"json": pj, "yaml": py}


@pytest.fixture(scope="session")
def bench_script():
    """Return a loader of bench/NAME.py as a module (its __file__ is the script to run)."""
    def load(name: str):
        path = REPO / "bench" / f"{name}.py"
        spec = importlib.util.spec_from_file_location(name, path)
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
        return mod
    return load
