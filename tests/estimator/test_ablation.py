"""recipes/ablation.py: test episodes held out of every run, mean ± std over seeds in the table."""

from __future__ import annotations

import numpy as np
import pytest

from vibeact import metrics
from vibeact.estimator.train import Evaluation


def _evaluation(onset: list[tuple[int, int, int]], slip: list[tuple[int, int, int]]) -> Evaluation:
    fingers = [metrics.FingerScores(onset=o, slip=s, slipping_frames=s[0] + s[2], frames=100)
               for o, s in zip(onset, slip, strict=True)]
    return Evaluation(fingers, None, 0.0, 100)


def test_table_gives_mean_and_sample_std_over_seeds(load_recipe):
    ablation = load_recipe("ablation")
    empty = (0, 0, 0)
    # two seeds of one row; pooled onset counts (tp, fp, fn): seed 0 (4, 0, 4) → 0.667, seed 1 (2, 2, 6) → 0.333
    seed0 = _evaluation([(3, 0, 1), (1, 0, 3), empty, empty], [(10, 0, 0), empty, empty, empty])
    seed1 = _evaluation([(2, 1, 2), (0, 1, 4), empty, empty], [(5, 5, 5), empty, empty, empty])
    text = ablation.table({"PT": [seed0, seed1]})
    pooled = [2 * 4 / (2 * 4 + 4), 2 * 2 / (2 * 2 + 2 + 6)]
    expected = f"{np.mean(pooled):.3f} ± {np.std(pooled, ddof=1):.3f}"
    row = next(line for line in text.splitlines() if line.startswith("PT"))
    assert expected in row
    # per-finger onset mean: seed 0 (6/7 + 2/5) / 2, seed 1 (4/7 + 0) / 2, over 2 defined fingers each
    means = [(6 / 7 + 2 / 5) / 2, (4 / 7 + 0.0) / 2]
    assert f"{np.mean(means):.3f} ± {np.std(means, ddof=1):.3f} (2)" in row
    slip = [1.0, 0.5]  # one finger with slip: (10, 0, 0) and (5, 5, 5)
    assert f"{np.mean(slip):.3f} ± {np.std(slip, ddof=1):.3f}" in row
    assert "2 seed(s)" in text and "support vs labels: onset events index 4, middle 4" in text


def test_mean_std_of_one_value_and_of_undefined_values(load_recipe):
    ablation = load_recipe("ablation")
    assert ablation.mean_std([0.25]) == "0.250"
    assert ablation.mean_std([float("nan"), float("nan")]) == metrics.UNDEFINED
    assert ablation.mean_std([0.2, float("nan"), 0.4]) == f"0.300 ± {np.std([0.2, 0.4], ddof=1):.3f}"


def test_seeds_flag(load_recipe):
    import draccus

    ablation = load_recipe("ablation")
    cfg = draccus.parse(ablation.AblationConfig, args=["--seeds=[3,4]", "--test_fraction=0.25"])
    assert cfg.seeds == [3, 4] and cfg.test_fraction == pytest.approx(0.25)
    assert draccus.parse(ablation.AblationConfig, args=[]).seeds == [0, 1, 2]


def test_budget_flag_gives_every_stage_the_presets_steps_and_rates(load_recipe):
    """--budget=cpu: each stage gets that stage's preset (steps, rate, slip weight), not the paper's epochs and
    3e-4 / 3e-5; without it the paper's rates stay."""
    import draccus

    from vibeact.estimator.train import BUDGETS, DatasetConfig

    ablation = load_recipe("ablation")
    cfg = draccus.parse(ablation.AblationConfig, args=["--budget=cpu"])
    d = DatasetConfig("x/y")
    for stage, kw in (("pretrain", {}), ("finetune", {"init_from": "c"}), ("joint", {"finetune_dataset": d})):
        tc = ablation.stage(cfg, 0, stage, [1], stage=stage, dataset=d, lr=3e-4, **kw)
        preset = BUDGETS["cpu"][stage]
        assert (tc.max_steps, tc.lr, tc.slip_pos_weight) == (preset["max_steps"], preset["lr"],
                                                             preset["slip_pos_weight"])
    paper = ablation.stage(draccus.parse(ablation.AblationConfig, args=[]), 0, "p", [1], stage="pretrain",
                           dataset=d, lr=3e-4)
    assert (paper.max_steps, paper.lr, paper.slip_pos_weight) == (None, 3e-4, None)
