"""recipes/sweep.py --grid=estimator on a local Ray instance: Table 1's chains as Tune trials, each the
same training as recipes/ablation.py's chain in this process, then scored into the table over seeds."""

from __future__ import annotations

import math

import draccus
import torch
from safetensors.torch import load_file

from vibeact.estimator.checkpoint import WEIGHTS_FILE

BUDGET = ["--epochs=1", "--frames_per_episode=4", "--batch_size=4", "--stats_windows=16", "--val_frame_stride=40",
          "--eval_frame_stride=40", "--val_fraction=0.34", "--device=cpu", "--progress=false"]


def test_estimator_grid_trains_the_ablation_chains_and_tabulates(ray_local, labelled_ingested, tmp_path, load_recipe,
                                                                  capsys):
    repo, root = labelled_ingested
    data = [f"--{s}_dataset.{k}={v}" for s in ("pretrain", "finetune") for k, v in (("repo_id", repo), ("root", root))]
    ablation = load_recipe("ablation")
    per_seed = load_recipe("sweep").main(["--grid=estimator", "--seeds=[0]", "--cpus_per_trial=1",
                                          f"--storage={tmp_path / 'tune'}", "--max_failures=0",
                                          *(f"--estimator.{a[2:]}" for a in [*data, *BUDGET]),
                                          f"--estimator.output_dir={tmp_path / 'grid'}"])
    text = capsys.readouterr().out
    grid = tmp_path / "grid" / "seed0"  # ablation.py lays runs out per seed
    for chain in ("pretrain_ie_ih", "finetune_ie_ih", "pretrain_se_sh", "finetune_se_sh", "pretrain_se_ih",
                  "finetune_se_ih", "joint_ie_ih"):
        assert (grid / chain / "best" / WEIGHTS_FILE).is_file(), chain
    assert list(per_seed) == [0] and list(per_seed[0]) == [*ablation.ROWS, ablation.PROBE_ROW]
    assert all(math.isfinite(ev.loss) and ev.frames > 0 for ev in per_seed[0].values())
    assert "Table 1 over seeds [0]" in text and all(row in text for row in [*ablation.ROWS, ablation.PROBE_ROW])

    # a trial is ablation.py's chain run in this process, weight for weight
    cfg = draccus.parse(ablation.AblationConfig, args=[*data, *BUDGET, f"--output_dir={tmp_path / 'local'}"])
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # as in a Ray worker
    try:
        [(name, report)] = list(ablation.train_chain(cfg, "joint", 0, ablation.test_split(cfg)[1]))
    finally:
        torch.set_num_threads(threads)
    assert name == "joint IE+IH"
    want, got = load_file(report.best_dir / WEIGHTS_FILE), load_file(grid / "joint_ie_ih" / "best" / WEIGHTS_FILE)
    assert want.keys() == got.keys()
    for k in want:
        torch.testing.assert_close(got[k], want[k], rtol=0, atol=0, msg=k)
