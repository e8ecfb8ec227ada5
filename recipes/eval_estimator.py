"""Evaluate a tactile-estimator checkpoint on a labelled dataset: the paper-style table per finger and mean,
against the labels and (synthetic datasets) against the world truth.

    python recipes/eval_estimator.py --checkpoint=outputs/estimator/finetune/best \
        --dataset.repo_id=vibeact/vibeact_synth_moving --dataset.root=outputs/demo/vibeact_synth_moving_labelled

``--episodes=val`` (default) scores the held-out episodes of the training split (same ``--val_fraction`` and
``--seed`` as training), ``--episodes=all`` every episode, or a comma list ``--episodes=0,3``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import draccus
import torch

from vibeact.data.training import split_episodes
from vibeact.estimator.model import TactileEstimator
from vibeact.estimator.train import DatasetConfig, evaluate_all, open_config_dataset, resolve_device


@dataclass
class EvalEstimatorConfig:
    checkpoint: str = "outputs/estimator/finetune/best"
    dataset: DatasetConfig = field(default_factory=DatasetConfig)
    #: val | all | comma-separated episode indices
    episodes: str = "val"
    val_fraction: float = 0.1
    seed: int = 0
    #: score every k-th frame (onset tolerance is then ±k frames of the dataset)
    frame_stride: int = 1
    batch_size: int = 64
    threshold: float = 0.5
    onset_tolerance: int = 1
    audio_cache_dir: str | None = "outputs/estimator/audio_cache"
    device: str = "auto"
    #: every 10th frame
    quick: bool = False


def main(argv: list[str] | None = None):
    cfg = draccus.parse(EvalEstimatorConfig, args=argv)
    if cfg.quick and cfg.frame_stride == 1:
        cfg.frame_stride = 10
    device = resolve_device(cfg.device)
    torch.manual_seed(cfg.seed)

    ds = open_config_dataset(cfg.dataset, cfg.audio_cache_dir)
    if cfg.episodes == "val":
        episodes = split_episodes(ds.num_episodes, cfg.val_fraction, cfg.seed)[1]
    elif cfg.episodes == "all":
        episodes = list(range(ds.num_episodes))
    else:
        episodes = [int(e) for e in cfg.episodes.split(",")]

    model = TactileEstimator.from_pretrained(cfg.checkpoint).to(device)
    model.check_compatible(ds)
    ev = evaluate_all(model, ds, episodes, frame_stride=cfg.frame_stride, batch_size=cfg.batch_size, device=device,
                      threshold=cfg.threshold, tolerance=cfg.onset_tolerance, progress=True)
    print(f"{cfg.checkpoint} on {ds.repo_id} episodes {episodes} (variant {model.variant}, threshold "
          f"{cfg.threshold})\n")
    print(ev.table())
    return ev


if __name__ == "__main__":
    from vibeact.cli import run_recipe

    raise SystemExit(run_recipe(main))
