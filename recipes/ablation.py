"""The paper's Table 1: pretraining, joint training and staged training with three architectures.

    python recipes/ablation.py \
        --pretrain_dataset.repo_id=vibeact/vibeact_synth_fixed \
        --pretrain_dataset.root=outputs/demo/vibeact_synth_fixed_labelled \
        --finetune_dataset.repo_id=vibeact/vibeact_synth_moving \
        --finetune_dataset.root=outputs/demo/vibeact_synth_moving_labelled --quick=true

Rows (every row is scored on the held-out episodes of the fine-tune set):

    PT        pretrain only (IE+IH), on the pretraining set
    JT        joint training (IE+IH) on both sets
    ST IE+IH  pretrain, then fine-tune: the full model (reuses the PT checkpoint)
    ST SE+SH  the same with one shared encoder and shared heads
    ST SE+IH  the same with one shared encoder and independent heads

Defaults are the paper's budget (100 epochs per stage, 3e-4 / 3e-5, all frames); ``--quick=true`` is a
minute-scale smoke run whose numbers say nothing about the method. The budget is printed with the table.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field
from pathlib import Path

import draccus
import numpy as np

from vibeact import schema
from vibeact.data.training import split_episodes
from vibeact.estimator.model import TactileEstimator
from vibeact.estimator.train import (
    DEFAULT_LR,
    DatasetConfig,
    Evaluation,
    TrainConfig,
    evaluate_all,
    open_config_dataset,
    resolve_device,
    train,
)
from vibeact.metrics import UNDEFINED, FingerScores, fmt, summarize

ROWS = ("PT", "JT", "ST IE+IH", "ST SE+SH", "ST SE+IH")


@dataclass
class AblationConfig:
    pretrain_dataset: DatasetConfig = field(default_factory=DatasetConfig)
    finetune_dataset: DatasetConfig = field(default_factory=DatasetConfig)
    epochs: int = 100  # per stage
    pretrain_lr: float = DEFAULT_LR["pretrain"]
    finetune_lr: float = DEFAULT_LR["finetune"]
    batch_size: int = 64
    frames_per_episode: int | None = None
    frame_stride: int = 1
    val_frame_stride: int = 1
    #: frame stride of the final scoring on the fine-tune set's held-out episodes
    eval_frame_stride: int = 1
    stats_windows: int = 2048
    val_fraction: float = 0.2
    output_dir: str = "outputs/estimator/ablation"
    device: str = "auto"
    seed: int = 0
    progress: bool = True
    #: minute-scale preset: 1 epoch per stage, 12 frames per episode, batch 16, every 10th frame scored
    quick: bool = False


QUICK = {"epochs": 1, "frames_per_episode": 12, "batch_size": 16, "stats_windows": 128, "val_frame_stride": 20,
         "eval_frame_stride": 10}


def stage(cfg: AblationConfig, name: str, **kw) -> TrainConfig:
    """One training run of the ablation, sharing its budget."""
    return TrainConfig(epochs=cfg.epochs, batch_size=cfg.batch_size, frames_per_episode=cfg.frames_per_episode,
                       frame_stride=cfg.frame_stride, val_frame_stride=cfg.val_frame_stride,
                       stats_windows=cfg.stats_windows, val_fraction=cfg.val_fraction, device=cfg.device,
                       seed=cfg.seed, progress=cfg.progress, output_dir=str(Path(cfg.output_dir) / name),
                       audio_cache_dir=str(Path(cfg.output_dir) / "audio_cache"), **kw)


def main(argv: list[str] | None = None):
    cfg = draccus.parse(AblationConfig, args=argv)
    if cfg.quick:
        defaults = AblationConfig()
        for k, v in QUICK.items():
            if getattr(cfg, k) == getattr(defaults, k):
                setattr(cfg, k, v)
    pre, fin = cfg.pretrain_dataset, cfg.finetune_dataset

    # 1. the training runs (PT doubles as the pretraining stage of ST IE+IH)
    runs: dict[str, Path] = {}
    reports = {}
    for variant, tag in (("ie_ih", "IE+IH"), ("se_sh", "SE+SH"), ("se_ih", "SE+IH")):
        r = train(stage(cfg, f"pretrain_{variant}", stage="pretrain", dataset=pre, variant=variant, lr=cfg.pretrain_lr))
        reports[f"pretrain {tag}"] = r
        if variant == "ie_ih":
            runs["PT"] = r.best_dir
        r = train(stage(cfg, f"finetune_{variant}", stage="finetune", dataset=fin, init_from=str(r.best_dir),
                        lr=cfg.finetune_lr))
        reports[f"finetune {tag}"] = r
        runs[f"ST {tag}"] = r.best_dir
    r = train(stage(cfg, "joint_ie_ih", stage="joint", dataset=pre, finetune_dataset=copy.copy(fin),
                    variant="ie_ih", lr=cfg.pretrain_lr))
    reports["joint IE+IH"] = r
    runs["JT"] = r.best_dir

    # 2. score every row on the fine-tune set's held-out episodes
    ds = open_config_dataset(fin, Path(cfg.output_dir) / "audio_cache")
    episodes = split_episodes(ds.num_episodes, cfg.val_fraction, cfg.seed)[1]
    device = resolve_device(cfg.device)
    results: dict[str, Evaluation] = {}
    for row in ROWS:
        model = TactileEstimator.from_pretrained(str(runs[row])).to(device)
        results[row] = evaluate_all(model, ds, episodes, frame_stride=cfg.eval_frame_stride,
                                    batch_size=cfg.batch_size, device=device, progress=cfg.progress)

    # 3. the table, with the budget
    frames = {k: r.train_frames_per_epoch for k, r in reports.items()}
    speed = np.nanmean([r.samples_per_s for r in reports.values()])
    print(f"\nTable 1 (budget: {cfg.epochs} epoch(s) per stage, lr {cfg.pretrain_lr:g} / {cfg.finetune_lr:g}, "
          f"batch {cfg.batch_size}, frames/episode {cfg.frames_per_episode or 'all'}, stride {cfg.frame_stride}; "
          f"training frames per epoch: " + ", ".join(f"{k} {v}" for k, v in frames.items()) +
          f"; {speed:.1f} training samples/s)")
    ev0 = results[ROWS[0]]
    print(f"scored on {ds.repo_id} held-out episodes {episodes}: {ev0.frames} frames"
          + (f" (every {ev0.frame_stride}th)" if ev0.frame_stride > 1 else "")
          + "; onset F1 ±1 frame; MAE over reference-slipping frames")
    print(table(results))
    return results


def support_line(name: str, scores: list[FingerScores]) -> str:
    """The per-finger support of one reference: onset events and slipping frames."""
    return (f"support {name}: onset events " + ", ".join(f"{f} {s.onset_events}" for f, s in
                                                         zip(schema.FINGERS, scores, strict=True))
            + "; slipping frames " + ", ".join(f"{f} {s.slipping_frames}" for f, s in
                                              zip(schema.FINGERS, scores, strict=True)))


def table(results: dict[str, Evaluation]) -> str:
    """One line per row: pooled F1s, the means over defined fingers (with their count) and the pooled MAE,
    against the labels and the world truth; the support per finger above it."""
    first = next(iter(results.values()))
    lines = [support_line("vs labels", first.labels)]
    if first.truth is not None:
        lines.append(support_line("vs world truth", first.truth))
    cols = f"{'onset pooled':>12} {'mean (n)':>10} {'slip pooled':>11} {'mean (n)':>10} {'MAE mm/s':>9}"
    lines += [f"{'':<10} | {'vs labels':^56} | {'vs world truth':^56}", f"{'row':<10} | {cols} | {cols}"]
    lines.append("-" * len(lines[-1]))

    def cells(scores: list[FingerScores] | None) -> str:
        if scores is None:
            return f"{UNDEFINED:>12} {UNDEFINED:>10} {UNDEFINED:>11} {UNDEFINED:>10} {UNDEFINED:>9}"
        m = summarize(scores)
        return (f"{fmt(m.onset_f1_pooled, 12)} {fmt(m.onset_f1, 6)} ({m.onset_fingers}) "
                f"{fmt(m.slip_f1_pooled, 11)} {fmt(m.slip_f1, 6)} ({m.slip_fingers}) "
                f"{fmt(m.slip_mae_pooled_mm_s, 9, 2)}")

    for row, ev in results.items():
        lines.append(f"{row:<10} | {cells(ev.labels)} | {cells(ev.truth)}")
    lines.append(f"(n) = fingers with a defined score; {UNDEFINED} = nothing to find and nothing found")
    return "\n".join(lines)


if __name__ == "__main__":
    main()
