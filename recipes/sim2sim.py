"""Sim-to-sim deployment: a policy trained on simulated tactile runs on *estimated* tactile.

    python recipes/sim2sim.py --task=cube_rotation \
        --policy=outputs/policies/cube_rotation/full/seed0/best.zip \
        --none_policy=outputs/policies/cube_rotation/none/seed0/best.zip \
        --init_from=outputs/demo/estimator/pretrain/best --out=outputs/sim2sim/cube_rotation

1. **record** ``--record_episodes`` episodes of the policy on the simulated tactile channel through the
   deployment loop's sim backend (joint states, commands, object poses, fingertip audio synthesized live by the
   synthetic rig's synthesizer, the simulator's truth) and ingest them as a dataset;
2. **label** it in the clone (``vibeact label``), as a real recording would be;
3. **train** the tactile estimator on it (``--init_from`` a pretrained checkpoint: fine-tune; else pretrain;
   ``--epochs``, ``--frames_per_episode`` size the CPU budget);
4. **deploy** the policy ``--eval_episodes`` times with each tactile source — ``simulated`` (the training
   condition), ``estimated`` (the estimator in the loop) and ``none`` (zeros) — and, with ``--none_policy``, the
   policy trained without tactile; same episode seeds for all; print the success table.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import draccus

from vibeact.clone.label import label_dataset
from vibeact.data.dataset import open_dataset
from vibeact.deploy.runtime import DeployConfig, RecordConfig, deploy
from vibeact.estimator.train import DatasetConfig, TrainConfig, train


@dataclass
class Sim2SimConfig:
    task: str = "cube_rotation"
    #: policy trained with a tactile variant (its tactile size picks the variant)
    policy: str = "outputs/policies/cube_rotation/full/seed0/best.zip"
    #: optional: the same task's policy trained without tactile (the paper's baseline)
    none_policy: str | None = None
    #: estimator checkpoint to fine-tune from (None: pretrain from scratch on the recorded episodes)
    init_from: str | None = None
    record_episodes: int = 12
    eval_episodes: int = 10
    episode_steps: int | None = None
    epochs: int = 6
    frames_per_episode: int | None = 200
    batch_size: int = 32
    smoother: bool = False
    out: str = "outputs/sim2sim/cube_rotation"
    seed: int = 0
    progress: bool = True


def main(argv: list[str] | None = None) -> dict:
    cfg = draccus.parse(Sim2SimConfig, args=argv)
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    name = f"sim2sim_{cfg.task}"

    # 1. record the policy on simulated tactile (audio synthesized live) and ingest
    raw, root = out / "raw", out / "dataset"
    if not root.exists():
        rec = deploy(DeployConfig(cfg.policy, task=cfg.task, tactile_source="simulated", episodes=cfg.record_episodes,
                                  record=RecordConfig(raw, f"local/{name}", root), seed=cfg.seed,
                                  episode_steps=cfg.episode_steps, progress=cfg.progress))
        if len(rec.episodes) < cfg.record_episodes or any(e.stopped for e in rec.episodes):
            stopped = next((e.stopped for e in rec.episodes if e.stopped), None)
            rejected = out / f"rejected-{time.strftime('%Y%m%d-%H%M%S')}"
            rejected.mkdir()
            for path in (raw, root):  # kept for inspection, out of the way of the next run
                if path.exists():
                    path.rename(rejected / path.name)
            raise RuntimeError(f"{root}: the recording stopped after {len(rec.episodes)} of {cfg.record_episodes} "
                               f"episodes (watchdog: {stopped}); it and its raw recording were moved to "
                               f"{rejected}; run again to record anew")
        print(f"recorded {len(rec.episodes)} episodes (success {rec.success_rate:.0%}) → {root}")
    else:
        have = open_dataset(f"local/{name}", root).num_episodes
        if have < cfg.record_episodes:
            raise RuntimeError(f"{root}: holds {have} of the {cfg.record_episodes} episodes asked for; move it and "
                               f"{raw} away to record anew")

    # 2. clone labels
    labelled = out / "dataset_labelled"
    if not labelled.exists():
        report = label_dataset(open_dataset(f"local/{name}", root), labelled, progress=cfg.progress)
        print(f"labelled {report.episodes} episodes, {report.frames} frames → {labelled}")

    # 3. the estimator on those episodes
    est_dir = out / "estimator"
    stage = "finetune" if cfg.init_from else "pretrain"
    tcfg = TrainConfig(stage=stage, dataset=DatasetConfig(repo_id=f"local/{name}", root=str(labelled)),
                       init_from=cfg.init_from, epochs=cfg.epochs, frames_per_episode=cfg.frames_per_episode,
                       batch_size=cfg.batch_size, output_dir=str(est_dir), val_fraction=0.2, val_frame_stride=4,
                       seed=cfg.seed, progress=cfg.progress, resume=(est_dir / "last").exists())
    if not (est_dir / "best").exists() or tcfg.resume:
        print(train(tcfg).table())
    estimator = str(est_dir / "best")

    # 4. deploy with each tactile source, same episode seeds
    rows = []
    runs = [("policy", cfg.policy, "simulated"), ("policy", cfg.policy, "estimated"), ("policy", cfg.policy, "none")]
    if cfg.none_policy:
        runs.append(("none-policy", cfg.none_policy, "none"))
    for label, policy, source in runs:
        s = deploy(DeployConfig(policy, estimator if source == "estimated" else None, task=cfg.task,
                                tactile_source=source, episodes=cfg.eval_episodes, seed=10_000 + cfg.seed,
                                episode_steps=cfg.episode_steps, smoother=cfg.smoother, progress=cfg.progress))
        returns = [e.reward for e in s.episodes]
        rows.append({"policy": label, "tactile": source, "variant": s.variant, "episodes": len(s.episodes),
                     "stopped": next((e.stopped for e in s.episodes if e.stopped), None), "success": s.success_rate,
                     "drop": s.drop_rate, "mean_return": sum(returns) / len(returns),
                     "latency_median_ms": s.loop.get("latency_ms_median"), "missed": s.loop.get("missed_fraction")})
    print(f"\n{cfg.task}: {cfg.eval_episodes} episodes per row (same seeds)")
    print(f"{'policy':<12} {'tactile':<10} {'episodes':>8} {'success':>8} {'drop':>6} {'return':>8} {'median ms':>10}")
    for r in rows:
        med = r["latency_median_ms"]
        print(f"{r['policy']:<12} {r['tactile']:<10} {r['episodes']:>8} {r['success']:>8.0%} {r['drop']:>6.0%} "
              f"{r['mean_return']:>8.2f} {med if med is None else format(med, '.2f'):>10}"
              + (f"  stopped: {r['stopped']}" if r["stopped"] else ""))
    result = {"config": asdict(cfg), "rows": rows}
    (out / "sim2sim.json").write_text(json.dumps(result, indent=2, default=str))
    return result


if __name__ == "__main__":
    from vibeact.cli import run_recipe

    raise SystemExit(run_recipe(main))
