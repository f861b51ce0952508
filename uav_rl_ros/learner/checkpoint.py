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

"""Checkpoints: safetensors (never pickle), written atomically, self-describing.

A checkpoint holds the networks (and, for resuming, optimiser moments and
counters); its metadata carries a format tag and version, the TrainConfig and the
state size, so a foreign, truncated, corrupt or mismatched file is refused with one
line instead of being half-loaded.
"""
from __future__ import annotations

import json
import os
from pathlib import Path

import torch
from safetensors import SafetensorError
from safetensors.torch import load as st_load
from safetensors.torch import save as st_save

from .config import ConfigError, TrainConfig

FORMAT = "uav_rl_ros.dpg"
FORMAT_VERSION = 1


class CheckpointError(ValueError):
    """A checkpoint that cannot be used; the message is one line naming the file."""


def atomic_write(path: Path, data: bytes) -> None:
    """Write-then-rename in the same directory with fsyncs: readers see old or new, never half."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(tmp, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
    try:
        fd = os.open(path.parent, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
    except OSError:
        pass


def _optimizer_tensors(prefix: str, opt: torch.optim.Optimizer) -> dict:
    out = {}
    for i, st in opt.state_dict()["state"].items():
        for k, v in st.items():
            out[f"{prefix}.{i}.{k}"] = torch.as_tensor(v).detach().clone().contiguous()
    return out


def _load_optimizer(prefix: str, opt: torch.optim.Optimizer, tensors: dict) -> None:
    sd = opt.state_dict()
    state: dict = {}
    for key, v in tensors.items():
        if key.startswith(prefix + "."):
            _, i, k = key.split(".", 2)
            state.setdefault(int(i), {})[k] = v
    sd["state"] = state
    opt.load_state_dict(sd)


def save_checkpoint(path, agent, progress: dict, full: bool = True) -> None:
    """`full` adds critics, targets and optimiser moments (for resuming); else just the policy."""
    sd = agent.state_dict()
    tensors = {f"agent.{k}": v.detach().contiguous() for k, v in sd.items()
               if full or k.startswith(("actor.", "feature."))}
    if full:
        tensors.update(_optimizer_tensors("actor_opt", agent.actor_opt))
        tensors.update(_optimizer_tensors("critic_opt", agent.critic_opt))
    meta = {"format": FORMAT, "format_version": str(FORMAT_VERSION),
            "kind": "full" if full else "policy",
            "config": json.dumps(agent.cfg.to_dict()), "state_dim": str(agent.state_dim),
            "progress": json.dumps(progress)}
    atomic_write(Path(path), st_save(tensors, metadata=meta))


def read_checkpoint(path) -> tuple[dict, dict]:
    """(tensors, metadata) after checking that this is one of our checkpoints."""
    p = Path(path)
    if not p.is_file():
        why = ('is a directory, not a file' if p.is_dir()
               else 'not a regular file' if p.exists() else 'not found')
        raise CheckpointError(f"checkpoint {str(p)!r}: {why}")
    try:
        data = p.read_bytes()
        tensors = st_load(data)
        header_len = int.from_bytes(data[:8], "little")
        meta = json.loads(data[8:8 + header_len]).get("__metadata__", {}) or {}
    except (SafetensorError, ValueError, OSError, RuntimeError, UnicodeDecodeError) as e:
        first = (str(e).splitlines() or [type(e).__name__])[0]
        raise CheckpointError(
            f"checkpoint {str(p)!r}: not a readable safetensors file ({first})") from None
    if meta.get("format") != FORMAT:
        raise CheckpointError(f"checkpoint {str(p)!r}: not a uav_rl_ros DPG checkpoint "
                              f"(format {meta.get('format')!r})")
    if meta.get("format_version") != str(FORMAT_VERSION):
        raise CheckpointError(f"checkpoint {str(p)!r}: "
                              f"format version {meta.get('format_version')!r}, "
                              f"this build reads {FORMAT_VERSION}")
    return tensors, meta


def checkpoint_config(meta: dict, path) -> tuple[TrainConfig, int, dict]:
    try:
        cfg = TrainConfig.from_dict(json.loads(meta["config"]))
        state_dim = int(meta["state_dim"])
        progress = json.loads(meta.get("progress", "{}"))
        if not 1 <= state_dim <= 1_000_000:
            raise ValueError(f"state_dim {state_dim} out of range")
        if not isinstance(progress, dict):
            raise ValueError("progress is not a mapping")
    except (KeyError, ValueError, TypeError, ConfigError, RecursionError) as e:
        raise CheckpointError(f"checkpoint {str(path)!r}: damaged metadata ({e})") from None
    return cfg, state_dim, progress


def load_into(agent, tensors: dict, path, full: bool = True) -> None:
    """Copy tensors into `agent`; any missing or mis-shaped tensor is a CheckpointError."""
    sd = agent.state_dict()
    want = {k for k in sd if full or k.startswith(("actor.", "feature."))}
    have = {k[len("agent."):] for k in tensors if k.startswith("agent.")}
    missing = sorted(want - have)
    if missing:
        raise CheckpointError(f"checkpoint {str(path)!r}: missing tensor {missing[0]!r} "
                              f"(config mismatch?)")
    for k in want:
        v = tensors["agent." + k]
        if v.shape != sd[k].shape:
            raise CheckpointError(f"checkpoint {str(path)!r}: tensor {k!r} "
                                  f"has shape {tuple(v.shape)}, expected {tuple(sd[k].shape)}")
        if not torch.isfinite(v).all():
            raise CheckpointError(
                f"checkpoint {str(path)!r}: tensor {k!r} holds non-finite values")
    agent.load_state_dict({k: tensors["agent." + k] for k in want}, strict=False)
    if full:
        try:
            _load_optimizer("actor_opt", agent.actor_opt, tensors)
            _load_optimizer("critic_opt", agent.critic_opt, tensors)
        except (ValueError, KeyError, RuntimeError) as e:
            raise CheckpointError(
                f"checkpoint {str(path)!r}: optimiser state does not fit ({e})") from None
