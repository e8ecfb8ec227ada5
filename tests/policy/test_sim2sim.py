"""recipes/sim2sim.py end to end at a tiny budget: record on simulated tactile, label, train, deploy three ways."""

from __future__ import annotations

import json
from pathlib import Path

import pytest


@pytest.mark.slow
def test_sim2sim_records_labels_trains_and_compares_tactile_sources(tmp_path, capsys, load_recipe):
    run = tmp_path / "policy"
    load_recipe("train_policy").main(["--task=cube_rotation", "--tactile=full", "--n_envs=2", "--vec=dummy",
                                  "--n_steps=16", "--batch_size=16", "--n_epochs=1", "--total_steps=32",
                                  "--eval_every=0", "--eval_episodes=1", "--device=cpu", "--progress=false",
                                  "--policy.pointnet_dims=[16,32]", "--policy.pointnet_out=16",
                                  "--policy.head_dims=[32,32]", f"--output_dir={run}"])
    out = tmp_path / "s2s"
    result = load_recipe("sim2sim").main([f"--policy={run / 'last.zip'}", f"--none_policy={run / 'last.zip'}",
                                      f"--out={out}", "--record_episodes=2", "--eval_episodes=1",
                                      "--episode_steps=40", "--epochs=1", "--frames_per_episode=16",
                                      "--progress=false"])
    assert [(r["policy"], r["tactile"]) for r in result["rows"]] == [
        ("policy", "simulated"), ("policy", "estimated"), ("policy", "none"), ("none-policy", "none")]
    assert (out / "estimator" / "best" / "model.safetensors").exists()
    assert json.loads((out / "sim2sim.json").read_text())["rows"][1]["tactile"] == "estimated"
    assert "estimated" in capsys.readouterr().out


def test_a_recording_stopped_early_is_refused_not_trained_on(tmp_path, load_recipe, monkeypatch):
    """A watchdog stop during the recording leaves fewer episodes than asked: the recipe must say so (file,
    count, reason), move the recording out of the way so the next run records anew, and not label or train."""
    from types import SimpleNamespace

    sim2sim = load_recipe("sim2sim")
    out = tmp_path / "s2s"

    def fake_deploy(cfg):  # what deploy() leaves behind when its watchdog stops the recording
        cfg.record.dir.mkdir(parents=True)
        Path(cfg.record.root).mkdir(parents=True)
        one = SimpleNamespace(steps=300, success=True, dropped=False, stopped="stall", reward=1.0)
        return SimpleNamespace(episodes=[one], success_rate=1.0)

    monkeypatch.setattr(sim2sim, "deploy", fake_deploy)
    with pytest.raises(RuntimeError, match=r"dataset: the recording stopped after 1 of 12 episodes "
                                           r"\(watchdog: stall\).*moved to .*rejected-"):
        sim2sim.main([f"--out={out}", "--record_episodes=12", "--progress=false"])
    assert not (out / "raw").exists() and not (out / "dataset").exists()
    (rejected,) = out.glob("rejected-*")
    assert (rejected / "raw").is_dir() and (rejected / "dataset").is_dir()
    assert not (out / "dataset_labelled").exists()
