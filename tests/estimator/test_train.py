"""Estimator training on a few seconds of generated labelled data: loss, checkpoints, resume, fine-tune,
the recipes' LeRobot-style flags and the evaluation table."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors.torch import load_file

from vibeact import schema
from vibeact.data.dataset import open_dataset
from vibeact.errors import VibeactDataError
from vibeact.estimator import train as train_module
from vibeact.estimator.model import TactileEstimator
from vibeact.estimator.train import (
    OPTIMIZER_FILE,
    STATE_FILE,
    DatasetConfig,
    TrainConfig,
    cosine_factor,
    evaluate,
    evaluate_all,
    quick,
    require_validation_events,
    train,
    validation_support,
)

REPO_ID = "test/train"


@pytest.fixture(scope="module")
def labelled(tmp_path_factory, _offline_session) -> Path:
    """Three 3-second episodes of the example session with world truth, ingested and labelled in the clone."""
    from vibeact.clone.label import label_dataset
    from vibeact.data.example import write_example_session
    from vibeact.data.ingest import ingest

    base = tmp_path_factory.mktemp("train")
    raw = write_example_session(base / "raw" / "s0", seconds=3.0, episodes=3, seed=0, truth=True)
    ingest([raw], REPO_ID, base / "dataset", progress=False)
    report = label_dataset(open_dataset(REPO_ID, base / "dataset"), base / "labelled", progress=False)
    return Path(report.root)


@pytest.fixture(autouse=True)
def _one_thread():
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def tiny(root: Path, out: Path, **kw) -> TrainConfig:
    cfg = dict(dataset=DatasetConfig(REPO_ID, str(root)), variant="se_sh", epochs=2, frames_per_episode=6,
               batch_size=6, stats_windows=24, val_fraction=0.34, val_frame_stride=8, output_dir=str(out),
               audio_cache_dir=str(out.parent / "cache"), progress=False, device="cpu")
    cfg.update(kw)
    return TrainConfig(**cfg)


def test_pretrain_lowers_the_loss_and_writes_loadable_checkpoints(labelled, tmp_path):
    # every 20th frame of the training episodes (a random offset per epoch), a high lr: a few steps suffice
    cfg = tiny(labelled, tmp_path / "run", epochs=4, lr=3e-3, frames_per_episode=None, frame_stride=20,
               batch_size=16, val_frame_stride=20)
    report = train(cfg)
    losses = [h["train_loss"] for h in report.history]
    assert len(losses) == 4 and losses[-1] < losses[0]
    assert [h["epoch"] for h in report.history] == [1, 2, 3, 4]
    assert report.history[-1]["lr"] == pytest.approx(0.0, abs=1e-12)  # cosine to 0, per step
    for folder in (report.best_dir, report.last_dir):
        model = TactileEstimator.from_pretrained(str(folder))
        assert model.variant == "se_sh" and model.stats.fitted
    state = json.loads((report.last_dir / STATE_FILE).read_text())
    assert state["epoch"] == 4 and state["scheduler"]["last_epoch"] == state["step"] > 0
    assert 1 <= report.best_epoch <= 4 and "val_loss" in report.history[-1]
    assert "truth_onset_f1" in report.history[-1]  # the example session has world truth
    assert load_file(str(report.last_dir / OPTIMIZER_FILE))  # AdamW moments as safetensors
    assert "best epoch" in report.table()


def test_resume_repeats_an_uninterrupted_run(labelled, tmp_path):
    full = train(tiny(labelled, tmp_path / "full"))
    first = train(tiny(labelled, tmp_path / "cut", stop_after=1))
    assert first.epochs_done == 1
    assert json.loads((first.last_dir / STATE_FILE).read_text())["epoch"] == 1
    resumed = train(tiny(labelled, tmp_path / "cut", resume=True))
    assert [h["epoch"] for h in resumed.history] == [1, 2]
    np.testing.assert_allclose([h["train_loss"] for h in resumed.history],
                               [h["train_loss"] for h in full.history], rtol=1e-5)
    a = TactileEstimator.from_pretrained(str(full.last_dir)).state_dict()
    b = TactileEstimator.from_pretrained(str(resumed.last_dir)).state_dict()
    for k in a:
        torch.testing.assert_close(a[k], b[k], rtol=1e-5, atol=1e-6)


def test_finetune_starts_from_the_checkpoint(labelled, tmp_path):
    pre = train(tiny(labelled, tmp_path / "pre", epochs=1))
    init = TactileEstimator.from_pretrained(str(pre.best_dir))
    # lr 0: the fine-tuned weights are the checkpoint's (BatchNorm running statistics aside)
    ft = train(tiny(labelled, tmp_path / "ft", stage="finetune", init_from=str(pre.best_dir), epochs=1, lr=0.0))
    tuned = TactileEstimator.from_pretrained(str(ft.last_dir))
    assert tuned.variant == init.variant and tuned.stats == init.stats
    for (name, p), q in zip(init.named_parameters(), tuned.parameters(), strict=True):
        torch.testing.assert_close(p, q, msg=name)
    with pytest.raises(ValueError, match="init_from"):
        train(tiny(labelled, tmp_path / "x", stage="finetune"))


def test_joint_trains_on_both_datasets(labelled, tmp_path):
    cfg = tiny(labelled, tmp_path / "joint", stage="joint", epochs=1,
               finetune_dataset=DatasetConfig(REPO_ID, str(labelled)))
    one = tiny(labelled, tmp_path / "one", epochs=1)
    assert train(cfg).train_frames_per_epoch == 2 * train(one).train_frames_per_epoch


def test_training_refuses_a_validation_split_without_events(labelled, tmp_path, monkeypatch):
    ds = open_dataset(REPO_ID, labelled)
    val = [2]
    onsets, slipping = validation_support(ds, val, 1)
    # a naive count over the label columns: rising edges of every finger's onset pulses, slipping frames
    c = ds.columns([schema.LABEL_ONSET_KEY, schema.LABEL_SLIP_KEY], val)
    on = c[schema.LABEL_ONSET_KEY] > 0.5
    assert onsets == int(on[0].sum() + (on[1:] & ~on[:-1]).sum()) > 0
    assert slipping == int((c[schema.LABEL_SLIP_KEY] > 0.5).sum()) > 0

    class Quiet:  # a validation episode in which no finger ever touches anything
        root = "quiet/dataset"

        def columns(self, keys, episodes):
            return {k: np.zeros((50, schema.NUM_FINGERS)) for k in keys}

    with pytest.raises(VibeactDataError, match="quiet/dataset.*hold no onset event and no slipping frame"):
        require_validation_events(Quiet(), [0])
    require_validation_events(Quiet(), [])  # no validation split at all: nothing to refuse (best = last)
    # train() asks before it trains: nothing is written
    monkeypatch.setattr(train_module, "validation_support", lambda *a: (0, 0))
    with pytest.raises(VibeactDataError, match="hold no onset event"):
        train(tiny(labelled, tmp_path / "run"))
    assert not (tmp_path / "run" / "best").exists() and not (tmp_path / "run" / "last").exists()


def test_test_episodes_are_neither_trained_nor_validated_on(labelled, tmp_path):
    cfg = tiny(labelled, tmp_path / "held", epochs=1, test_dataset=DatasetConfig(REPO_ID, str(labelled)),
               test_episodes=[1])
    report = train(cfg)
    assert 1 not in report.val_episodes and all(1 not in eps for eps in report.train_episodes)
    assert sorted(report.val_episodes + report.train_episodes[0]) == [0, 2]
    # another dataset than the test dataset keeps all its episodes
    other = tiny(labelled, tmp_path / "other", epochs=1, test_dataset=DatasetConfig(REPO_ID, "/elsewhere"),
                 test_episodes=[1])
    kept = train(other)
    assert sorted(kept.val_episodes + kept.train_episodes[0]) == [0, 1, 2]


def test_cached_features_train_as_computing_them_every_step(labelled, tmp_path):
    runs = [train(tiny(labelled, tmp_path / name, precision="float32", cache_features=cache))
            for name, cache in (("cached", True), ("fresh", False))]
    cached, fresh = ([h[k] for h in r.history for k in ("train_loss", "val_loss")] for r in runs)
    np.testing.assert_allclose(cached, fresh, rtol=1e-5)


def test_feature_cache_computes_each_window_once():
    loads: list[list] = []

    def load(keys):
        loads.append(list(keys))
        return [{schema.AUDIO_KEY: torch.full((8, 4), float(i)), schema.AUDIO_PAD_KEY: torch.zeros(4, dtype=torch.bool),
                 schema.LABEL_SLIP_KEY: torch.full((4,), float(i))} for _, i in keys]

    def features(audio, pad):  # a stand-in transform: the window's mean as "log-mel", twice it as amplitude
        mean = audio.mean(dim=(1, 2))
        return mean.view(-1, 1, 1, 1).expand(-1, 8, 2, 3), (2 * mean).view(-1, 1, 1).expand(-1, 8, 4)

    cache = train_module.FeatureCache(1 << 20)
    cpu = torch.device("cpu")
    first = cache.batch([(0, 3), (0, 5)], load, features, cpu, [schema.LABEL_SLIP_KEY])
    second = cache.batch([(0, 5), (0, 7), (0, 3)], load, features, cpu, [schema.LABEL_SLIP_KEY])
    assert loads == [[(0, 3), (0, 5)], [(0, 7)]] and (cache.hits, cache.misses) == (2, 3)
    assert first[train_module.LOGMEL][:, 0, 0, 0].tolist() == [3.0, 5.0]
    assert second[train_module.AMPLITUDE][:, 0, 0].tolist() == [10.0, 14.0, 6.0]
    assert second[schema.LABEL_SLIP_KEY][:, 0].tolist() == [5.0, 7.0, 3.0]
    full = train_module.FeatureCache(0)  # no room: every window is recomputed, batches stay right
    full.batch([(0, 1)], load, features, cpu, [schema.LABEL_SLIP_KEY])
    again = full.batch([(0, 1)], load, features, cpu, [schema.LABEL_SLIP_KEY])
    assert loads[-2:] == [[(0, 1)], [(0, 1)]] and again[train_module.LOGMEL][0, 0, 0, 0] == 1.0


def test_bf16_and_fp32_predictions_agree_within_the_stated_bound(randomize_batchnorm):
    from vibeact.audio.features import compute_feature_stats

    torch.manual_seed(0)
    g = torch.Generator().manual_seed(0)
    gain = 10 ** (torch.rand(8, 8, 1, generator=g) * 2 - 3)  # -60..-20 dB per window and microphone
    audio = torch.randn(8, 8, 9600, generator=g) * gain
    model = TactileEstimator("se_ih").eval()
    model.set_feature_stats(compute_feature_stats([audio]))
    randomize_batchnorm(model, g)  # BatchNorm statistics of a trained model, not a fresh one's identity
    batch = {schema.AUDIO_KEY: audio, schema.AUDIO_PAD_KEY: torch.zeros(8, 9600, dtype=torch.bool)}
    cpu = torch.device("cpu")
    with torch.no_grad():
        f32 = train_module.network(model, batch, "float32", cpu)
        bf16 = train_module.network(model, batch, "bfloat16", cpu)
        plain = model(audio)
    for key in f32:
        torch.testing.assert_close(f32[key], plain[key])  # the float32 path is the model's own forward
        assert bf16[key].dtype == torch.float32  # the loss always sees float32
        scale = float(f32[key].abs().max())
        assert float((f32[key] - bf16[key]).abs().max()) <= train_module.BF16_BOUND["relative"] * scale, key
        assert not torch.equal(f32[key], bf16[key])  # the bfloat16 path did run in bfloat16
    assert train_module.resolve_precision("float32", cpu) == "float32"
    assert train_module.resolve_precision("auto", torch.device("cuda")) == "float32"  # the CUDA path stays fp32
    with pytest.raises(ValueError, match="precision"):
        train_module.resolve_precision("fp8", cpu)


def test_evaluate_scores_labels_and_truth(labelled, tmp_path):
    ds = open_dataset(REPO_ID, labelled)
    model = TactileEstimator("se_sh")
    ev = evaluate_all(model, ds, [0], frame_stride=10)
    assert ev.truth is not None and ev.frames == len(range(0, int(np.diff(ds.episode_bounds[0])[0]), 10))
    assert len(evaluate(model, ds, [0], against="truth", frame_stride=10)) == schema.NUM_FINGERS
    text = ev.table()
    assert "vs labels" in text and "vs world truth" in text and "mean" in text


def test_cosine_and_quick_preset():
    assert cosine_factor(0, 10) == 1.0 and cosine_factor(5, 10) == pytest.approx(0.5) and cosine_factor(10, 10) == 0
    cfg = quick(TrainConfig(epochs=7))
    assert cfg.epochs == 7 and cfg.frames_per_episode == 16  # explicit flags win over the preset


def test_recipes_take_lerobot_style_flags(labelled, tmp_path, capsys, load_recipe):
    import draccus

    train_recipe, eval_recipe = load_recipe("train_estimator"), load_recipe("eval_estimator")
    flags = [f"--dataset.repo_id={REPO_ID}", f"--dataset.root={labelled}"]
    parsed = draccus.parse(train_recipe.TrainEstimatorConfig, args=[
        *flags, "--dataset.revision=vibeact-1.1", "--stage=finetune", "--init_from=some/ckpt", "--epochs=3",
        "--lr=3e-5", "--batch_size=8", "--output_dir=x", "--device=cuda", "--resume=true", "--quick=true"])
    assert (parsed.dataset.repo_id, parsed.dataset.root, parsed.dataset.revision) == (REPO_ID, str(labelled),
                                                                                    "vibeact-1.1")
    assert (parsed.stage, parsed.init_from, parsed.epochs, parsed.lr, parsed.batch_size, parsed.device,
            parsed.resume, parsed.quick) == ("finetune", "some/ckpt", 3, 3e-5, 8, "cuda", True, True)
    assert draccus.parse(train_recipe.TrainEstimatorConfig, args=[]).epochs == 100  # the paper's default

    out = tmp_path / "recipe"
    argv = ["--stage=pretrain", *flags, "--quick=true", "--epochs=2", "--frames_per_episode=4", "--batch_size=4",
            "--stats_windows=12", "--val_fraction=0.34", "--variant=se_sh", f"--output_dir={out}", "--device=cpu",
            "--progress=false", "--lr=1e-3"]
    first = train_recipe.main([*argv, "--stop_after=1"])
    assert first.epochs_done == 1 and (out / "best" / "config.json").exists()
    again = train_recipe.main([*argv, "--resume=true"])
    assert [h["epoch"] for h in again.history] == [1, 2]  # continued from the saved epoch
    ev = eval_recipe.main([f"--checkpoint={out / 'best'}", *flags, "--episodes=all", "--frame_stride=10",
                           "--device=cpu", f"--audio_cache_dir={tmp_path / 'cache'}"])
    assert ev.frames > 0
    text = capsys.readouterr().out
    assert "vs labels" in text and "vs world truth" in text and "index" in text and "thumb" in text


def test_warmup_then_cosine_over_the_remaining_steps():
    # warm-up 1/4, 2/4, 3/4, 4/4 of the lr, then a cosine over the 6 steps left: 0.5 (1 + cos(pi k / 6))
    got = [cosine_factor(s, 10, warmup=4) for s in range(11)]
    assert got[:4] == pytest.approx([0.25, 0.5, 0.75, 1.0])
    assert got[4:] == pytest.approx([1.0, 0.9330127, 0.75, 0.5, 0.25, 0.0669873, 0.0])


def test_fixed_frames_and_onset_repeat(labelled):
    ds = open_dataset(REPO_ID, labelled)
    src = train_module._Source(ds, [0, 1, 2], train_module.LABEL_SAMPLE_KEYS)
    onset = ds.columns([schema.LABEL_ONSET_KEY], [0, 1, 2])[schema.LABEL_ONSET_KEY] > 0.5
    onset_frames = np.flatnonzero(onset.any(axis=1))  # the windows follow the episodes' frames in order
    assert len(onset_frames), "the example session has contact onsets"
    cfg = TrainConfig(frame_stride=7, fixed_frames=True, onset_repeat=2)
    orders = [train_module._epoch_order([src], cfg, epoch) for epoch in (0, 1)]
    assert sorted(orders[0]) == sorted(orders[1]) and orders[0] != orders[1]  # the same frames, a new order
    free = [train_module._epoch_order([src], TrainConfig(frame_stride=7), epoch) for epoch in (0, 1, 2)]
    assert len({tuple(sorted(o)) for o in free}) > 1  # without fixed_frames the stride's offset is redrawn
    counts = np.bincount([i for _, i in orders[0]], minlength=len(src.windows))
    extra = np.zeros_like(counts)
    extra[onset_frames] = 2
    strided = counts - extra  # what is left is the stride's draw: one frame in 7 per episode, once each
    assert set(np.unique(strided)) <= {0, 1}
    lengths = src.windows.episode_to - src.windows.episode_from
    assert np.ceil(lengths / 7).sum() - len(lengths) <= strided.sum() <= np.ceil(lengths / 7).sum()


def test_the_fused_optimizer_makes_the_plain_adamw_update():
    torch.manual_seed(0)
    a = torch.nn.Sequential(torch.nn.Linear(5, 4), torch.nn.ReLU(), torch.nn.Linear(4, 2))
    b = torch.nn.Sequential(torch.nn.Linear(5, 4), torch.nn.ReLU(), torch.nn.Linear(4, 2))
    b.load_state_dict(a.state_dict())
    fused = train_module.make_optimizer(a, 1e-2, 0.01)
    assert fused.defaults["fused"]  # this torch has the CPU kernel: the comparison is not plain against plain
    plain = torch.optim.AdamW(b.parameters(), lr=1e-2, weight_decay=0.01, foreach=False)
    x = torch.randn(16, 5)
    for _ in range(5):
        for model, opt in ((a, fused), (b, plain)):
            opt.zero_grad()
            model(x).square().mean().backward()
            opt.step()
    for p, q in zip(a.parameters(), b.parameters(), strict=True):
        torch.testing.assert_close(p, q, rtol=1e-5, atol=1e-6)


def test_cpu_budget_preset_trains_a_tiny_model_end_to_end(labelled, tmp_path, load_recipe):
    recipe = load_recipe("train_estimator")
    flags = [f"--dataset.repo_id={REPO_ID}", f"--dataset.root={labelled}", "--variant=se_sh", "--device=cpu",
             f"--output_dir={tmp_path / 'run'}", "--progress=false", "--val_fraction=0.34", "--budget=cpu"]
    parsed = draccus_parse(recipe, flags)
    train_module.budget(parsed, "cpu")
    preset = train_module.BUDGETS["cpu"]["pretrain"]
    assert (parsed.max_steps, parsed.warmup_steps, parsed.onset_repeat, parsed.fixed_frames) == (
        preset["max_steps"], preset["warmup_steps"], preset["onset_repeat"], True)
    # the preset with tiny sizes given on the command line (explicit flags win over the preset)
    report = recipe.main([*flags, "--max_steps=5", "--warmup_steps=2", "--batch_size=4", "--frame_stride=30",
                          "--stats_windows=12", "--val_frame_stride=10"])
    state = json.loads((report.last_dir / STATE_FILE).read_text())
    assert state["step"] == 5  # stopped at max_steps, inside an epoch if need be
    lr = preset["lr"]
    assert report.history[-1]["lr"] == pytest.approx(lr * cosine_factor(5, 5, 2), abs=1e-12) == 0.0
    assert TactileEstimator.from_pretrained(str(report.best_dir)).stats.fitted
    with pytest.raises(ValueError, match="budget"):
        train_module.budget(TrainConfig(), "gpu-farm")


def draccus_parse(recipe, flags):
    import draccus

    return draccus.parse(recipe.TrainEstimatorConfig, args=flags)


def test_cpu_budget_recipe_runs_end_to_end(labelled, tmp_path, load_recipe):
    """recipes/cpu_budget.py --quick: pretrain, fine-tune, probe and a table with every row (the example
    session stands in for all three sets: the world-B rows only have to be there)."""
    recipe = load_recipe("cpu_budget")
    data = [f"--{name}.repo_id={REPO_ID}" for name in ("fixed", "moving", "world_b")]
    data += [f"--{name}.root={labelled}" for name in ("fixed", "moving", "world_b")]
    result = recipe.main([*data, f"--output_dir={tmp_path / 'cpu'}", "--progress=false", "--quick=true",
                          "--test_fraction=0.34"])
    assert len(result["test_episodes"]) == 1  # one of the three episodes held out
    assert [h["lr"] for h in result["finetune_history"]][-1] == 0.0  # the schedule ran to its end
    got = {(r["episodes"].split()[0], r["model"], r["vs"]) for r in result["rows"]}
    assert got == {(s, m, v) for s in ("A", "B") for m in ("network", "probe") for v in ("truth", "labels")}
    assert json.loads((tmp_path / "cpu" / "results.json").read_text())["rows"] == result["rows"]



def test_slip_pos_weight_scales_the_slip_term_of_slipping_frames():
    """At logit 0 a frame's BCE is log 2 (by hand); a slipping frame's is weighted by slip_pos_weight, a
    non-slipping one is not: the paper's 0.5 unless the config sets it."""
    out = {"onset_logit": torch.zeros(2, 4), "slip_logit": torch.zeros(2, 4), "magnitude": torch.zeros(2, 4)}
    batch = {schema.LABEL_ONSET_KEY: torch.zeros(2, 4), schema.LABEL_SLIP_SPEED_KEY: torch.zeros(2, 4),
             schema.LABEL_SLIP_KEY: torch.tensor([[1.0, 1.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]])}
    log2 = float(np.log(2.0))
    for weight, expected in ((None, [0.5, 0.75, 1.0, 1.0]), (10.0, [10.0, 5.5, 1.0, 1.0])):
        slip = train_module.training_loss(TrainConfig(slip_pos_weight=weight)).terms(out, batch)["slip"]
        np.testing.assert_allclose(slip.numpy(), np.array(expected) * log2, rtol=1e-6)


def test_augmentation_feeds_augmented_windows_past_the_feature_cache(labelled, tmp_path, monkeypatch):
    """With augmentation on, every training batch arrives as audio (not as cached features) and the network
    gets features that differ from the clean windows' (the model's fixed feature statistics)."""
    from vibeact.estimator.augment import AugmentConfig, Augmenter

    seen = []
    real = Augmenter.features

    def spy(self, model, batch, logmel_key, amplitude_key):
        out = real(self, model, batch, logmel_key, amplitude_key)
        with torch.no_grad():
            clean, _ = model.features(batch[schema.AUDIO_KEY], batch[schema.AUDIO_PAD_KEY])
        seen.append(float((out[logmel_key] - clean).abs().max()))
        return out

    monkeypatch.setattr(Augmenter, "features", spy)
    aug = AugmentConfig(enabled=True, noise_bank=8, noise_prob=1.0)
    report = train(tiny(labelled, tmp_path / "run", augment=aug))
    assert len(seen) >= 2 and min(seen) > 0.1
    assert all(np.isfinite(h["train_loss"]) for h in report.history)
    bank = train_module.noise_bank([train_module._Source(open_dataset(REPO_ID, labelled), [0, 1],
                                                         train_module.LABEL_SAMPLE_KEYS)],
                                   TrainConfig(augment=AugmentConfig(noise_bank=5)))
    assert bank.shape == (5, schema.NUM_MICROPHONES, schema.AUDIO_WINDOW_SAMPLES)


def test_cpu_budget_passes_augmentation_flags_to_both_stages(load_recipe):
    import draccus

    recipe = load_recipe("cpu_budget")
    cfg = draccus.parse(recipe.CpuBudgetConfig, args=["--augment.enabled=true", "--augment.gain_db=[-3,3]",
                                                      "--augment.channel_dropout=0.2"])
    for stage in ("pretrain", "finetune"):
        tc = recipe.stage_config(cfg, stage, [], dataset=cfg.fixed, init_from="x" if stage == "finetune" else None)
        assert tc.augment.enabled and tuple(tc.augment.gain_db) == (-3.0, 3.0) and tc.augment.channel_dropout == 0.2
    off = recipe.stage_config(draccus.parse(recipe.CpuBudgetConfig, args=[]), "pretrain", [], dataset=cfg.fixed)
    assert not off.augment.enabled
