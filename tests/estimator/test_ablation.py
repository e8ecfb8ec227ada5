"""recipes/ablation.py: test episodes held out of every run, mean ± std over seeds in the table."""

from __future__ import annotations

import numpy as np
import pytest

from vibeact import metrics
from vibeact.errors import VibeactDataError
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


TINY = ["--epochs=1", "--frames_per_episode=4", "--batch_size=4", "--stats_windows=16", "--val_frame_stride=40",
        "--eval_frame_stride=40", "--val_fraction=0.34", "--device=cpu", "--progress=false", "--seeds=[0]"]


def test_probe_row_fits_on_the_networks_training_episodes_and_resume_retrains_nothing_finished(
        labelled_ingested, tmp_path, load_recipe, monkeypatch):
    """The probe row is a probe fitted on the ST IE+IH network's own training episodes (its report, not the
    validation or test episodes) with its statistics; ``--resume=true`` retrains no finished stage and a
    stage lost before it ran is trained again, weight for weight; a kept score is read back until something it
    depends on changes."""
    import json
    import shutil

    import torch

    from vibeact.data.dataset import open_dataset
    from vibeact.data.training import AudioWindowDataset
    from vibeact.estimator.checkpoint import WEIGHTS_FILE
    from vibeact.estimator.model import TactileEstimator
    from vibeact.estimator.probe import fit_probe
    from vibeact.estimator.train import LABEL_SAMPLE_KEYS, evaluate_all

    ablation = load_recipe("ablation")
    repo, root = labelled_ingested
    out = tmp_path / "ablation"
    args = [*(f"--{s}_dataset.{k}={v}" for s in ("pretrain", "finetune") for k, v in (("repo_id", repo),
                                                                                         ("root", root))),
            *TINY, f"--output_dir={out}"]
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # bitwise-repeatable training for the weight comparison below
    try:
        first = ablation.main(args)
        assert list(first.rows) == [*ablation.ROWS, ablation.PROBE_ROW]

        fine = first.reports[0]["finetune IE+IH"]
        ds = open_dataset(repo, root)
        train_eps = fine.train_episodes[0]
        assert train_eps and not set(train_eps) & (set(fine.val_episodes) | set(first.test_episodes))
        windows = AudioWindowDataset(ds, train_eps, keys=LABEL_SAMPLE_KEYS)
        rng, picks = np.random.default_rng(0), []
        for a, b in zip(windows.episode_from, windows.episode_to, strict=True):
            start = a + int(rng.integers(5))
            picks += list(range(start, b, 5))
        probe = fit_probe(windows, TactileEstimator.from_pretrained(str(fine.best_dir)).stats, picks)
        want = evaluate_all(probe, ds, first.test_episodes, frame_stride=40, batch_size=4, device="cpu")
        got = first.rows[ablation.PROBE_ROW][0]
        assert got.labels == want.labels and got.loss == pytest.approx(want.loss)

        scored: list[int] = []
        real_evaluate = ablation.evaluate_all

        def counted(model, *a, **kw):
            scored.append(kw["frame_stride"])
            return real_evaluate(model, *a, **kw)

        monkeypatch.setattr(ablation, "evaluate_all", counted)
        stamps = {p: p.stat().st_mtime_ns for p in out.rglob(WEIGHTS_FILE)}
        again = ablation.main([*args, "--resume=true"])
        assert {p: p.stat().st_mtime_ns for p in out.rglob(WEIGHTS_FILE)} == stamps
        assert all(np.isnan(r.samples_per_s) for r in again.reports[0].values())
        # nothing changed since the first call: every score is read back, none recomputed
        assert scored == []
        assert all(again.rows[row][0].labels == first.rows[row][0].labels
                   and again.rows[row][0].truth == first.rows[row][0].truth for row in first.rows)
        # JT's checkpoint replaced by PT's (same architecture): JT alone is scored again, and scores as PT
        jt = out / "seed0" / "joint_ie_ih" / "best"
        shutil.copytree(jt, tmp_path / "jt_best")
        shutil.copytree(out / "seed0" / "pretrain_ie_ih" / "best", jt, dirs_exist_ok=True)
        swapped = ablation.main([*args, "--score_only=true"])
        assert scored == [40] and swapped.rows["JT"][0].labels == first.rows["PT"][0].labels
        shutil.rmtree(jt)
        shutil.copytree(tmp_path / "jt_best", jt)
        # only the weights of ST IE+IH changed (its config is the same file): it and the probe fitted with it
        # are scored again
        fine_w = out / "seed0" / "finetune_ie_ih" / "best" / WEIGHTS_FILE
        fine_bytes = fine_w.read_bytes()
        fine_w.write_bytes(fine_bytes[:-4] + bytes(4))
        scored.clear()
        ablation.main([*args, "--score_only=true"])
        assert len(scored) == 2
        fine_w.write_bytes(fine_bytes)
        # another probe stride: the probe alone; a damaged scores.json: its rows scored again, as before
        scored.clear()
        ablation.main([*args, "--score_only=true", "--probe_frame_stride=3"])
        assert len(scored) == 1
        store = out / "seed0" / "joint_ie_ih" / ablation.SCORES_FILE
        store.write_text(store.read_text()[:40])
        scored.clear()
        assert ablation.main([*args, "--score_only=true"]).rows["JT"][0].labels == first.rows["JT"][0].labels
        assert len(scored) == 1 and json.loads(store.read_text())
        # another scoring stride is another score for every row
        scored.clear()
        assert ablation.main([*args, "--score_only=true", "--eval_frame_stride=20"]).rows["PT"][0].frames > \
            first.rows["PT"][0].frames
        assert scored == [20] * len(first.rows)
        scored.clear()
        assert ablation.main([*args, "--score_only=true"]).rows["JT"][0].labels == first.rows["JT"][0].labels
        assert scored == []

        state = out / "seed0" / "finetune_se_sh" / "last" / "training_state.json"
        saved = state.read_text()
        unfinished = json.loads(saved)
        unfinished["epoch"] = 0
        state.write_text(json.dumps(unfinished))  # a stage stopped before its last epoch is not scored
        assert "ST SE+SH" not in ablation.main([*args, "--score_only=true"]).rows
        state.write_text(saved)
        # a run to a shorter schedule than this call's is not finished either
        with pytest.raises(VibeactDataError, match="no finished row"):
            ablation.main([*args, "--score_only=true", "--epochs=2"])

        joint, pre = out / "seed0" / "joint_ie_ih", out / "seed0" / "pretrain_se_sh"
        before = {d: (d / "best" / WEIGHTS_FILE).read_bytes() for d in (joint, out / "seed0" / "finetune_se_sh")}
        shutil.rmtree(joint)
        shutil.rmtree(pre)
        # --score_only: nothing trained, the rows with a lost stage left out, the others as scored before
        part = ablation.main([*args, "--score_only=true"])
        assert not joint.exists() and not pre.exists()
        assert list(part.rows) == [r for r in first.rows if r not in ("JT", "ST SE+SH")]
        assert all(part.rows[row][0].labels == first.rows[row][0].labels for row in part.rows)
        # --resume: the lost stages trained again, weight for weight, and the fine-tune after a retrained
        # pretraining with them (its saved state started from the lost pretraining's weights)
        third = ablation.main([*args, "--resume=true"])
        assert all((d / "best" / WEIGHTS_FILE).read_bytes() == b for d, b in before.items())
        trained = {k for k, r in third.reports[0].items() if not np.isnan(r.samples_per_s)}
        assert trained == {"joint IE+IH", "pretrain SE+SH", "finetune SE+SH"}
    finally:
        torch.set_num_threads(threads)


def test_a_stage_is_finished_at_its_step_budget_or_its_last_epoch(tmp_path, load_recipe):
    import json

    from vibeact.estimator.train import TrainConfig

    ablation = load_recipe("ablation")

    def stage(name: str, **state) -> str:
        (tmp_path / name / "last").mkdir(parents=True)
        (tmp_path / name / "last" / "training_state.json").write_text(json.dumps(state))
        return str(tmp_path / name)

    # a --budget stage ends at max_steps (inside an epoch), whatever its epoch count; an epoch stage at epochs;
    # judged by this call's schedule, not the one the stage was run with
    assert not ablation.finished(TrainConfig(output_dir=stage("a", step=799, epoch=9), max_steps=800))
    b = stage("b", step=800, epoch=9)
    assert ablation.finished(TrainConfig(output_dir=b, max_steps=800))
    assert not ablation.finished(TrainConfig(output_dir=b, max_steps=1200))
    assert not ablation.finished(TrainConfig(output_dir=stage("c", step=90, epoch=2), epochs=3))
    assert ablation.finished(TrainConfig(output_dir=stage("d", step=135, epoch=3), epochs=3))
    assert not ablation.finished(TrainConfig(output_dir=str(tmp_path / "never_started"), epochs=3))


def test_table_names_each_rows_seeds_when_they_differ(load_recipe):
    ablation = load_recipe("ablation")
    ev = _evaluation([(1, 0, 0)] * 4, [(1, 0, 0)] * 4)
    assert "over 2 seed(s)" in ablation.table({"PT": [ev, ev], "JT": [ev, ev]}, {"PT": [0, 1], "JT": [0, 1]})
    text = ablation.table({"PT": [ev, ev, ev], "JT": [ev, ev]}, {"PT": [0, 1, 2], "JT": [0, 1]})
    assert "over the seeds PT [0, 1, 2]; JT [0, 1]" in text


def test_an_evaluation_read_back_from_json_equals_the_one_written():
    import json

    ev = _evaluation([(1, 2, 3)] * 4, [(4, 5, 6)] * 4)
    ev.truth = [metrics.FingerScores(onset=(0, 1, 0), slip=(7, 0, 1), abs_err_sum=0.1 + 0.2, slipping_frames=8,
                                     frames=9)] * 4
    ev.frame_stride = 3
    back = Evaluation.from_json(json.loads(json.dumps(ev.to_json())))
    assert back == ev and back.truth[0].slip_f1 == ev.truth[0].slip_f1
    ev.truth = None
    assert Evaluation.from_json(json.loads(json.dumps(ev.to_json()))) == ev
    raw = ev.to_json()
    del raw["labels"][0]["slipping_frames"]  # a layout without a field is refused, not filled with its default
    with pytest.raises(KeyError):
        Evaluation.from_json(raw)
