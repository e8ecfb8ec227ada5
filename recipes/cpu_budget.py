"""The estimator's CPU budget end to end: pretrain → fine-tune at ``--budget=cpu``, a linear probe, and one table.

    recipes/cpu_budget_data.sh outputs/cpudata          # the data (world A fixed + moving, world B moving)
    python recipes/cpu_budget.py --fixed.repo_id=local/fixed_a --fixed.root=outputs/cpudata/fixed_a_labelled \
        --moving.repo_id=local/moving_a --moving.root=outputs/cpudata/moving_a_labelled \
        --world_b.repo_id=local/moving_b --world_b.root=outputs/cpudata/moving_b_labelled \
        --output_dir=outputs/cpu_budget

``--test_fraction`` of the moving-object episodes (drawn with ``--test_seed``) are held out of both stages
and of the probe; the network's checkpoints are chosen on validation episodes of the rest. The network
(fine-tuned ``best``) and the probe (fitted on the fine-tune set's training windows, with the network's
feature statistics) are scored on the test episodes and on every episode of ``--world_b`` (another
synthetic world, never trained on), against the clone labels and the world truth. The wall time of
pretrain + fine-tune is printed beside the table; ``results.json`` keeps every figure.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import draccus

from vibeact.data.training import split_episodes
from vibeact.estimator.augment import AugmentConfig
from vibeact.estimator.model import TactileEstimator
from vibeact.estimator.probe import fit_probe_on_episodes
from vibeact.estimator.train import (
    DatasetConfig,
    Evaluation,
    TrainConfig,
    budget,
    default_cache_dir,
    evaluate_all,
    open_config_dataset,
    train,
)
from vibeact.metrics import fmt, summarize


@dataclass
class CpuBudgetConfig:
    fixed: DatasetConfig = field(default_factory=DatasetConfig)
    moving: DatasetConfig = field(default_factory=DatasetConfig)
    #: another synthetic world's moving-object set, scored only (empty repo_id: no cross-world row)
    world_b: DatasetConfig = field(default_factory=DatasetConfig)
    output_dir: str = "outputs/cpu_budget"
    budget: str = "cpu"
    variant: str = "ie_ih"
    seed: int = 0
    #: positive-class weight of the slip BCE in both stages (None: the budget's; 0.5 is the paper's)
    slip_pos_weight: float | None = None
    #: optimizer steps of each stage instead of the budget's (None: the preset's)
    pretrain_steps: int | None = None
    finetune_steps: int | None = None
    #: ManiWAV-style augmentation in both stages (off: the paper; docs/estimator.md, "Augmentation")
    augment: AugmentConfig = field(default_factory=AugmentConfig)
    test_fraction: float = 0.2
    test_seed: int = 0
    #: score every k-th frame of the test episodes (onset tolerance ±1 frame of that series)
    eval_frame_stride: int = 1
    #: the probe's training windows: every k-th frame of the fine-tune set's training episodes
    probe_frame_stride: int = 5
    resume: bool = False
    progress: bool = True
    #: a smoke run of the whole recipe in seconds (a few steps per stage, sparse evaluation), not a result
    quick: bool = False


#: ``--quick``: set before the budget's preset, so these win over it
QUICK = {"max_steps": 3, "warmup_steps": 1, "batch_size": 8, "stats_windows": 32, "val_frame_stride": 20}


def stage_config(cfg: CpuBudgetConfig, stage: str, test: list[int], **kw) -> TrainConfig:
    tc = TrainConfig(stage=stage, variant=cfg.variant, seed=cfg.seed, output_dir=str(Path(cfg.output_dir) / stage),
                     audio_cache_dir=str(default_cache_dir(Path(cfg.output_dir) / stage)), test_episodes=test,
                     test_dataset=cfg.moving, resume=cfg.resume, progress=cfg.progress,
                     slip_pos_weight=cfg.slip_pos_weight, augment=cfg.augment, **kw)
    if cfg.quick:
        for name, value in QUICK.items():
            setattr(tc, name, value)
    tc = budget(tc, cfg.budget)
    steps = {"pretrain": cfg.pretrain_steps, "finetune": cfg.finetune_steps}.get(stage)
    if steps is not None:
        tc.max_steps = steps
    return tc


def row(name: str, ev: Evaluation, reference: str) -> dict:
    scores = ev.labels if reference == "labels" else ev.truth
    s = summarize(scores).as_dict()
    return {"model": name, "vs": reference, **s}


def table(rows: list[dict]) -> str:
    head = (f"{'episodes':<16} {'model':<8} {'vs':<7} {'onset F1':>9} {'slip F1':>8} {'MAE mm/s':>9}   "
            f"{'onset F1 mean (n)':>17} {'slip F1 mean (n)':>16}")
    lines = [head, "-" * len(head)]
    for r in rows:
        lines.append(f"{r['episodes']:<16} {r['model']:<8} {r['vs']:<7} {fmt(r['onset_f1_pooled'], 9)} "
                     f"{fmt(r['slip_f1_pooled'], 8)} {fmt(r['slip_mae_pooled_mm_s'], 9, 2)}   "
                     f"{fmt(r['onset_f1'], 13)} ({r['onset_fingers']}) {fmt(r['slip_f1'], 12)} "
                     f"({r['slip_fingers']})")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> dict:
    cfg = draccus.parse(CpuBudgetConfig, args=argv)
    if cfg.quick:
        cfg.eval_frame_stride, cfg.probe_frame_stride = max(cfg.eval_frame_stride, 10), max(cfg.probe_frame_stride, 2)
    out = Path(cfg.output_dir)
    out.mkdir(parents=True, exist_ok=True)
    moving = open_config_dataset(cfg.moving, default_cache_dir(out / "finetune"))
    test = split_episodes(moving.num_episodes, cfg.test_fraction, cfg.test_seed)[1]
    t0 = time.perf_counter()
    pre = train(stage_config(cfg, "pretrain", test, dataset=cfg.fixed))
    t_pre = time.perf_counter() - t0
    fine = train(stage_config(cfg, "finetune", test, dataset=cfg.moving, init_from=str(pre.best_dir)))
    wall = time.perf_counter() - t0
    print(pre.table(), "\n", fine.table(), sep="\n")
    print(f"\nwall time: pretrain {t_pre:.0f} s + fine-tune {wall - t_pre:.0f} s = {wall / 60:.1f} min")

    net = TactileEstimator.from_pretrained(str(fine.best_dir))
    t1 = time.perf_counter()
    probe = fit_probe_on_episodes(moving, fine.train_episodes[0], net.stats, cfg.probe_frame_stride, cfg.seed)
    t_probe = time.perf_counter() - t1
    print(f"probe fitted on every {cfg.probe_frame_stride}th window of {len(fine.train_episodes[0])} episodes "
          f"in {t_probe:.0f} s")

    rows: list[dict] = []
    sets = [(f"A test {len(test)} ep", moving, test)]
    if cfg.world_b.repo_id:
        wb = open_config_dataset(cfg.world_b, default_cache_dir(out / "finetune"))
        sets.append((f"B all {wb.num_episodes} ep", wb, list(range(wb.num_episodes))))
    for label, ds, eps in sets:
        for name, model in (("network", net), ("probe", probe)):
            ev = evaluate_all(model, ds, eps, frame_stride=cfg.eval_frame_stride, progress=cfg.progress)
            for reference in ("truth", "labels"):
                if reference == "truth" and ev.truth is None:
                    continue
                rows.append({"episodes": label, **row(name, ev, reference)})
            print(f"\n{label}, {name}:\n{ev.table()}")
    every = f"every {cfg.eval_frame_stride}th frame" if cfg.eval_frame_stride > 1 else "every frame"
    print(f"\n{cfg.budget} budget, seed {cfg.seed}; scores pooled over the 4 fingers (and their means), {every}; "
          f"A = the test episodes {test} of --moving, B = --world_b\n{table(rows)}")
    result = {"config": json.loads(json.dumps(draccus.encode(cfg))), "test_episodes": test,
              "wall_s": {"pretrain": t_pre, "finetune": wall - t_pre, "probe": t_probe},
              "pretrain_history": pre.history, "finetune_history": fine.history, "rows": rows}
    tmp = out / "results.json.tmp"
    tmp.write_text(json.dumps(result, indent=2, default=float) + "\n")
    tmp.replace(out / "results.json")
    return result


if __name__ == "__main__":
    from vibeact.cli import run_recipe

    raise SystemExit(run_recipe(main))
