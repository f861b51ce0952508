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

"""Progress bars for long command-line work, such as the optimal solves of an evaluation.

A thin wrapper over tqdm. It draws on stderr only when stderr is a terminal, so pipes,
log files and `--json` output stay clean; `UAV_RL_PROGRESS=1` or `0` forces it on or off.
"""
from __future__ import annotations

import os
import sys
from typing import TextIO


def progress_enabled(stream: TextIO | None = None) -> bool:
    """Whether bars should be drawn on `stream` (default stderr)."""
    forced = os.environ.get("UAV_RL_PROGRESS", "").strip().lower()
    if forced in ("1", "true", "yes", "on"):
        return True
    if forced in ("0", "false", "no", "off"):
        return False
    stream = sys.stderr if stream is None else stream
    try:
        return stream.isatty()
    except (AttributeError, ValueError):   # a closed or stream-like object without a tty
        return False


class Progress:
    """A counter that may draw a bar: call it with the number of units just finished.

    Use as a context manager so the bar is closed (and its line finished) on errors too.
    When disabled it only counts, so callers never need to check.
    """

    def __init__(self, total: int | None, desc: str = "", enabled: bool | None = None,
                 stream: TextIO | None = None, unit: str = "it"):
        self.total = total
        self.count = 0
        stream = sys.stderr if stream is None else stream
        self.enabled = progress_enabled(stream) if enabled is None else enabled
        self._bar = None
        if self.enabled:
            from tqdm import tqdm   # imported only when a bar is really drawn
            self._bar = tqdm(total=total, desc=desc, unit=unit, file=stream, leave=False,
                             dynamic_ncols=True)

    def __call__(self, n: int = 1) -> None:
        self.count += n
        if self._bar is not None:
            self._bar.update(n)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None

    def __enter__(self) -> "Progress":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def progress(total: int | None, desc: str = "", enabled: bool | None = None,
             stream: TextIO | None = None, unit: str = "it") -> Progress:
    """Make a `Progress` over `total` units.

    It is drawn only on a terminal unless `enabled` overrides that.
    """
    return Progress(total, desc, enabled, stream, unit)
