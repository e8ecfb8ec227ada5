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
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import draccus
import numpy as np

from vibeact.data.training import split_episodes
from vibeact.estimator.model import TactileEstimator
from vibeact.estimator.train import (
    DEFAULT_LR,
    DatasetConfig,
    Evaluation,
    TrainConfig,
    TrainReport,
    evaluate_all,
    open_config_dataset,
    resolve_device,
    train,
)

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


#: the trained chains (recipes/sweep.py runs one trial per chain and seed): an architecture is pretrained then
#: fine-tuned; the joint row trains once
CHAINS = ("ie_ih", "se_sh", "se_ih", "joint")
TAGS = {"ie_ih": "IE+IH", "se_sh": "SE+SH", "se_ih": "SE+IH"}


def apply_quick(cfg: AblationConfig) -> AblationConfig:
    """The ``--quick`` preset, where a field still holds its default."""
    if cfg.quick:
        defaults = AblationConfig()
        for k, v in QUICK.items():
            if getattr(cfg, k) == getattr(defaults, k):
                setattr(cfg, k, v)
    return cfg


def train_chain(cfg: AblationConfig, chain: str) -> Iterator[tuple[str, TrainReport]]:
    """Train the stages of one chain in order, yielding ``(stage name, report)`` as each finishes."""
    pre, fin = cfg.pretrain_dataset, cfg.finetune_dataset
    if chain == "joint":
        yield "joint IE+IH", train(stage(cfg, "joint_ie_ih", stage="joint", dataset=pre,
                                         finetune_dataset=copy.copy(fin), variant="ie_ih", lr=cfg.pretrain_lr))
        return
    r = train(stage(cfg, f"pretrain_{chain}", stage="pretrain", dataset=pre, variant=chain, lr=cfg.pretrain_lr))
    yield f"pretrain {TAGS[chain]}", r
    yield f"finetune {TAGS[chain]}", train(stage(cfg, f"finetune_{chain}", stage="finetune", dataset=fin,
                                                 init_from=str(r.best_dir), lr=cfg.finetune_lr))


def row_checkpoints(output_dir: str | Path) -> dict[str, Path]:
    """The best checkpoint of every Table 1 row (PT is the pretraining stage of ST IE+IH)."""
    out = Path(output_dir)
    return {"PT": out / "pretrain_ie_ih" / "best", "JT": out / "joint_ie_ih" / "best",
            **{f"ST {tag}": out / f"finetune_{chain}" / "best" for chain, tag in TAGS.items()}}


def score_rows(cfg: AblationConfig, runs: dict[str, Path]) -> tuple[dict[str, Evaluation], object, list[int]]:
    """Every row scored on the fine-tune set's held-out episodes; also returns that dataset and the episodes."""
    ds = open_config_dataset(cfg.finetune_dataset, Path(cfg.output_dir) / "audio_cache")
    episodes = split_episodes(ds.num_episodes, cfg.val_fraction, cfg.seed)[1]
    device = resolve_device(cfg.device)
    results: dict[str, Evaluation] = {}
    for row in ROWS:
        model = TactileEstimator.from_pretrained(str(runs[row])).to(device)
        results[row] = evaluate_all(model, ds, episodes, frame_stride=cfg.eval_frame_stride,
                                    batch_size=cfg.batch_size, device=device, progress=cfg.progress)
    return results, ds, episodes


def main(argv: list[str] | None = None):
    cfg = apply_quick(draccus.parse(AblationConfig, args=argv))

    # 1. the training runs (PT doubles as the pretraining stage of ST IE+IH)
    reports = dict(kv for chain in CHAINS for kv in train_chain(cfg, chain))

    # 2. score every row on the fine-tune set's held-out episodes
    results, ds, episodes = score_rows(cfg, row_checkpoints(cfg.output_dir))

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
          + "; means over fingers; onset F1 ±1 frame; MAE over reference-slipping frames\n")
    head = (f"{'row':<10} | {'onset F1':>8} {'slip F1':>8} {'MAE mm/s':>9} | {'onset F1':>8} {'slip F1':>8} "
            f"{'MAE mm/s':>9}")
    print(f"{'':<10} | {'vs labels':^27} | {'vs world truth':^27}")
    print(head + "\n" + "-" * len(head))
    for row in ROWS:
        ev = results[row]
        lab = Evaluation.means(ev.labels)
        tru = Evaluation.means(ev.truth) if ev.truth is not None else dict.fromkeys(lab, float("nan"))
        print(f"{row:<10} | {lab['onset_f1']:8.3f} {lab['slip_f1']:8.3f} {lab['slip_mae_mm_s']:9.2f} | "
              f"{tru['onset_f1']:8.3f} {tru['slip_f1']:8.3f} {tru['slip_mae_mm_s']:9.2f}")
    return results


if __name__ == "__main__":
    main()
