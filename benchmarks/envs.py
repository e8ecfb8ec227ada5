"""Environment benchmark: env steps per second per core for each task (``full`` tactile + point cloud), the ratio
to 15 bare ``mj_step`` calls on the same model in the same run, where the overhead goes, the point-cloud
camera (rays against an EGL depth render), and PPO wall time per 100k steps.

Run ``.venv/bin/python benchmarks/envs.py`` (``--quick`` for fewer steps, ``--tasks=cube_rotation,peg_climb``,
``--ppo_steps=4096`` to size the PPO measurement, ``--no_ppo``). The process is pinned to one CPU and torch to one
thread for the env rows. Each task row: ``reset(seed=0)``, then ``steps`` random actions; the bare row replays the
same number of ``15 x mj_step`` on a copy of the env's model and data started from the same state, with the same
control inputs, so contacts are comparable; each env step is followed by its bare replay (so load on a shared
machine hits both alike), the episode is run ``--repeats`` times and the fastest of each is kept.
Overhead = env step time / bare time (goal <= 1.3).

PPO: ``recipes``' defaults (n_steps 128, minibatch 768, 10 epochs) with ``--ppo_envs`` DummyVecEnv workers of
``cube_rotation`` in this process, for ``--ppo_steps`` steps; wall time extrapolated to 100k steps (rollout +
update). On this 2-core machine SubprocVecEnv buys at most 2x on collection.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")  # before mujoco is imported: offscreen rendering without a display

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from vibeact import schema  # noqa: E402
from vibeact.envs import TASKS  # noqa: E402


def make(task: str, **kw):
    _, entry = TASKS[task]
    module, cls = entry.split(":")
    return getattr(importlib.import_module(module), cls)(**kw)


def bench_task(task: str, steps: int, repeats: int = 1) -> dict:
    env = make(task, tactile="full")
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (steps, env.action_space.shape[0])).astype(np.float32)
    # bare physics from the same start state, with the controls the env will apply
    model, data = env.model, mujoco.MjData(env.model)
    snap = env.snapshot()
    t_phys = t_cam = t_tac = 0.0
    t_envs, t_bares = [], []
    pc = time.perf_counter
    for _ in range(repeats):  # the same episode each time (reset(seed=0))
        env.reset(seed=0)
        mujoco.mj_setState(model, data, snap.state, mujoco.mjtState.mjSTATE_INTEGRATION)
        t_env = t_bare = 0.0
        for a in actions:  # env step and its bare replay alternate: shared-machine load hits both alike
            t0 = pc()
            env.step(a)
            t1 = pc()
            data.ctrl[:] = env.data.ctrl
            t2 = pc()
            for _ in range(schema.SIM_SUBSTEPS):
                mujoco.mj_step(model, data)
            t3 = pc()
            t_env += t1 - t0
            t_bare += t3 - t2
        t_envs.append(t_env)
        t_bares.append(t_bare)
    # the fastest of each: the least disturbed by other load on a shared machine
    t_env, t_bare = min(t_envs), min(t_bares)
    # split of one more pass (instrumented, not the timed one)
    env.reset(seed=0)
    for a in actions[: steps // 2]:
        s = time.perf_counter()
        env.apply_targets(env._targets(np.clip(a, -1, 1)))
        for _ in range(schema.SIM_SUBSTEPS):
            mujoco.mj_step(env.model, env.data)
        t_phys += time.perf_counter() - s
        s = time.perf_counter()
        env.cam.points(env.model, env.data, env.np_random)
        t_cam += time.perf_counter() - s
        s = time.perf_counter()
        env._read_contacts()
        env.z = env._stream.step(env.contact, env.slip_speed)
        t_tac += time.perf_counter() - s
    half = steps // 2
    return {"task": task, "step_ms": t_env / steps * 1e3, "bare_ms": t_bare / steps * 1e3,
            "sps": steps / t_env, "ratio": t_env / t_bare, "phys_ms": t_phys / half * 1e3,
            "cam_ms": t_cam / half * 1e3, "tac_ms": t_tac / half * 1e3}


def bench_camera(reps: int) -> list[tuple[str, float]]:
    env = make("cube_rotation", tactile="full")
    env.reset(seed=0)
    rows = []
    t0 = time.perf_counter()
    for _ in range(reps):
        env.cam.points(env.model, env.data, env.np_random)
    rows.append((f"rays {env.cam.n_rays} (mj_multiRay) + noise + crop", (time.perf_counter() - t0) / reps * 1e3))
    try:
        renderer = mujoco.Renderer(env.model, env.cam.config.height * 2, env.cam.config.width * 2)
        renderer.enable_depth_rendering()
        cam = mujoco.MjvCamera()
        cam.lookat[:] = env.cam.config.lookat
        cam.distance, cam.elevation, cam.azimuth = 0.9, -40.0, 180.0
        renderer.update_scene(env.data, cam)
        renderer.render()
        t0 = time.perf_counter()
        for _ in range(reps):
            renderer.update_scene(env.data, cam)
            renderer.render()
        rows.append((f"EGL depth render {env.cam.config.width * 2}x{env.cam.config.height * 2} (no unprojection)",
                     (time.perf_counter() - t0) / reps * 1e3))
    except Exception as e:  # noqa: BLE001 - a machine without EGL: say so
        rows.append((f"EGL depth render: unavailable ({type(e).__name__})", float("nan")))
    return rows


def bench_ppo(steps: int, n_envs: int) -> tuple[float, int]:
    import gymnasium as gym
    import torch
    from stable_baselines3.common.vec_env import DummyVecEnv

    import vibeact.envs  # noqa: F401
    from vibeact.policy.ppo import PPOConfig, make_ppo

    torch.set_num_threads(1)
    venv = DummyVecEnv([lambda: gym.make("vibeact/CubeRotation-v0", tactile="full") for _ in range(n_envs)])
    cfg = PPOConfig(n_envs=n_envs)
    model = make_ppo(venv, cfg, seed=0, device="cpu")
    t0 = time.perf_counter()
    model.learn(total_timesteps=steps)
    wall = time.perf_counter() - t0
    return wall / model.num_timesteps * 100_000, model.num_timesteps


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--tasks", default=",".join(TASKS))
    ap.add_argument("--ppo_steps", type=int, default=3072)
    ap.add_argument("--ppo_envs", type=int, default=4)
    ap.add_argument("--no_ppo", action="store_true")
    ap.add_argument("--repeats", type=int, default=None, help="timed passes per task; the fastest is used "
                    "(default 5, --quick 3)")
    args = ap.parse_args()
    import torch

    torch.set_num_threads(1)
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    steps = 100 if args.quick else 400
    repeats = args.repeats or (3 if args.quick else 5)
    print(f"env steps: {steps} random actions per task, one core, fastest of {repeats} passes; 1 env step = "
          f"{schema.SIM_SUBSTEPS} x mj_step")
    print(f"{'task':<16} {'env ms':>7} {'steps/s':>8} {'bare ms':>8} {'ratio':>6} | {'physics':>8} {'camera':>7} "
          f"{'tactile':>8}")
    for task in args.tasks.split(","):
        try:
            r = bench_task(task, steps, repeats)
        except (ImportError, AttributeError, FileNotFoundError) as e:
            print(f"{task:<16} unavailable: {type(e).__name__}: {e}")
            continue
        print(f"{r['task']:<16} {r['step_ms']:7.3f} {r['sps']:8.0f} {r['bare_ms']:8.3f} {r['ratio']:6.2f} | "
              f"{r['phys_ms']:8.3f} {r['cam_ms']:7.3f} {r['tac_ms']:8.3f}")
    print("\npoint-cloud camera (cube_rotation scene), ms per frame")
    for name, ms in bench_camera(30 if args.quick else 200):
        print(f"  {name:<58} {ms:7.3f}")
    if not args.no_ppo:
        if hasattr(os, "sched_setaffinity"):
            os.sched_setaffinity(0, set(range(os.cpu_count() or 1)))
        per100k, done = bench_ppo(1024 if args.quick else args.ppo_steps, args.ppo_envs)
        print(f"\nPPO (cube_rotation, full, {args.ppo_envs} DummyVecEnv envs, {done} steps measured): "
              f"{per100k / 60:.1f} min per 100k steps (extrapolated)")


if __name__ == "__main__":
    main()
