"""PPO throughput: env steps/s of a short training run on cube_rotation (``full`` tactile) with the paper's
settings (24 envs × 128 steps, minibatch 768, 10 epochs), today's path beside the new one, in one run.

    .venv/bin/python benchmarks/ppo.py                  # 1 rollout + 1 update per path (3,072 steps each)
    .venv/bin/python benchmarks/ppo.py --rollouts=2 --paths=before,after

Paths (all on the CPU, ``--paths`` picks and orders them):

* ``before``: the code as of issue 13: ``SubprocVecEnv`` (one process per env), PointNet 3→32→64→128 pooled
  and projected to 160, masked max by filling the (B, N, C) features, float32;
* ``dup``: ``WorkerVecEnv`` (one process per CPU), PointNet 3→32→64→64 projected to 256 (the paper's
  ~11 % encoder share), masked max by duplicating a valid point, autograd through every point, precision
  ``auto`` (bf16 only where native): the first round of this work;
* ``after``: ``dup`` with the max's winners found without autograd in cache-sized chunks and only the winners
  (one point per channel and cloud) run with autograd: the same values and gradients;
* ``after-bf16``: ``after`` with bfloat16 autocast forced (on a CPU without native bf16 it is emulated);
* ``after-dummy``: ``after`` with every env in the learner process (what the vectorisation buys).

``target_kl`` is off here so every path runs all 10 epochs (with it on, early stopping would make the update
length depend on the path). A second table times the update alone (``evaluate_actions`` + backward + Adam on one
fixed 768-sample minibatch) for each network and precision, torch threads 1 and 2. Ratios are to ``before``
measured in the same run; on a shared machine only the ratios mean anything — the load is printed.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import torch  # noqa: E402
from stable_baselines3.common.callbacks import BaseCallback  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from vibeact.policy import pointnet  # noqa: E402
from vibeact.policy.ppo import PolicyArch, PPOConfig, make_ppo  # noqa: E402
from vibeact.policy.precision import cpu_bf16_flags, resolve_precision  # noqa: E402
from vibeact.policy.training import make_vec_env  # noqa: E402

ENV_ID = "vibeact/CubeRotation-v0"
#: the widths before issue 13 (pointnet 3→32→64→128 → 160, proprio 128→128)
BEFORE_ARCH = PolicyArch(pointnet_dims=[32, 64, 128], pointnet_out=160, proprio_dims=[128, 128])
PATHS = {  # name: (arch, vec, precision, PointNet forward)
    "before": (BEFORE_ARCH, "subproc", "fp32", "fill"),
    "dup": (PolicyArch(), "workers", "auto", "dup"),
    "after": (PolicyArch(), "workers", "auto", "winners"),
    "after-bf16": (PolicyArch(), "workers", "bf16", "winners"),
    "after-fp32": (PolicyArch(), "workers", "fp32", "winners"),
    "after-dummy": (PolicyArch(), "dummy", "auto", "winners"),
}
_new_forward = pointnet.PointNet.forward


def _fill_masked_forward(self: pointnet.PointNet, points: torch.Tensor) -> torch.Tensor:
    """The PointNet forward before issue 13: -inf written into the (B, N, C) features of missing points."""
    valid = points.abs().sum(dim=-1) > 0
    feats = self.point_mlp(points).masked_fill(~valid.unsqueeze(-1), float("-inf"))
    pooled = feats.max(dim=1).values
    return self.project(torch.where(valid.any(dim=1, keepdim=True), pooled, torch.zeros_like(pooled)))


def _dup_full_forward(self: pointnet.PointNet, points: torch.Tensor) -> torch.Tensor:
    """The first round's forward: missing points duplicated, autograd through every point."""
    valid = points.abs().sum(dim=-1) > 0
    first = valid.to(torch.uint8).argmax(dim=1)
    anchor = points[torch.arange(points.shape[0]), first].unsqueeze(1)
    pooled = self.point_mlp(torch.where(valid.unsqueeze(-1), points, anchor)).amax(dim=1)
    return self.project(torch.where(valid.any(dim=1, keepdim=True), pooled, torch.zeros_like(pooled)))


FORWARDS = {"fill": _fill_masked_forward, "dup": _dup_full_forward, "winners": _new_forward}


def _use_forward(kind: str) -> None:
    pointnet.PointNet.forward = FORWARDS[kind]


class _Clock(BaseCallback):
    """Wall time of each rollout (collection) and each update (the time between rollouts)."""

    def __init__(self):
        super().__init__()
        self.collect: list[float] = []
        self.update: list[float] = []

    def _on_rollout_start(self) -> None:
        now = time.perf_counter()
        if hasattr(self, "_end"):
            self.update.append(now - self._end)
        self._start = now

    def _on_rollout_end(self) -> None:
        self._end = time.perf_counter()
        self.collect.append(self._end - self._start)

    def _on_training_end(self) -> None:
        self.update.append(time.perf_counter() - self._end)

    def _on_step(self) -> bool:
        return True


def bench_training(name: str, rollouts: int, threads: int) -> dict:
    arch, vec, precision, forward = PATHS[name]
    _use_forward(forward)
    torch.set_num_threads(threads)
    cfg = PPOConfig(target_kl=None, policy=arch)
    venv = make_vec_env(ENV_ID, "full", cfg.n_envs, vec=vec)
    try:
        model = make_ppo(venv, cfg, seed=0, device="cpu", precision=precision)
        clock = _Clock()
        steps = rollouts * cfg.n_envs * cfg.n_steps
        model.learn(total_timesteps=steps, callback=clock)
    finally:
        venv.close()
        _use_forward("winners")
    collect, update = sum(clock.collect), sum(clock.update)
    return {"path": name, "vec": vec, "precision": model.policy.features_extractor.precision, "steps": steps,
            "collect_s": collect, "update_s": update, "sps": steps / (collect + update)}


def bench_update(arch: PolicyArch, precision: str, forward: str, threads: int, reps: int) -> float:
    """Seconds per minibatch step (forward, backward, Adam) on a fixed 768-sample minibatch of cube_rotation
    shaped observations (16-D action), with ~10 % missing points."""
    from vibeact.policy.ppo import build_policy

    _use_forward(forward)
    torch.set_num_threads(threads)
    torch.manual_seed(0)
    policy = build_policy(16, 12, arch)
    policy.features_extractor.precision = resolve_precision(precision, "cpu")
    rng = np.random.default_rng(0)
    obs = {k: torch.as_tensor(rng.uniform(-1, 1, (768, *s.shape)).astype(np.float32))
           for k, s in policy.observation_space.items()}
    obs["point_cloud"][:, -26:] = 0.0
    actions = torch.as_tensor(rng.uniform(-1, 1, (768, 16)).astype(np.float32))
    opt = torch.optim.Adam(policy.parameters(), lr=3e-4)
    try:
        times = []
        for _ in range(reps + 1):  # the first one warms up
            t0 = time.perf_counter()
            values, log_prob, entropy = policy.evaluate_actions(obs, actions)
            loss = -log_prob.mean() + 0.5 * values.pow(2).mean() - 0.01 * entropy.mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
            times.append(time.perf_counter() - t0)
    finally:
        _use_forward("winners")
    return float(np.median(times[1:]))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--paths", default="before,dup,after")
    ap.add_argument("--rollouts", type=int, default=1, help="rollouts (3,072 steps each) per path")
    ap.add_argument("--threads", type=int, default=2, help="torch threads in the learner for the training rows")
    ap.add_argument("--update_reps", type=int, default=5, help="minibatch steps timed per update row (0: skip)")
    ap.add_argument("--no_training", action="store_true")
    args = ap.parse_args()
    load = os.getloadavg() if hasattr(os, "getloadavg") else (float("nan"),) * 3
    print(f"cpus {os.cpu_count()}, load average {load[0]:.1f} {load[1]:.1f} {load[2]:.1f} (shared machine: "
          f"compare ratios only); native bf16 flags: {', '.join(cpu_bf16_flags()) or 'none'} → auto = "
          f"{resolve_precision('auto', 'cpu')}; torch {torch.__version__}")
    if args.update_reps:
        print(f"\nupdate only: one 768-sample minibatch (forward + backward + Adam), median of {args.update_reps}")
        print(f"{'network':<28} {'precision':>9} {'threads':>7} {'ms':>9} {'speed-up':>9}")
        base = None
        before = ("before (128→160, fill mask)", BEFORE_ARCH, "fill")
        dup = ("dup (64→256, dup mask)", PolicyArch(), "dup")
        after = ("after (dup + winners)", PolicyArch(), "winners")
        rows = [(before, "fp32", 1), (before, "fp32", 2), (dup, "fp32", 1), (dup, "fp32", 2), (after, "fp32", 1),
                (after, "fp32", 2), (after, "bf16", 1)]
        for (label, arch, forward), precision, threads in rows:
            s = bench_update(arch, precision, forward, threads, args.update_reps)
            base = base or s
            print(f"{label:<28} {precision:>9} {threads:>7} {s * 1e3:9.1f} {base / s:8.2f}x", flush=True)
    if args.no_training:
        return
    print(f"\ntraining: cube_rotation/full, 24 envs × 128 steps, minibatch 768, 10 epochs, {args.rollouts} "
          f"rollout(s) per path, {args.threads} torch thread(s) in the learner")
    print(f"{'path':<12} {'vec':>8} {'precision':>9} {'steps':>6} {'collect s':>9} {'update s':>9} {'steps/s':>8} "
          f"{'ratio':>6}")
    base = None
    for name in args.paths.split(","):
        r = bench_training(name, args.rollouts, args.threads)
        base = base or r["sps"]
        print(f"{r['path']:<12} {r['vec']:>8} {r['precision']:>9} {r['steps']:>6} {r['collect_s']:9.1f} "
              f"{r['update_s']:9.1f} {r['sps']:8.1f} {r['sps'] / base:5.2f}x", flush=True)
    load = os.getloadavg() if hasattr(os, "getloadavg") else (float("nan"),) * 3
    print(f"load average at the end {load[0]:.1f} {load[1]:.1f} {load[2]:.1f}")


if __name__ == "__main__":
    main()
