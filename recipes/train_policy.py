"""Train a PPO policy in simulation on one task and tactile variant (the paper's settings by default).

    # 24 envs × 128 steps, minibatch 768, 10 epochs, lr 3e-4, γ 0.99, λ 0.95, clip 0.2, 5M steps
    python recipes/train_policy.py --task=cube_rotation --tactile=full --seed=0

    # a smaller machine: fewer envs and steps (the minibatch is capped at one rollout)
    python recipes/train_policy.py --task=peg_climb --tactile=none --seed=1 --n_envs=8 --total_steps=200000

    # continue an interrupted run from its last.zip
    python recipes/train_policy.py --task=cube_rotation --tactile=full --seed=0 --resume=true

Writes to ``--output_dir`` (default ``outputs/policies/<task>/<tactile>/seed<k>``): ``eval.csv`` (timesteps,
mean return, success rate, drop rate every ``--eval_every`` steps), ``train.csv`` (the training episodes' mean
return per rollout), ``updates.csv`` (per PPO update: KL, clip fraction, entropy, action std, explained variance,
losses), ``last.zip`` (also every ``--checkpoint_every`` steps; written atomically, so a killed run
resumes from it and drops the log rows that came after it), ``best.zip`` (SB3 zips, loaded with
``vibeact.policy.ppo.load_ppo``) and ``learning_curve.png``. Every PPO setting is a flag (``--n_steps``,
``--batch_size``, ``--learning_rate``, …; the network widths under ``--policy.*``). ``--env_id`` overrides the
task's env (tests, custom envs; ``module:Id`` imports the module first).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import draccus
import torch
from stable_baselines3.common.callbacks import BaseCallback

from vibeact.envs import env_id
from vibeact.policy.ppo import TACTILE_VARIANTS, PPOConfig, count_parameters, load_ppo, make_ppo
from vibeact.policy.training import PeriodicEval, ProgressBar, make_env, make_vec_env


@dataclass
class TrainPolicyConfig(PPOConfig):
    task: str = "cube_rotation"
    #: none | onset | onset+slip | full | dense | dense+smoother
    tactile: str = "full"
    seed: int = 0
    #: override the task's gymnasium id
    env_id: str | None = None
    #: workers (one process per CPU, each stepping its share of the envs) | subproc (one process per env) |
    #: dummy (in this process; always used for a single env)
    vec: str = "workers"
    #: auto | cpu | cuda
    device: str = "auto"
    #: auto (bf16 where the device computes it natively, else fp32) | fp32 | bf16
    precision: str = "auto"
    #: torch threads in the learner (0: torch's default, one per core); on a loaded CPU 1 is faster
    torch_threads: int = 0
    #: default outputs/policies/<task>/<tactile>/seed<k>
    output_dir: str | None = None
    #: evaluate every this many env steps (0: only at the end)
    eval_every: int = 100_000
    eval_episodes: int = 10
    #: also save last.zip every this many env steps between evaluations (0: only at evaluations)
    checkpoint_every: int = 24_576
    #: continue from <output_dir>/last.zip
    resume: bool = False
    progress: bool = True
    verbose: int = 0


def main(argv: list[str] | None = None):
    return train(draccus.parse(TrainPolicyConfig, args=argv))


def train(cfg: TrainPolicyConfig, callbacks: Sequence[BaseCallback] = ()) -> PeriodicEval:
    """One run; ``callbacks`` run after the periodic evaluation (recipes/sweep.py reports it to Ray Tune)."""
    if cfg.tactile not in TACTILE_VARIANTS:
        raise ValueError(f"--tactile={cfg.tactile!r} is not a variant; expected one of {list(TACTILE_VARIANTS)}")
    gym_id = cfg.env_id or env_id(cfg.task)
    if cfg.torch_threads > 0:
        torch.set_num_threads(cfg.torch_threads)
    out = Path(cfg.output_dir or f"outputs/policies/{cfg.task}/{cfg.tactile}/seed{cfg.seed}")
    out.mkdir(parents=True, exist_ok=True)
    device = "cuda" if cfg.device == "auto" and torch.cuda.is_available() else ("cpu" if cfg.device == "auto" else
                                                                                 cfg.device)

    # 1. environments: n_envs training copies, one evaluation copy in this process
    venv = make_vec_env(gym_id, cfg.tactile, cfg.n_envs, vec=cfg.vec)
    eval_env = make_env(gym_id, cfg.tactile)

    # 2. PPO with our policy (fresh, or continued from last.zip)
    last = out / "last.zip"
    if cfg.resume and last.exists():
        model = load_ppo(last, env=venv, device=device, precision=cfg.precision)
        print(f"resuming {last} at {model.num_timesteps:,d} steps")
    else:
        if cfg.resume:
            print(f"--resume: no {last} yet, starting fresh")
        elif (out / "eval.csv").exists():
            (out / "eval.csv").unlink()  # a fresh run starts a fresh log
        model = make_ppo(venv, cfg, seed=cfg.seed, device=device, verbose=cfg.verbose, precision=cfg.precision)
    counts = count_parameters(model)
    print(f"{cfg.task} / {cfg.tactile} / seed {cfg.seed}: {gym_id}, {cfg.n_envs} envs × {cfg.n_steps} steps, "
          f"minibatch {model.batch_size}, {cfg.total_steps:,d} steps, {counts['total']:,d} parameters, "
          f"device {model.device}, {model.policy.features_extractor.precision} → {out}")

    # 3. learn, with a progress bar and the periodic evaluation (eval.csv, last/best.zip, learning curve)
    evaluator = PeriodicEval(eval_env, out, cfg.eval_every, cfg.eval_episodes, config=cfg,
                             seed=10_000 + 1_000 * cfg.seed, title=f"{cfg.task} · {cfg.tactile} · seed {cfg.seed}",
                             checkpoint_every=cfg.checkpoint_every)
    callbacks = [evaluator, *callbacks] + ([ProgressBar(cfg.total_steps, desc=f"{cfg.task}/{cfg.tactile}")]
                                           if cfg.progress else [])
    remaining = max(cfg.total_steps - model.num_timesteps, 0)
    t0 = time.perf_counter()
    model.learn(total_timesteps=remaining, callback=callbacks, reset_num_timesteps=False)
    wall = time.perf_counter() - t0
    venv.close()
    eval_env.close()

    # 4. summary
    print(f"\n{'timesteps':>10}  {'return':>10}  {'success':>8}  {'drop':>6}")
    for t, s in evaluator.history:
        print(f"{t:>10,d}  {s.mean_return:>10.2f}  {s.success_rate:>8.0%}  {s.drop_rate:>6.0%}")
    print(f"{remaining:,d} steps in {wall:.0f} s ({remaining / max(wall, 1e-9):.0f} steps/s); "
          f"best.zip, last.zip, eval.csv and learning_curve.png in {out}")
    return evaluator


if __name__ == "__main__":
    from vibeact.cli import run_recipe

    raise SystemExit(run_recipe(main))
