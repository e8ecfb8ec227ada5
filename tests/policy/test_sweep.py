"""recipes/sweep.py on a local Ray instance: a 2 tasks × 2 variants × 1 seed grid of tiny PPO runs on the dummy
env, checked against train_policy.py run in this process."""

from __future__ import annotations

import pytest
import torch
from dummy_rig import DUMMY_ID

from vibeact.policy.evaluate import read_eval_csv
from vibeact.policy.ppo import load_ppo

STEPS, EVAL_EVERY = 1024, 512  # 4 trials: a few thousand steps in all
POLICY = ["--policy.pointnet_dims=[16,32]", "--policy.pointnet_out=16", "--policy.head_dims=[32,32]"]
TRAIN = ["--n_envs=2", "--vec=dummy", "--n_steps=64", "--batch_size=64", "--n_epochs=1", "--eval_episodes=2",
         "--device=cpu", "--progress=false", f"--env_id=dummy_rig:{DUMMY_ID}", f"--eval_every={EVAL_EVERY}", *POLICY]


@pytest.fixture
def one_thread():
    n = torch.get_num_threads()
    torch.set_num_threads(1)  # as in a Ray worker (OMP_NUM_THREADS=1): the same float sums
    yield
    torch.set_num_threads(n)


def test_policy_grid_reports_resumes_and_matches_local_runs(ray_local, tmp_path, capsys, load_recipe, one_thread):
    train, sweep = load_recipe("train_policy"), load_recipe("sweep")
    runs = tmp_path / "policies"
    # an interrupted run of one cell: half its steps are done and checkpointed in its run folder
    half = runs / "peg_climb" / "full" / "seed0"
    train.main([*TRAIN, "--task=peg_climb", "--tactile=full", "--seed=0", f"--total_steps={EVAL_EVERY}",
                f"--output_dir={half}"])
    before = read_eval_csv(half / "eval.csv")
    # the reference for another cell: the same run in this process, start to end
    local = tmp_path / "local" / "cube_rotation" / "none" / "seed0"
    train.main([*TRAIN, "--task=cube_rotation", "--tactile=none", "--seed=0", f"--total_steps={STEPS}",
                f"--output_dir={local}"])
    capsys.readouterr()

    final, failed = sweep.main([
        "--tasks=[cube_rotation,peg_climb]", "--variants=[none,full]", "--seeds=[0]", "--cpus_per_trial=1",
        f"--runs_dir={runs}", f"--storage={tmp_path / 'tune'}", "--name=tiny", "--resume=true", "--eval_episodes=2",
        "--max_failures=0",
        *(f"--train.{a[2:]}" for a in TRAIN), f"--train.total_steps={STEPS}"])
    text = capsys.readouterr().out

    assert failed == []
    cells = {(t, v, 0) for t in ("cube_rotation", "peg_climb") for v in ("none", "full")}
    assert set(final) == cells
    for task, variant, seed in cells:
        run = runs / task / variant / f"seed{seed}"
        rows = read_eval_csv(run / "eval.csv")
        assert [r["timesteps"] for r in rows] == [EVAL_EVERY, STEPS], run
        assert load_ppo(run / "last.zip", device="cpu").num_timesteps == STEPS
        # what the trial reported last is the run's last evaluation
        m = final[(task, variant, seed)]
        assert m["timesteps"] == STEPS
        for k in ("success_rate", "drop_rate", "mean_return"):
            assert m[k] == pytest.approx(rows[-1][k]), (run, k)
    # a trial is train_policy.py, value for value
    want = read_eval_csv(local / "eval.csv")
    got = read_eval_csv(runs / "cube_rotation" / "none" / "seed0" / "eval.csv")
    assert got == want
    # the interrupted cell continued from its checkpoint: its first row is the one written before the sweep
    assert before == read_eval_csv(half / "eval.csv")[:1]

    # the gathered results: the trials' table, then eval_policy.py's table and curves over the runs folder
    assert "wall time per trial" in text
    assert (runs / "success_table.md").is_file() and (runs / "runs.csv").is_file()
    table = (runs / "success_table.md").read_text()
    assert "cube_rotation" in table and "peg_climb" in table and "±" in table
    for task in ("cube_rotation", "peg_climb"):
        assert (runs / f"curves_{task}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_bad_grid_is_refused_before_starting_ray(load_recipe):
    sweep = load_recipe("sweep")
    with pytest.raises(ValueError, match="not variants"):
        sweep.main(["--variants=[full,loud]"])
    with pytest.raises(ValueError, match="--grid"):
        sweep.main(["--grid=cnn"])
