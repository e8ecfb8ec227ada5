"""Training plumbing for the policy recipes: vectorised envs, a tqdm progress bar and the periodic
evaluation that writes ``eval.csv``, ``best.zip``, ``last.zip`` and the learning curve.
"""

from __future__ import annotations

import importlib
import math
import os
from collections.abc import Callable
from pathlib import Path

import gymnasium as gym
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecEnv, VecMonitor
from tqdm.auto import tqdm

from vibeact.policy.evaluate import EvalStats, append_eval_row, evaluate, plot_learning_curve, read_eval_csv
from vibeact.policy.ppo import PPOConfig, save_ppo
from vibeact.policy.vec_env import WorkerVecEnv


def import_envs(env_id: str) -> None:
    """Import ``vibeact.envs`` (which registers the tasks) for a ``vibeact/…`` id that is not registered yet.

    Other ids are left to gymnasium (``"module:Id"`` imports its module first)."""
    if env_id.startswith("vibeact/") and env_id not in gym.registry:
        importlib.import_module("vibeact.envs")


def make_env(env_id: str, tactile: str, **env_kwargs) -> gym.Env:
    """``gym.make(env_id, tactile=tactile, **env_kwargs)`` after registering the vibeact tasks."""
    import_envs(env_id)
    return gym.make(env_id, tactile=tactile, **env_kwargs)


def _env_fn(env_id: str, tactile: str, env_kwargs: dict) -> Callable[[], gym.Env]:
    def thunk() -> gym.Env:
        return make_env(env_id, tactile, **env_kwargs)

    return thunk


VEC_KINDS = ("workers", "subproc", "dummy")


def make_vec_env(env_id: str, tactile: str, n_envs: int, vec: str = "workers", **env_kwargs) -> VecEnv:
    """``n_envs`` copies with episode statistics (``VecMonitor``): ``vec="workers"`` one process per CPU, each
    stepping its slice of the envs (:class:`~vibeact.policy.vec_env.WorkerVecEnv`), ``"subproc"`` SB3's
    ``SubprocVecEnv`` (one process per env), ``"dummy"`` all in this process (also used for a single env).
    Seeding is left to PPO (``env.seed(seed)`` → ``seed + i``)."""
    if vec not in VEC_KINDS:
        raise ValueError(f"vec must be one of {VEC_KINDS}, got {vec!r}")
    fns = [_env_fn(env_id, tactile, env_kwargs) for _ in range(n_envs)]
    if n_envs == 1 or vec == "dummy":
        venv = DummyVecEnv(fns)
    else:
        venv = WorkerVecEnv(fns) if vec == "workers" else SubprocVecEnv(fns)
    return VecMonitor(venv, info_keywords=())


class ProgressBar(BaseCallback):
    """A tqdm bar over environment steps (SB3's own ``progress_bar=True`` needs rich)."""

    def __init__(self, total_steps: int, desc: str = "ppo"):
        super().__init__()
        self.total_steps = total_steps
        self.desc = desc
        self.bar: tqdm | None = None

    def _on_training_start(self) -> None:
        self.bar = tqdm(total=self.total_steps, initial=min(self.num_timesteps, self.total_steps), desc=self.desc,
                        unit="step", dynamic_ncols=True)
        self._shown = self.num_timesteps

    def _on_step(self) -> bool:
        self.bar.update(self.num_timesteps - self._shown)
        self._shown = self.num_timesteps
        return True

    def _on_rollout_end(self) -> None:
        ep = self.model.ep_info_buffer
        if ep:
            self.bar.set_postfix(ep_return=f"{sum(e['r'] for e in ep) / len(ep):.2f}", refresh=False)

    def _on_training_end(self) -> None:
        self.bar.close()


#: the per-update statistics of ``updates.csv`` (SB3's ``train/*`` records)
UPDATE_COLUMNS = ("n_updates", "approx_kl", "clip_fraction", "entropy_loss", "std", "explained_variance",
                  "value_loss", "policy_gradient_loss")


class PeriodicEval(BaseCallback):
    """Every ``eval_every`` steps (and at the end): evaluate on ``eval_env``, append to ``eval.csv``, save
    ``last.zip`` and, on a new best (success rate, then mean return), ``best.zip``; redraw the curve."""

    def __init__(self, eval_env: gym.Env, output_dir: str | Path, eval_every: int, episodes: int,
                 config: PPOConfig | None = None, seed: int = 10_000, title: str = "", checkpoint_every: int = 0):
        super().__init__()
        #: also save ``last.zip`` every this many steps between evaluations (0: only at evaluations), so a
        #: killed run resumes close to where it stopped
        self.checkpoint_every = checkpoint_every
        self.train_csv = Path(output_dir) / "train.csv"
        self.updates_csv = Path(output_dir) / "updates.csv"
        self._logged_update = -1
        self.eval_env = eval_env
        self.dir = Path(output_dir)
        self.eval_every = eval_every
        self.episodes = episodes
        self.config = config
        self.seed = seed
        self.title = title
        self.csv = self.dir / "eval.csv"
        self.best: tuple[float, float] = (-math.inf, -math.inf)
        self.last_eval = -1
        self.history: list[tuple[int, EvalStats]] = []

    def _on_training_start(self) -> None:
        # a resumed run continues from last.zip: rows logged after that checkpoint belong to lost training
        truncate_csv(self.csv, self.num_timesteps)
        truncate_csv(self.train_csv, self.num_timesteps)
        # by update count: a checkpoint saved at a rollout's end precedes that rollout's update, which the
        # resumed run never makes (it collects a fresh rollout), so its row goes even at the checkpoint's step
        truncate_csv(self.updates_csv, self.model._n_updates, column="n_updates")
        self._logged_update = self.num_timesteps
        self._next_ckpt = self._after(self.checkpoint_every)
        if self.csv.exists():  # resumed run: keep the best score and the eval schedule
            rows = read_eval_csv(self.csv)
            for r in rows:
                s = EvalStats(r["mean_return"], r["std_return"], r["success_rate"], r["drop_rate"], r["episodes"])
                self.best = max(self.best, s.score())
            if rows:
                self.last_eval = rows[-1]["timesteps"]
        self._next = (self.num_timesteps // self.eval_every + 1) * self.eval_every if self.eval_every > 0 else None

    def _on_step(self) -> bool:
        return True

    def _after(self, every: int) -> int | None:
        return (self.num_timesteps // every + 1) * every if every > 0 else None

    def _on_rollout_end(self) -> None:
        self.log_update(self.num_timesteps - self.model.n_steps * self.model.n_envs)
        self.log_rollout()
        if self._next is not None and self.num_timesteps >= self._next:
            self.run_eval()
            self._next = (self.num_timesteps // self.eval_every + 1) * self.eval_every
            self._next_ckpt = self._after(self.checkpoint_every)
        elif self._next_ckpt is not None and self.num_timesteps >= self._next_ckpt:
            save_ppo(self.model, self.dir / "last.zip", self.config)
            self._next_ckpt = self._after(self.checkpoint_every)

    def log_rollout(self) -> None:
        """One ``train.csv`` row per rollout: the training episodes' mean return and length over SB3's window
        of the last 100 finished episodes (the fine learning curve between evaluations)."""
        ep = list(self.model.ep_info_buffer or [])
        new = not self.train_csv.exists()
        with self.train_csv.open("a", newline="") as f:
            if new:
                f.write("timesteps,episodes,mean_return,mean_length\n")
            ret = sum(e["r"] for e in ep) / len(ep) if ep else math.nan
            length = sum(e["l"] for e in ep) / len(ep) if ep else math.nan
            f.write(f"{self.num_timesteps},{len(ep)},{ret:.6g},{length:.6g}\n")

    def log_update(self, timesteps: int) -> None:
        """One ``updates.csv`` row per PPO update, at the step count it ran at (the end of the rollout it
        learnt from): what SB3's ``train()`` recorded (KL, clip fraction, entropy, action std, explained
        variance, losses, updates so far). They are still in the logger at the next rollout's end (SB3 dumps
        them before the next update) and at the end of training."""
        values = self.model.logger.name_to_value
        if timesteps <= self._logged_update or "train/approx_kl" not in values:
            return
        self._logged_update = timesteps
        new = not self.updates_csv.exists()
        with self.updates_csv.open("a", newline="") as f:
            if new:
                f.write("timesteps," + ",".join(UPDATE_COLUMNS) + "\n")
            f.write(f"{timesteps},{int(values['train/n_updates'])}," + ",".join(
                f"{float(values.get('train/' + k, math.nan)):.6g}" for k in UPDATE_COLUMNS[1:]) + "\n")

    def _on_training_end(self) -> None:
        self.log_update(self.num_timesteps)
        if self.num_timesteps != self.last_eval:
            self.run_eval()

    def run_eval(self) -> EvalStats:
        stats = evaluate(self.model, self.eval_env, self.episodes, seed=self.seed)
        self.last_eval = self.num_timesteps
        self.history.append((self.num_timesteps, stats))
        append_eval_row(self.csv, self.num_timesteps, stats)
        save_ppo(self.model, self.dir / "last.zip", self.config)
        if stats.score() > self.best:
            self.best = stats.score()
            save_ppo(self.model, self.dir / "best.zip", self.config)
        plot_learning_curve(self.csv, self.dir / "learning_curve.png", self.title)
        self.logger.record("eval/mean_return", stats.mean_return)
        self.logger.record("eval/success_rate", stats.success_rate)
        self.logger.record("eval/drop_rate", stats.drop_rate)
        tqdm.write(f"[eval @ {self.num_timesteps:,d}] return {stats.mean_return:.2f} ± {stats.std_return:.2f}  "
                   f"success {stats.success_rate:.0%}  drop {stats.drop_rate:.0%}  ({stats.episodes} episodes)")
        return stats


def truncate_csv(path: Path, max_value: int, column: str = "timesteps") -> None:
    """Drop the rows of a log whose ``column`` exceeds ``max_value`` (atomic rewrite; no-op when none)."""
    if not path.exists():
        return
    lines = path.read_text().splitlines(keepends=True)
    if not lines:
        return
    col = lines[0].rstrip("\n").split(",").index(column)
    keep = [lines[0]] + [ln for ln in lines[1:] if ln.strip() and int(float(ln.split(",")[col])) <= max_value]
    if len(keep) == len(lines):
        return
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    tmp.write_text("".join(keep))
    os.replace(tmp, path)
