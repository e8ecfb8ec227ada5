"""recipes/sweep.py --grid=estimator on a local Ray instance: Table 1's chains as Tune trials give the rows
recipes/ablation.py gives in this process."""

from __future__ import annotations

import math

import pytest
import torch

from vibeact.data.dataset import open_dataset

BUDGET = ["--epochs=1", "--frames_per_episode=4", "--batch_size=4", "--stats_windows=16", "--val_frame_stride=40",
          "--eval_frame_stride=40", "--val_fraction=0.34", "--device=cpu", "--progress=false", "--seed=0"]


@pytest.fixture
def labelled(ingested, tmp_path):
    from vibeact.clone.label import label_dataset

    report = label_dataset(open_dataset(ingested.repo_id, ingested.root), tmp_path / "labelled", progress=False)
    return ingested.repo_id, report.root


def test_estimator_grid_gives_the_ablation_rows(ray_local, labelled, tmp_path, load_recipe, capsys):
    repo, root = labelled
    data = [f"--{s}_dataset.{k}={v}" for s in ("pretrain", "finetune") for k, v in (("repo_id", repo), ("root", root))]
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # as in a Ray worker
    try:
        local = load_recipe("ablation").main([*data, *BUDGET, f"--output_dir={tmp_path / 'local'}"])
    finally:
        torch.set_num_threads(threads)
    capsys.readouterr()
    per_seed = load_recipe("sweep").main(["--grid=estimator", "--seeds=[0]", "--cpus_per_trial=1",
                                          f"--storage={tmp_path / 'tune'}", "--max_failures=0",
                                          *(f"--estimator.{a[2:]}" for a in [*data, *BUDGET]),
                                          f"--estimator.output_dir={tmp_path / 'grid'}"])
    text = capsys.readouterr().out
    assert list(per_seed) == [0]
    rows = per_seed[0]
    assert list(rows) == list(local) == ["PT", "JT", "ST IE+IH", "ST SE+SH", "ST SE+IH"]
    for row, ev in rows.items():
        got, want = ev.means(ev.labels), local[row].means(local[row].labels)
        assert got.keys() == want.keys()
        for k in got:
            assert got[k] == pytest.approx(want[k], nan_ok=True) or (math.isnan(got[k]) and math.isnan(want[k])), \
                (row, k)
    for chain in ("pretrain_ie_ih", "finetune_ie_ih", "pretrain_se_sh", "finetune_se_ih", "joint_ie_ih"):
        assert (tmp_path / "grid" / "seed0" / chain / "best").is_dir(), chain
    assert "Table 1 over seeds [0]" in text and "ST SE+IH" in text
