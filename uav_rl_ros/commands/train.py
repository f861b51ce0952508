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

"""`uav-rl train`: the training entry point."""
from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

from .common import (CliError, Subcommand, existing_file, out_dir, positive_float, positive_int,
                     seed_int)


def _add(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", required=True, type=existing_file,
                   help="training YAML (config/train_default.yaml, config/train_paper.yaml)")
    p.add_argument("--out", required=True, type=out_dir,
                   help="run directory: checkpoint, policy, learning curve; re-run to resume")
    p.add_argument("--episodes", type=positive_int,
                   help="override the config's episode budget (flown num_envs at a time, so "
                        "rounded up to a multiple of num_envs)")
    p.add_argument("--time-budget", type=positive_float, metavar="MINUTES",
                   help="stop after this many minutes of training in this run (a resumed "
                        "run gets them on top of what it had)")
    p.add_argument("--seed", type=seed_int, help="override the config's seed")
    p.add_argument("--from-logs", metavar="DIR",
                   help="pre-fill the replay buffer from MCAP tracking runs in DIR")
    p.add_argument("--fresh", action="store_true", help="ignore an existing checkpoint in --out")


def _run(args: argparse.Namespace) -> int:
    from ..learner.checkpoint import CheckpointError
    from ..learner.config import ConfigError, TrainConfig
    from ..learner.train import Trainer

    try:
        cfg = TrainConfig.from_yaml(args.config)
        over = {}
        if args.episodes is not None:
            over["episodes"] = args.episodes
        if args.time_budget is not None:
            over["time_budget_min"] = float(args.time_budget)
        if args.seed is not None:
            over["seed"] = args.seed
        cfg = replace(cfg, **over).validate()
        quiet = not sys.stderr.isatty()
        trainer = Trainer(cfg, args.out,
                          log=(lambda m: print(m, file=sys.stderr)) if quiet else (lambda m: None))
        for m in trainer.notices:
            print(f"uav-rl train: {m}", file=sys.stderr)
        if args.from_logs:
            from ..learner.logs import fill_buffer_from_logs
            n = fill_buffer_from_logs(trainer, args.from_logs)
            print(f"replay buffer: {n} transitions from {args.from_logs}", file=sys.stderr)
        row = trainer.train(resume=not args.fresh)
    except (ConfigError, CheckpointError) as e:
        raise CliError(str(e)) from None
    out = Path(args.out)
    this_run = row['wall_s'] - trainer.start_wall_s
    resumed = ""
    if trainer.start_wall_s > 0:
        # A run that had reached its budget trains nothing more ("-0 s" read as a bug).
        # Judged by the episodes, not the seconds: a tiny run trains 32 episodes in 0.4 s.
        resumed = (f" ({this_run:.{0 if this_run >= 10 else 1}f} s this run)"
                   if row['episodes'] > trainer.start_episodes
                   else " (already complete: nothing more to train)")
    print(f"trained {row['episodes']} episodes, {row['updates']} updates, "
          f"{row['wall_s']:.0f} s of training in all{resumed}; "
          f"validation ratio {row['val_mean_ratio']:.4f} (p05 {row['val_p05_ratio']:.4f})")
    at = trainer.best_at
    if at:
        first = at.get("updates", 0) <= trainer.cfg.critic_warmup
        print(f"kept: the policy of episode {at.get('episodes')} ({at.get('updates')} updates), "
              f"validation score {trainer.best_val:.6g}"
              + (" -- the initial policy: no learned one scored higher" if first else ""))
    print(f"policy: {out / 'policy.safetensors'}   curve: {out / 'curve.csv'}")
    return 0


COMMAND = Subcommand(
    "train",
    help="train the DPG policy (resumable)",
    description=(
        "Train the DPG agent of Algorithm 1 with the given configuration. Checkpoints go to --out "
        "atomically; running the same command again resumes from the last one. The learning curve "
        "(episodes, return, ratio to the optimum on a fixed validation set) is written to "
        "--out/curve.csv and curve.json."),
    example="uav-rl train --config config/train_default.yaml --out runs/default --time-budget 10\n"
            "uav-rl train --config config/train_paper.yaml --out runs/paper --episodes 10000",
    add_arguments=_add,
    run=_run,
)
COMMANDS = (COMMAND,)
