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

"""flake8 at 99 columns and pep257 over the whole package, in the default run (no ROS needed).

ament_flake8's line length (99) and ament_pep257's default ignore list, with one swap:
ament ignores D212 and so asks for D213 (the summary on the line after the quotes); this
package writes the summary on the first line throughout, so D212 is checked and D213
ignored. test_nodes_lint.py runs ament's own tools with the same list where they exist.
Every finding fails: the package is clean and stays so.
"""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PATHS = ("uav_rl_ros", "bench", "launch", "setup.py")
MAX_LINE_LENGTH = 99
# ament_pep257's _ament_ignore, D212 -> D213 (see above).
PEP257_IGNORE = ("D100", "D101", "D102", "D103", "D104", "D105", "D106", "D107",
                 "D203", "D213", "D404")


def python_files() -> list[str]:
    """Every .py file under PATHS, relative to the repository root."""
    out = []
    for p in PATHS:
        path = REPO / p
        files = [path] if path.is_file() else sorted(path.rglob("*.py"))
        out += [str(f.relative_to(REPO)) for f in files]
    return out


def flake8_errors() -> list[tuple[str, str, str]]:
    """(path, code, 'path:line:col: code text') for every flake8 finding."""
    proc = subprocess.run(
        [sys.executable, "-m", "flake8", f"--max-line-length={MAX_LINE_LENGTH}",
         "--format=%(path)s:%(row)d:%(col)d: %(code)s %(text)s", *python_files()],
        cwd=REPO, capture_output=True, text=True)
    assert proc.returncode in (0, 1), proc.stderr
    out = []
    for line in proc.stdout.splitlines():
        path, _, _, rest = line.split(":", 3)
        out.append((path, rest.split()[0], line))
    return out


def pep257_errors() -> list[tuple[str, str, str]]:
    """(path, code, 'path:line: code message') for every pydocstyle finding."""
    from pydocstyle import check

    out = []
    for e in check([str(REPO / f) for f in python_files()], ignore=list(PEP257_IGNORE)):
        if not hasattr(e, "code"):      # a file pydocstyle could not parse
            raise AssertionError(f"pydocstyle: {e}")
        path = str(Path(e.filename).relative_to(REPO))
        out.append((path, e.code, f"{path}:{e.line}: {e.message}"))
    return out


@pytest.mark.linter
def test_flake8():
    bad = [text for _, _, text in flake8_errors()]
    assert not bad, f"{len(bad)} flake8 findings:\n" + "\n".join(bad)


@pytest.mark.linter
def test_pep257():
    bad = [text for _, _, text in pep257_errors()]
    assert not bad, f"{len(bad)} pep257 findings:\n" + "\n".join(bad)
