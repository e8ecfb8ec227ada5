"""The policy side: PointNet + MLP extractor, the PPO configuration (parameter count, pickle-free
save/reload), and the train / eval recipes on a tiny dummy env with the rig's observation contract."""

from __future__ import annotations

import math
import shutil
import sys

import gymnasium as gym
import numpy as np
import pytest
import torch
from dummy_rig import DUMMY_ID, VARIANT_DIMS, DummyRigEnv  # registers the env

from vibeact.policy.extractor import VibeActExtractor
from vibeact.policy.pointnet import PointNet
from vibeact.policy.ppo import (
    TACTILE_VARIANTS,
    PPOConfig,
    build_policy,
    count_parameters,
    load_ppo,
    make_ppo,
    observation_space,
    save_ppo,
)


@pytest.fixture(autouse=True)
def _few_threads():
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


def _batch(space: gym.spaces.Dict, b: int = 3) -> dict[str, torch.Tensor]:
    return {k: torch.as_tensor(np.stack([s.sample() for _ in range(b)])) for k, s in space.items()}


# ── extractor ──────────────────────────────────────────────────────────────────────────────────────
@pytest.mark.parametrize("variant", list(TACTILE_VARIANTS))
def test_extractor_shapes_for_every_tactile_variant(variant):
    space = observation_space(VARIANT_DIMS[variant], proprio_dim=46, num_points=64)
    assert ("tactile" in space.spaces) == (variant != "none")
    fe = VibeActExtractor(space, pointnet_dims=(16, 32), pointnet_out=24, proprio_dims=(32, 16), tactile_dims=(8,))
    assert set(fe.branches) == set(space.spaces)
    out = fe(_batch(space, 5))
    assert out.shape == (5, fe.features_dim)
    assert fe.features_dim == 24 + 16 + (8 if variant != "none" else 0)


def test_extractor_builds_from_any_subset_of_keys_and_rejects_unknown_ones():
    full = observation_space(12, proprio_dim=10, num_points=16)
    only_pc = gym.spaces.Dict({"point_cloud": full["point_cloud"]})
    fe = VibeActExtractor(only_pc, pointnet_out=0, pointnet_dims=(8, 12))
    assert fe(_batch(only_pc, 2)).shape == (2, 12)
    with pytest.raises(ValueError, match="camera_image"):
        VibeActExtractor(gym.spaces.Dict({**full.spaces, "camera_image": full["proprio"]}))
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        VibeActExtractor(gym.spaces.Dict({"point_cloud": gym.spaces.Box(-1, 1, (16, 4), np.float32)}))


def test_pointnet_is_permutation_invariant_and_ignores_missing_points():
    torch.manual_seed(0)
    net = PointNet((16, 32), 8).eval()
    pts = torch.randn(4, 50, 3)
    pts[:, 40:] = 0.0  # missing points
    perm = torch.randperm(50)
    with torch.no_grad():
        y, y_perm = net(pts), net(pts[:, perm])
        y_fewer = net(pts[:, :40])  # the same cloud without its missing rows
        y_other = net(torch.randn(4, 50, 3))
        y_empty = net(torch.zeros(2, 50, 3))
    torch.testing.assert_close(y_perm, y, rtol=0, atol=1e-6)
    torch.testing.assert_close(y_fewer, y, rtol=0, atol=1e-6)
    assert (y - y_other).abs().max() > 1e-3  # not a constant function
    assert torch.isfinite(y_empty).all()


# ── PPO configuration ──────────────────────────────────────────────────────────────────────────────
def test_parameter_count_is_about_378k_for_the_23d_action_space():
    policy = build_policy(action_dim=23, tactile_dim=12)
    counts = count_parameters(policy)
    assert abs(counts["total"] - 378_000) <= 0.1 * 378_000, counts
    assert counts["total"] == sum(p.numel() for p in policy.parameters())
    assert counts["extractor"] + counts["actor"] + counts["critic"] == counts["total"]
    assert counts["actor.head"] == counts["critic.head"]  # symmetric heads
    assert torch.count_nonzero(policy.log_std) == 0 and policy.log_std.shape == (23,)  # log σ starts at 0
    assert PPOConfig().batch_size == 768 and PPOConfig().n_envs * PPOConfig().n_steps == 3072


def _obs_batch(env: DummyRigEnv, n: int, seed: int) -> dict[str, np.ndarray]:
    env.reset(seed=seed)
    obs = [env._obs() for _ in range(n)]
    return {k: np.stack([o[k] for o in obs]) for k in obs[0]}


def test_short_ppo_run_saves_and_reloads_without_unpickling(tmp_path, monkeypatch):
    from stable_baselines3.common.vec_env import DummyVecEnv

    venv = DummyVecEnv([lambda: DummyRigEnv("onset+slip") for _ in range(2)])
    cfg = PPOConfig(n_envs=2, n_steps=16, batch_size=768, n_epochs=2)
    model = make_ppo(venv, cfg, seed=0, device="cpu")
    assert model.batch_size == 32  # capped at one rollout
    model.learn(total_timesteps=64)  # 2 updates of 2 × 16 steps
    assert model.num_timesteps == 64
    path = save_ppo(model, tmp_path / "policy", cfg)
    assert path == tmp_path / "policy.zip"

    obs = _obs_batch(DummyRigEnv("onset+slip"), 6, seed=3)
    obs["proprio"][0] *= 50  # a far-out state: the mean may leave the box, the action may not
    before, _ = model.predict(obs, deterministic=True)

    import cloudpickle

    def refuse(*_a, **_k):
        raise AssertionError("load_ppo unpickled something")

    monkeypatch.setattr(cloudpickle, "loads", refuse)
    again = load_ppo(path, device="cpu")
    after, _ = again.predict(obs, deterministic=True)
    np.testing.assert_array_equal(after, before)
    assert after.shape == (6, 5) and np.all(np.abs(after) <= 1.0)
    assert again.n_steps == 16 and again.gamma == pytest.approx(0.99) and again.target_kl == pytest.approx(0.02)
    assert count_parameters(again)["total"] == count_parameters(model)["total"]


# ── recipes ────────────────────────────────────────────────────────────────────────────────────────
TINY = ["--n_envs=2", "--vec=dummy", "--n_steps=16", "--batch_size=16", "--n_epochs=1", "--eval_episodes=2",
        "--device=cpu", "--progress=false", f"--env_id={DUMMY_ID}", "--policy.pointnet_dims=[16,32]",
        "--policy.pointnet_out=16", "--policy.head_dims=[32,32]"]


def test_train_recipe_writes_eval_csv_checkpoints_and_curve_and_resumes(tmp_path, load_recipe):
    from vibeact.policy.evaluate import read_eval_csv

    train = load_recipe("train_policy")
    out = tmp_path / "cube_rotation" / "full" / "seed0"
    argv = [*TINY, "--task=cube_rotation", "--tactile=full", "--seed=0", f"--output_dir={out}", "--eval_every=32"]
    train.main([*argv, "--total_steps=64"])
    for name in ("eval.csv", "best.zip", "last.zip", "learning_curve.png"):
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    assert (out / "learning_curve.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    rows = read_eval_csv(out / "eval.csv")
    assert [r["timesteps"] for r in rows] == [32, 64]
    assert all(0.0 <= r["success_rate"] <= 1.0 and 0.0 <= r["drop_rate"] <= 1.0 for r in rows)
    assert all(math.isfinite(r["mean_return"]) and r["episodes"] == 2 for r in rows)

    train.main([*argv, "--total_steps=96", "--resume=true"])
    assert [r["timesteps"] for r in read_eval_csv(out / "eval.csv")] == [32, 64, 96]
    assert load_ppo(out / "last.zip", device="cpu").num_timesteps == 96


def test_a_killed_run_resumes_from_its_checkpoint_and_drops_the_rows_logged_after_it(tmp_path, load_recipe):
    from stable_baselines3.common.callbacks import BaseCallback

    from vibeact.policy.evaluate import read_eval_csv

    train = load_recipe("train_policy")
    out = tmp_path / "run"
    argv = [*TINY, "--task=cube_rotation", "--tactile=full", "--seed=0", f"--output_dir={out}", "--eval_every=0"]

    seen: list[int] = []

    class LastZipAtRolloutEnd(BaseCallback):  # runs after the evaluator's rollout-end hook
        def _on_step(self) -> bool:
            return True

        def _on_rollout_end(self) -> None:
            seen.append(load_ppo(out / "last.zip", device="cpu").num_timesteps if (out / "last.zip").exists()
                        else -1)
            if self.num_timesteps == 64:  # saved at the rollout's end, before the update on that rollout
                shutil.copy(out / "last.zip", tmp_path / "at64_before_update.zip")

    # one rollout is 2 envs × 16 steps: checkpoints every 32 steps land at every rollout end, with no evaluation
    train.train(train.draccus.parse(train.TrainPolicyConfig, args=[*argv, "--total_steps=64",
                                                                       "--checkpoint_every=32"]),
                callbacks=[LastZipAtRolloutEnd()])
    assert seen == [32, 64]
    shutil.copy(out / "last.zip", tmp_path / "at64.zip")

    train.main([*argv, "--total_steps=96", "--resume=true"])
    assert [r["timesteps"] for r in read_eval_csv(out / "eval.csv")] == [64, 96]
    # the run is "killed" after logging 96 but before its checkpoint: last.zip is still the one at 64
    shutil.copy(tmp_path / "at64.zip", out / "last.zip")
    train.main([*argv, "--total_steps=128", "--resume=true"])
    assert [r["timesteps"] for r in read_eval_csv(out / "eval.csv")] == [64, 128]
    steps = [int(line.split(",")[0]) for line in (out / "train.csv").read_text().splitlines()[1:]]
    assert steps == [32, 64, 96, 128]  # 96 logged once: by the training that reached it again
    # one updates.csv row per PPO update, at the step count it ran at; 96 logged once; the last row is the
    # final update's: its action std is the saved policy's
    rows = [line.split(",") for line in (out / "updates.csv").read_text().splitlines()]
    assert [int(r[0]) for r in rows[1:]] == [32, 64, 96, 128]
    last = dict(zip(rows[0], map(float, rows[-1]), strict=True))
    final = load_ppo(out / "last.zip", device="cpu")
    assert last["std"] == pytest.approx(float(final.policy.log_std.detach().exp().mean()), rel=1e-5)
    assert 0 <= last["clip_fraction"] <= 1 and last["n_updates"] > 0
    # resumed from a checkpoint taken before the update at 64: that update never happens in the resumed run,
    # so its row (logged by the lost training) goes, though its step count is the checkpoint's
    shutil.copy(tmp_path / "at64_before_update.zip", out / "last.zip")
    train.main([*argv, "--total_steps=128", "--resume=true"])
    rows = [line.split(",") for line in (out / "updates.csv").read_text().splitlines()[1:]]
    assert [int(r[0]) for r in rows] == [32, 96, 128]
    counts = [int(r[1]) for r in rows]
    assert counts == sorted(set(counts))  # no update counted twice
    assert not list(out.glob(".*tmp*"))  # no temporary checkpoint left behind


def test_eval_recipe_prints_the_success_table_over_tasks_variants_and_seeds(tmp_path, capsys, load_recipe):
    train, evaluate = load_recipe("train_policy"), load_recipe("eval_policy")
    runs = tmp_path / "policies"
    for task, tactile, seed in [("cube_rotation", "full", 0), ("cube_rotation", "full", 1),
                                ("cube_rotation", "none", 0), ("peg_climb", "onset", 0)]:
        train.main([*TINY, f"--task={task}", f"--tactile={tactile}", f"--seed={seed}", "--total_steps=32",
                    "--eval_every=0", f"--output_dir={runs / task / tactile / f'seed{seed}'}"])
    capsys.readouterr()
    header, rows = evaluate.main([f"--runs_dir={runs}", "--episodes=2", f"--env_id={DUMMY_ID}"])
    text = capsys.readouterr().out
    assert header == ["task", "none", "onset", "onset+slip", "full", "dense", "dense+smoother"]
    assert [r[0] for r in rows] == ["peg_climb", "cube_rotation"]  # the paper's task order
    cube = dict(zip(header, rows[1], strict=True))
    assert "±" in cube["full"] and "±" in cube["none"] and cube["dense"] == "—"
    assert all(h in text for h in header) and "cube_rotation" in text
    assert (runs / "success_table.csv").is_file() and (runs / "success_table.md").is_file()
    assert len((runs / "runs.csv").read_text().strip().splitlines()) == 1 + 4
    assert (runs / "curves_cube_rotation.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_learning_curve_is_drawn_without_matplotlib(tmp_path, monkeypatch):
    from vibeact.policy.evaluate import EvalStats, append_eval_row, plot_learning_curve

    csv_path = tmp_path / "eval.csv"
    for t, s in [(100, 0.0), (200, 0.5), (300, float("nan"))]:
        append_eval_row(csv_path, t, EvalStats(-1.0 + t / 100, 0.1, s, 0.0, 4))
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # import matplotlib → ImportError
    png = plot_learning_curve(csv_path, tmp_path / "curve.png", "no matplotlib")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.slow
def test_eval_recipe_saves_evaluation_episodes_as_a_dataset(tmp_path, capsys, load_recipe):
    from vibeact.data.dataset import open_dataset

    train, evaluate = load_recipe("train_policy"), load_recipe("eval_policy")
    runs = tmp_path / "policies"
    real_env = [a for a in TINY if not a.startswith("--env_id")]
    train.main([*real_env, "--task=cube_rotation", "--tactile=full", "--total_steps=32", "--eval_every=0",
                f"--output_dir={runs / 'cube_rotation' / 'full' / 'seed0'}"])
    capsys.readouterr()
    evaluate.main([f"--runs_dir={runs}", "--episodes=1", "--save_episodes=1"])
    root = runs / "episodes" / "cube_rotation_full_seed0" / "dataset"
    ds = open_dataset("local/eval_cube_rotation_full_seed0", root)
    assert ds.num_episodes == 1 and ds.meta.history[0]["op"] == "ingest"
    assert "recorded" in capsys.readouterr().out


def test_policy_zip_says_its_task_and_tactile_variant(tmp_path, load_recipe):
    from vibeact.policy.ppo import policy_task_and_variant

    run = tmp_path / "run"
    load_recipe("train_policy").main([*TINY, "--task=peg_climb", "--tactile=onset", "--total_steps=32",
                                      "--eval_every=0", f"--output_dir={run}"])
    assert policy_task_and_variant(run / "last.zip") == ("peg_climb", "onset")
    (tmp_path / "other.zip").write_bytes((run / "last.zip").read_bytes()[:0] or b"PK\x05\x06" + b"\x00" * 18)
    with pytest.raises(ValueError, match="not a policy saved by"):
        policy_task_and_variant(tmp_path / "other.zip")


# ── throughput path (issue 13): precision, shared encoder, worker vec env ─────────────────────────────
def _linear(i: int, o: int) -> int:
    return i * o + o


def test_shared_encoder_counts_the_papers_parameters():
    # Worked from the layer sizes (ours: the paper gives only the totals, ~378K with ~11 % in the encoder and
    # ~89 % in the two heads, for the 23-D action space with the 12-D tactile vector).
    pointnet = _linear(3, 32) + _linear(32, 64) + _linear(64, 64) + _linear(64, 256)  # 128+2112+4160+16640
    proprio = _linear(46, 128) + _linear(128, 64)  # 6016 + 8256
    tactile = _linear(12, 64) + _linear(64, 64)  # 832 + 4160
    encoder = pointnet + proprio + tactile
    features = 256 + 64 + 64
    head = _linear(features, 256) + _linear(256, 256)
    heads = 2 * head + _linear(256, 23) + 23 + _linear(256, 1)  # actor, critic, action mean, log σ, value
    assert (pointnet, proprio, tactile, encoder, heads) == (23_040, 14_272, 4_992, 42_304, 334_895)
    assert abs(encoder + heads - 378_000) / 378_000 < 0.01
    assert round(100 * encoder / (encoder + heads)) == 11 and round(100 * heads / (encoder + heads)) == 89

    policy = build_policy(action_dim=23, tactile_dim=12)
    counts = count_parameters(policy)
    assert counts["extractor.point_cloud"] == pointnet and counts["extractor"] == encoder
    assert counts["total"] == encoder + heads
    # one encoder for actor and critic, run once per minibatch
    assert policy.share_features_extractor and policy.pi_features_extractor is policy.vf_features_extractor
    assert "extractor (critic copy)" not in counts
    calls = []
    policy.features_extractor.branches["point_cloud"].register_forward_hook(lambda *a: calls.append(1))
    obs = _batch(policy.observation_space, 16)
    policy.evaluate_actions(obs, torch.zeros(16, 23))
    assert len(calls) == 1


def test_pointnet_masked_max_equals_a_per_cloud_max_over_valid_points():
    torch.manual_seed(1)
    net = PointNet((8, 16), 12, torch.nn.ELU).eval()
    pts = torch.randn(5, 20, 3)
    pts[0, :7] = 0.0  # leading missing points: the first valid point is not row 0
    pts[1, ::2] = 0.0
    pts[2] = 0.0  # no valid point at all
    pts[3, -1] = 0.0
    with torch.no_grad():
        got = net(pts)
        for b in range(5):
            keep = pts[b].abs().sum(-1) > 0
            pooled = net.point_mlp(pts[b, keep]).max(dim=0).values if keep.any() else torch.zeros(16)
            torch.testing.assert_close(got[b], net.project(pooled), rtol=0, atol=1e-6)


@pytest.mark.parametrize("chunk", [1, 40, 10_000])
def test_pointnet_gradients_equal_a_full_backward_through_every_point(monkeypatch, chunk):
    # The reference: every point through the MLP with autograd, missing points dropped per cloud, a plain max.
    from vibeact.policy import pointnet

    monkeypatch.setattr(pointnet, "CHUNK_POINTS", chunk)  # 1: a cloud per chunk; 40: two clouds; all at once
    torch.manual_seed(2)
    net = PointNet((8, 16), 12, torch.nn.ELU)
    pts = torch.randn(6, 20, 3)
    pts[0, :7] = 0.0
    pts[1, ::2] = 0.0
    pts[2] = 0.0
    weights = torch.randn(6, 12)

    (net(pts) * weights).sum().backward()
    got = {n: p.grad.clone() for n, p in net.named_parameters()}
    net.zero_grad()
    outs = []
    for b in range(6):
        keep = pts[b].abs().sum(-1) > 0
        pooled = net.point_mlp(pts[b, keep]).max(dim=0).values if keep.any() else torch.zeros(16)
        outs.append(net.project(pooled))
    (torch.stack(outs) * weights).sum().backward()
    for n, p in net.named_parameters():
        torch.testing.assert_close(got[n], p.grad, rtol=1e-5, atol=1e-6, msg=n)
    assert got["point_mlp.0.weight"].abs().sum() > 0  # the per-point layers did receive gradient


def test_precision_auto_is_bf16_only_where_the_cpu_has_native_bf16(tmp_path, monkeypatch):
    from vibeact.policy import precision as prec

    info = tmp_path / "cpuinfo"
    info.write_text("processor\t: 0\nflags\t\t: fpu sse2 avx2 avx512f avx512_bf16 amx_tile amx_bf16\n")
    assert prec.cpu_bf16_flags(str(info)) == ("amx_bf16", "avx512_bf16")
    plain = tmp_path / "cpuinfo-avx2"
    plain.write_text("processor\t: 0\nflags\t\t: fpu sse2 avx avx2 fma\n")
    assert prec.cpu_bf16_flags(str(plain)) == ()
    assert prec.cpu_bf16_flags(str(tmp_path / "absent")) == ()
    monkeypatch.setattr(prec, "cpu_bf16_flags", lambda: ("amx_bf16",))
    assert prec.resolve_precision("auto", "cpu") == "bf16"
    monkeypatch.setattr(prec, "cpu_bf16_flags", lambda: ())
    assert prec.resolve_precision("auto", "cpu") == "fp32"
    assert prec.resolve_precision("bf16", "cpu") == "bf16" and prec.resolve_precision("fp32", "cpu") == "fp32"
    with pytest.raises(ValueError, match="precision"):
        prec.resolve_precision("fp16", "cpu")


def test_bf16_and_fp32_give_the_same_actions_and_values_within_bound():
    torch.manual_seed(0)
    policy = build_policy(action_dim=23, tactile_dim=12).eval()
    space = policy.observation_space
    rng = np.random.default_rng(0)
    obs = {k: torch.as_tensor(rng.uniform(-1, 1, (64, *s.shape)).astype(np.float32)) for k, s in space.items()}
    obs["point_cloud"][:, -20:] = 0.0
    out = {}
    for p in ("fp32", "bf16"):
        policy.features_extractor.precision = p
        with torch.no_grad():
            feats = policy.extract_features(obs)
            latent_pi, latent_vf = policy.mlp_extractor(feats)
            out[p] = (feats, policy.action_net(latent_pi), policy.value_net(latent_vf))
    # bf16 keeps 8 significant bits (unit round-off 2^-9 ≈ 0.2 %); over the extractor's ≤ 4 autocast layers
    # the error grows to about 1 % of the signal's scale, so we allow 3 % of the fp32 output's RMS.
    for name, a, b in zip(("features", "action mean", "value"), out["fp32"], out["bf16"], strict=True):
        assert b.dtype == torch.float32, name
        scale = a.pow(2).mean().sqrt()
        err = (a - b).abs().max()
        assert err <= 0.03 * scale, (name, float(err), float(scale))
        assert err > 0, name  # the bf16 branch really ran in bf16


def test_worker_vec_env_steps_like_a_dummy_vec_env():
    from stable_baselines3.common.vec_env import DummyVecEnv

    from vibeact.policy.vec_env import WorkerVecEnv

    fns = [lambda: DummyRigEnv("onset", episode_length=4) for _ in range(5)]
    ref, venv = DummyVecEnv(fns), WorkerVecEnv(fns, n_workers=2, start_method="fork")
    try:
        assert [len(s) for s in venv.slices] == [3, 2]
        for v in (ref, venv):
            v.seed(7)
        obs_r, obs_w = ref.reset(), venv.reset()
        for k in obs_r:
            np.testing.assert_array_equal(obs_w[k], obs_r[k])
        rng = np.random.default_rng(0)
        ended = []
        for _ in range(6):  # crosses an episode end: auto-reset and terminal_observation
            a = rng.uniform(-1, 1, (5, 5)).astype(np.float32)
            (o_r, r_r, d_r, i_r), (o_w, r_w, d_w, i_w) = ref.step(a), venv.step(a)
            for k in o_r:
                np.testing.assert_array_equal(o_w[k], o_r[k])
            np.testing.assert_array_equal(r_w, r_r)
            np.testing.assert_array_equal(d_w, d_r)
            assert [sorted(i) for i in i_w] == [sorted(i) for i in i_r]
            if d_w.all():
                ended.append(i_w[0])
                for k in o_r:
                    np.testing.assert_array_equal(i_w[3]["terminal_observation"][k], i_r[3]["terminal_observation"][k])
        assert len(ended) == 1 and "terminal_observation" in ended[0]
        venv.set_attr("episode_length", 9, indices=[1, 4])
        assert venv.get_attr("episode_length") == [4, 9, 4, 4, 9]
        assert venv.env_method("get_wrapper_attr", "episode_length", indices=[4, 0]) == [9, 4]
    finally:
        venv.close()
        ref.close()


def test_checkpoint_trained_on_the_new_path_loads_and_acts_identically(tmp_path):
    from vibeact.policy.ppo import policy_metadata
    from vibeact.policy.vec_env import WorkerVecEnv

    venv = WorkerVecEnv([lambda: DummyRigEnv("full") for _ in range(4)], n_workers=2, start_method="fork")
    try:
        cfg = PPOConfig(n_envs=4, n_steps=8, batch_size=16, n_epochs=2)
        model = make_ppo(venv, cfg, seed=0, device="cpu", precision="bf16")
        model.learn(total_timesteps=64)
    finally:
        venv.close()
    path = save_ppo(model, tmp_path / "bf16", cfg)
    assert policy_metadata(path)["precision"] == "bf16"
    obs = _obs_batch(DummyRigEnv("full"), 8, seed=5)
    before, _ = model.predict(obs, deterministic=True)
    again = load_ppo(path, device="cpu", precision="bf16")
    np.testing.assert_array_equal(again.predict(obs, deterministic=True)[0], before)
    as_fp32 = load_ppo(path, device="cpu", precision="fp32")
    assert as_fp32.policy.features_extractor.precision == "fp32"
    np.testing.assert_allclose(as_fp32.predict(obs, deterministic=True)[0], before, rtol=0, atol=0.05)
