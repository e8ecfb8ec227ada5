"""Evaluate every trained policy under a runs folder and print the paper's success-rate table: rows tasks,
columns tactile variants, cells mean ± std over seeds (percent).

    python recipes/eval_policy.py --runs_dir=outputs/policies --episodes=50

Finds ``<runs_dir>/<task>/<tactile>/seed<k>/best.zip`` (``--checkpoint=last`` for last.zip; a run without the
chosen one falls back to the other), evaluates each deterministically on ``gym.make(<task env>, tactile=...)``
over ``--episodes`` fixed-seed episodes, and writes the table as ``success_table.csv`` / ``.md`` and one line per
run as ``runs.csv`` (in ``--output_dir``, default the runs folder). ``--env_id`` evaluates every run on that env
instead of its task's (tests, custom envs).

``--video=true`` also writes one clip per task and tactile variant (the first seed's run, its first evaluation
episode, gymnasium's ``RecordVideo`` on ``render_mode="rgb_array"``; needs ``moviepy``, the ``[video]`` extra) to
``<output_dir>/videos/<task>_<tactile>.mp4``.

``--save_episodes=N`` also records N evaluation episodes of every run as a dataset in the vibeact schema (joint
states, commands, object poses, live-synthesized fingertip audio and the simulator's truth), through the
deployment loop's sim backend with the simulated tactile channel: ``<output_dir>/episodes/<task>_<tactile>_seed<k>``
(the raw recording in ``raw/``, the dataset in ``dataset/``), ready for ``vibeact viz`` and ``vibeact label``.
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # offscreen rendering for --video, before mujoco is imported

import csv
import re
from dataclasses import dataclass
from pathlib import Path

import draccus
from tqdm.auto import tqdm

from vibeact.envs import TASK_ENV_IDS, env_id
from vibeact.policy.evaluate import evaluate, format_markdown, plot_comparison, success_table, write_csv
from vibeact.policy.ppo import TACTILE_VARIANTS, load_ppo
from vibeact.policy.training import make_env


@dataclass
class EvalPolicyConfig:
    runs_dir: str = "outputs/policies"
    episodes: int = 20
    #: best | last
    checkpoint: str = "best"
    #: evaluate every run on this gymnasium id instead of its task's
    env_id: str | None = None
    #: first episode seed (episode i uses seed + i, the same for every run)
    seed: int = 100_000
    device: str = "cpu"
    #: default: runs_dir
    output_dir: str | None = None
    #: also record this many evaluation episodes of every run as a vibeact dataset (0: none)
    save_episodes: int = 0
    #: also write one clip per task and variant (videos/<task>_<tactile>.mp4)
    video: bool = False
    #: also draw each task's learning curves (from the runs' eval.csv), variants against each other
    curves: bool = True


def find_runs(runs_dir: Path, checkpoint: str) -> list[tuple[str, str, int, Path]]:
    """(task, tactile, seed, zip) for every ``<task>/<tactile>/seed<k>`` folder holding a checkpoint."""
    other = {"best": "last", "last": "best"}[checkpoint]
    runs = []
    for seed_dir in sorted(runs_dir.glob("*/*/seed*")):
        m = re.fullmatch(r"seed(\d+)", seed_dir.name)
        if not (m and seed_dir.is_dir()):
            continue
        ckpt = next((p for p in (seed_dir / f"{checkpoint}.zip", seed_dir / f"{other}.zip") if p.exists()), None)
        if ckpt is not None:
            runs.append((seed_dir.parent.parent.name, seed_dir.parent.name, int(m.group(1)), ckpt))
    return runs


def write_clip(gym_id: str, tactile: str, ckpt: Path, folder: Path, name: str, seed: int, device: str) -> Path:
    """One deterministic episode of the checkpoint on ``gym_id``, recorded with gymnasium's RecordVideo."""
    import gymnasium as gym

    env = gym.wrappers.RecordVideo(make_env(gym_id, tactile, render_mode="rgb_array"), str(folder), name_prefix=name,
                                   episode_trigger=lambda k: k == 0, disable_logger=True)
    model = load_ppo(ckpt, env=None, device=device)
    evaluate(model, env, 1, seed=seed)
    env.close()
    clips = sorted(folder.glob(f"{name}-episode-0*.mp4"))
    if not clips:
        raise FileNotFoundError(f"{folder}: RecordVideo wrote no clip for {name}")
    clip = clips[-1].rename(folder / f"{name}.mp4")
    print(f"video: {clip}")
    return clip


def main(argv: list[str] | None = None):
    cfg = draccus.parse(EvalPolicyConfig, args=argv)
    if cfg.checkpoint not in ("best", "last"):
        raise ValueError(f"--checkpoint must be 'best' or 'last', got {cfg.checkpoint!r}")
    runs_dir = Path(cfg.runs_dir)
    runs = find_runs(runs_dir, cfg.checkpoint)
    if not runs:
        raise FileNotFoundError(f"{runs_dir}: no <task>/<tactile>/seed<k>/{cfg.checkpoint}.zip (or the other "
                                f"checkpoint) found")
    out = Path(cfg.output_dir or runs_dir)
    out.mkdir(parents=True, exist_ok=True)

    # 1. evaluate every run on the same episode seeds
    results: dict[tuple[str, str], list[float]] = {}
    per_run = []
    for task, tactile, seed, ckpt in tqdm(runs, desc="runs"):
        env = make_env(cfg.env_id or env_id(task), tactile)
        model = load_ppo(ckpt, env=None, device=cfg.device)
        stats = evaluate(model, env, cfg.episodes, seed=cfg.seed)
        env.close()
        results.setdefault((task, tactile), []).append(stats.success_rate)
        per_run.append([task, tactile, seed, ckpt.name, stats.success_rate, stats.drop_rate, stats.mean_return,
                        stats.episodes])

    # 1a. one clip per task and variant
    if cfg.video:
        for task, tactile, seed, ckpt in runs:
            if seed != min(s for t, v, s, _ in runs if (t, v) == (task, tactile)):
                continue
            write_clip(cfg.env_id or env_id(task), tactile, ckpt, out / "videos", f"{task}_{tactile.replace('+', '-')}",
                       cfg.seed, cfg.device)

    # 1b. evaluation episodes as datasets (the deployment loop's sim backend records and ingests them)
    if cfg.save_episodes > 0:
        from vibeact.deploy.runtime import DeployConfig, RecordConfig, deploy

        for task, tactile, seed, ckpt in runs:
            name = f"{task}_{tactile.replace('+', '-')}_seed{seed}"
            where = out / "episodes" / name
            summary = deploy(DeployConfig(str(ckpt), task=task, tactile_source="simulated", variant=tactile,
                                          episodes=cfg.save_episodes, seed=cfg.seed, progress=False,
                                          record=RecordConfig(where / "raw", f"local/eval_{name}",
                                                              where / "dataset")))
            print(f"{name}: {cfg.save_episodes} episodes recorded, success {summary.success_rate:.0%} → "
                  f"{summary.dataset_root}")

    # 1c. learning curves per task: every variant's seeds on one figure
    if cfg.curves:
        for task in sorted({t for t, *_ in runs}):
            by_variant: dict[str, list[Path]] = {}
            for t, tactile, _, ckpt in runs:
                if t == task and (ckpt.parent / "eval.csv").exists():
                    by_variant.setdefault(tactile, []).append(ckpt.parent / "eval.csv")
            if by_variant:
                png = plot_comparison(by_variant, out / f"curves_{task}.png", f"{task}: evaluation during training")
                print(f"learning curves: {png}")

    # 2. the table: known tasks in the paper's order, then any other task found; all six variants
    found = {t for t, *_ in runs}
    tasks = [t for t in TASK_ENV_IDS if t in found] + sorted(found - set(TASK_ENV_IDS))
    extra = sorted({v for _, v, *_ in runs} - set(TACTILE_VARIANTS))
    header, rows = success_table(results, tasks, [*TACTILE_VARIANTS, *extra])
    table = format_markdown(header, rows)
    print(f"\nsuccess rate [%], mean ± std over seeds, {cfg.episodes} episodes per run ({cfg.checkpoint} checkpoint)")
    print(table)
    write_csv(out / "success_table.csv", header, rows)
    (out / "success_table.md").write_text(table + "\n")
    with (out / "runs.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["task", "tactile", "seed", "checkpoint", "success_rate", "drop_rate", "mean_return", "episodes"])
        w.writerows(per_run)
    print(f"{len(runs)} runs; success_table.csv, success_table.md and runs.csv in {out}")
    return header, rows


if __name__ == "__main__":
    from vibeact.cli import run_recipe

    raise SystemExit(run_recipe(main))
