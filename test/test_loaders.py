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

"""The one YAML loader (scenarios and training configs) and the memory check of sizes from files."""
from __future__ import annotations

import pytest
import yaml

from uav_rl_ros.learner.config import ConfigError, TrainConfig
from uav_rl_ros.loaders import format_bytes, load_yaml, parse_problem, too_big


@pytest.mark.parametrize("text,value", [("1e-3", 1e-3), ("1E5", 1e5), ("-2.5e+2", -250.0), (".5", 0.5),
                                        ("3.", 3.0), ("1.0e+12", 1e12), ("7", 7), ("1_000", 1000),
                                        (".inf", float("inf")), ("'1e-3'", "1e-3"), ("1e", "1e"),
                                        ("e5", "e5"), ("true", True)])
def test_yaml_1_2_numbers(text, value):
    assert load_yaml(f"x: {text}\n") == {"x": value}


def test_a_key_given_twice_is_refused_naming_it_and_its_line():
    """PyYAML keeps the last of two equal keys; a scenario with `horizon` twice ran on one
    of them without a word."""
    for text, line in [("horizon: 50\nhorizon: 60\n", 2), ("users:\n  count: 3\n  count: 4\n", 3)]:
        with pytest.raises(yaml.YAMLError) as exc:
            load_yaml(text)
        assert parse_problem(exc.value).startswith(f"found duplicate key '{text.split()[-2][:-1]}' "
                                                   f"at line {line}")
    base = "a: &a {x: 1, y: 2}\nb:\n  <<: *a\n  x: 3\n"     # a merge is overridden by design
    assert load_yaml(base)["b"] == {"x": 3, "y": 2}


def test_the_loader_leaves_pyyaml_alone():
    load_yaml("x: 1e-3\n")
    assert yaml.safe_load("x: 1e-3\n") == {"x": "1e-3"}


def test_train_config_reads_1e_minus_3_as_a_number(tmp_path):
    p = tmp_path / "c.yaml"
    p.write_text("actor_lr: 1e-4\ncritic_lr: 3E-4\n")
    cfg = TrainConfig.from_yaml(p)
    assert cfg.actor_lr == 1e-4 and cfg.critic_lr == 3e-4
    p.write_text("actor_lr: '1e-4'\n")          # a quoted string is a string, and refused
    with pytest.raises(ConfigError, match="actor_lr"):
        TrainConfig.from_yaml(p)


def test_a_buffer_that_cannot_fit_is_refused_naming_the_field_and_the_memory(tmp_path):
    p = tmp_path / "c.yaml"
    p.write_text("buffer_size: 100000000000\n")
    with pytest.raises(ConfigError) as exc:
        TrainConfig.from_yaml(p)
    msg = str(exc.value)
    assert "'buffer_size'" in msg and "TiB of memory" in msg and "\n" not in msg
    assert TrainConfig().buffer_bytes(15) < 1 << 30


def test_memory_helpers():
    assert format_bytes(1536) == "1.5 KiB" and format_bytes(10) == "10 B"
    assert too_big(10, limit=100) is None
    assert too_big(3 << 30, limit=1 << 30) == "needs 3 GiB of memory, more than the 1 GiB allowed here"
