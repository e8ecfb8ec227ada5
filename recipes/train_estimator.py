"""Train the tactile estimator: pretrain, fine-tune or joint training (the paper's defaults).

    # pretrain on the fixed-object set (100 epochs at 3e-4)
    python recipes/train_estimator.py --stage=pretrain \
        --dataset.repo_id=vibeact/vibeact_synth_fixed --dataset.root=outputs/demo/vibeact_synth_fixed_labelled \
        --output_dir=outputs/estimator/pretrain

    # fine-tune on the moving-object set (100 epochs at 3e-5), from the pretrained checkpoint
    python recipes/train_estimator.py --stage=finetune --init_from=outputs/estimator/pretrain/best \
        --dataset.repo_id=vibeact/vibeact_synth_moving --dataset.root=outputs/demo/vibeact_synth_moving_labelled \
        --output_dir=outputs/estimator/finetune

    # joint training: --dataset (pretraining set) and --finetune_dataset together
    # a minute-scale smoke run: add --quick=true;  continue an interrupted run: add --resume=true
    # the 30-minute CPU budget (fixed step counts, warm-up, event-aware sampling): add --budget=cpu

A full epoch is one sample per frame: on a CPU use --frames_per_episode (or --frame_stride); see
vibeact/estimator/train.py for the data, checkpoint and resume rules.
"""

from __future__ import annotations

from dataclasses import dataclass

import draccus
import torch

from vibeact.estimator.train import TrainConfig, budget, quick, train


@dataclass
class TrainEstimatorConfig(TrainConfig):
    #: minute-scale preset (2 epochs, 16 frames per episode, batch 16) for fields left at their defaults
    quick: bool = False
    #: a named budget preset for fields left at their defaults (cpu: ~30 min pretrain → fine-tune on 2 cores)
    budget: str | None = None


def main(argv: list[str] | None = None):
    cfg = draccus.parse(TrainEstimatorConfig, args=argv)
    if cfg.budget:
        budget(cfg, cfg.budget)
    if cfg.quick:
        quick(cfg)
    torch.manual_seed(cfg.seed)
    steps = f"{cfg.max_steps} steps" if cfg.max_steps else f"{cfg.epochs} epochs"
    print(f"stage {cfg.stage}, {steps}, lr {cfg.lr or 'stage default'}, batch {cfg.batch_size}, "
          f"frames/episode {cfg.frames_per_episode or 'all'}, stride {cfg.frame_stride} → {cfg.output_dir}")
    report = train(cfg)
    print(report.table())
    print(f"best checkpoint: {report.best_dir}\nlast checkpoint: {report.last_dir} "
          f"(training state for --resume beside it); {report.samples_per_s:.1f} training samples/s")
    return report


if __name__ == "__main__":
    from vibeact.cli import run_recipe

    raise SystemExit(run_recipe(main))
