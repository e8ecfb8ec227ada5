import json
import re
import tomllib
from pathlib import Path

import pytest

from vibeact.cli import main
from vibeact.data.dataset import open_dataset
from vibeact.data.example import write_example_session
from vibeact.errors import VibeactDataError


def test_ingest_info_split_delete_merge(tmp_path, capsys):
    raw = write_example_session(tmp_path / "raw" / "s0", seconds=2.5, episodes=3, seed=4)
    root = tmp_path / "ds"
    assert main(["ingest", str(tmp_path / "raw"), "--repo-id", "t/cli", "--root", str(root)]) == 0
    assert "3 episodes" in capsys.readouterr().out

    assert main(["info", "--repo-id", "t/cli", "--root", str(root)]) == 0
    out = capsys.readouterr().out
    for expected in ("content 1.0", "observation.audio.fingertips", "ingest", "observation.object_pose.cube",
                     "index-1, index-2"):
        assert expected in out

    assert main(["split", "--repo-id", "t/cli", "--root", str(root), "--split", "a=0,2", "--split", "b=1",
                 "--out", str(tmp_path / "splits")]) == 0
    assert open_dataset("t/cli_a", tmp_path / "splits" / "a").num_episodes == 2

    assert main(["delete", "--repo-id", "t/cli", "--root", str(root), "--episodes", "0-1",
                 "--out", str(tmp_path / "del")]) == 0
    assert open_dataset("t/cli", tmp_path / "del").num_episodes == 1

    assert main(["merge", f"t/cli@{root}", f"t/cli@{tmp_path / 'del'}", "--out", str(tmp_path / "m"),
                 "--out-repo-id", "t/m"]) == 0
    assert open_dataset("t/m", tmp_path / "m").num_episodes == 4

    assert main(["label", "--repo-id", "t/cli", "--root", str(root), "--out", str(tmp_path / "lab")]) == 0
    out = capsys.readouterr().out
    assert "content version 1.1" in out and "index" in out
    assert open_dataset("t/cli", tmp_path / "lab").has_labels

    # bad input: a clear message and exit status 2, nothing written
    info = json.loads((raw / "session.json").read_text())
    info["audio"]["channels"] = info["audio"]["channels"][:6]
    (raw / "session.json").write_text(json.dumps(info))
    assert main(["ingest", str(raw), "--repo-id", "t/bad", "--root", str(tmp_path / "bad")]) == 2
    err = capsys.readouterr().err
    assert "session.json" in err and "audio.channels" in err
    assert not (tmp_path / "bad").exists()


def test_deploy_sim_records_a_dataset(tmp_path, capsys):
    root = tmp_path / "run_ds"
    rc = main(["deploy", "--task=cube_rotation", "--tactile_source=simulated", "--episodes=1", "--episode_steps=12",
               f"--record.dir={tmp_path / 'run'}", "--record.repo_id=local/run", f"--record.root={root}"])
    assert rc == 0
    out = capsys.readouterr().out
    assert "success rate" in out and "missed 15 ms deadlines" in out
    ds = open_dataset("local/run", root)
    assert ds.num_episodes == 1


# ── errors, --version, draccus deploy flags ────────────────────────────────────────────────────────────


def _bad_arguments(tmp_path, ingested) -> dict[str, list[str]]:
    """One bad argument per subcommand (a folder that holds nothing, an episode past the end, ...)."""
    nowhere = str(tmp_path / "nowhere")
    ds = ["--repo-id", ingested.repo_id, "--root", str(ingested.root)]
    missing = ["--repo-id", "t/none", "--root", nowhere]
    return {
        "ingest": ["ingest", nowhere, "--repo-id", "t/x", "--root", str(tmp_path / "x")],
        "info": ["info", *missing],
        "push": ["push", *missing],
        "split": ["split", *ds, "--split", "a=0,7", "--out", str(tmp_path / "splits")],
        "delete": ["delete", *ds, "--episodes", "9", "--out", str(tmp_path / "del")],
        "merge": ["merge", f"t/a@{ingested.root}", f"t/b@{nowhere}", "--out", str(tmp_path / "m"),
                  "--out-repo-id", "t/m"],
        "label": ["label", *missing],
        "label-quality": ["label-quality", *missing],
        "synth": ["synth", "--kind", "fixed-object", "--minutes", "-1", "--out", str(tmp_path / "synth")],
        "viz": ["viz", *ds, "--episode", "99", "--save", str(tmp_path / "x.rrd")],
        "deploy": ["deploy", "--task", "nope"],
        "demo": ["demo", "--out", str(ingested.root / "meta" / "info.json")],
        "validate": ["validate", *missing],
        "attach-audio": ["attach-audio", *ds, "--from", nowhere],
    }


def test_every_subcommand_ends_bad_input_with_one_line_and_status_2(tmp_path, capsys, ingested):
    from vibeact.cli import build_parser

    cases = _bad_arguments(tmp_path, ingested)
    commands = set(build_parser()._subparsers._group_actions[0].choices)
    assert commands == set(cases), "every subcommand needs a bad-argument case here"
    for name, argv in cases.items():
        assert main(argv) == 2, name
        err = capsys.readouterr().err
        # progress bars may share stderr (they end in \r, not in a line of their own)
        lines = [line.rpartition("\r")[2] for line in err.splitlines() if "error: " in line]
        assert len(lines) == 1 and "Traceback" not in err, (name, err)
        assert re.search(r"(^|\])error: \S", lines[0]), (name, err)
    main(cases["deploy"])
    assert "task 'nope': expected one of" in capsys.readouterr().err
    main(cases["viz"])
    assert "episode 99" in capsys.readouterr().err


def test_debug_shows_the_traceback(tmp_path):
    with pytest.raises(ValueError, match="task 'nope'"):
        main(["--debug", "deploy", "--task", "nope"])
    with pytest.raises(VibeactDataError, match="no dataset here"):
        main(["info", "--repo-id", "t/none", "--root", str(tmp_path), "--debug"])


def test_version_is_the_packages(capsys):
    pyproject = tomllib.loads((Path(__file__).resolve().parents[1] / "pyproject.toml").read_text())
    with pytest.raises(SystemExit) as exit_:
        main(["--version"])
    assert exit_.value.code == 0
    assert capsys.readouterr().out.strip() == f"vibeact {pyproject['project']['version']}"


def test_deploy_flags_are_draccus_like_lerobot_record(tmp_path):
    from vibeact.cli import parse_deploy_config

    cfg = parse_deploy_config(["--backend=real", "--tactile_source=none", "--robot.arm_ip=10.0.0.7",
                               "--robot.camera.serial=123", "--safety.max_step_arm=0.01",
                               f"--record.dir={tmp_path / 'run'}", "--episodes=3"])
    assert (cfg.backend, cfg.tactile_source, cfg.episodes) == ("real", "none", 3)
    assert (cfg.robot.arm_ip, cfg.robot.hand_port, cfg.robot.camera.serial) == ("10.0.0.7", "/dev/ttyUSB0", "123")
    assert cfg.safety.max_step_arm == 0.01 and cfg.record.dir == tmp_path / "run"
    with pytest.raises(ValueError, match="record.repo_id and record.root go together"):
        parse_deploy_config(["--record.dir=run", "--record.repo_id=a/b"])
    with pytest.raises(ValueError, match="exists only with the sim backend"):
        parse_deploy_config(["--backend=real", "--tactile_source=simulated"])
    with pytest.raises(ValueError, match="safety.max_step_hand"):
        parse_deploy_config(["--safety.max_step_hand=0"])
    with pytest.raises(FileNotFoundError, match="no calibration file"):
        parse_deploy_config([f"--robot.camera.extrinsics={tmp_path / 'calib.json'}"])


def test_validate_and_attach_audio_commands(tmp_path, capsys, ingested):
    lerobot_edit = pytest.importorskip("lerobot.scripts.lerobot_edit_dataset")
    assert main(["validate", "--repo-id", ingested.repo_id, "--root", str(ingested.root)]) == 0
    assert capsys.readouterr().out.strip().endswith(": ok")
    edited = tmp_path / "edited"
    lerobot_edit.edit_dataset(lerobot_edit.EditDatasetConfig(
        operation=lerobot_edit.DeleteEpisodesConfig(episode_indices=[0]), repo_id=ingested.repo_id,
        root=str(ingested.root), new_root=str(edited), new_repo_id="t/edited"))
    assert main(["validate", "--repo-id", "t/edited", "--root", str(edited)]) == 2
    assert "vibeact attach-audio" in capsys.readouterr().out
    assert main(["attach-audio", "--repo-id", "t/edited", "--root", str(edited), "--from", str(ingested.root)]) == 0
    assert "2 episodes re-attached" in capsys.readouterr().out
    assert main(["validate", "--repo-id", "t/edited", "--root", str(edited)]) == 0


def test_a_recipe_ends_a_library_error_with_one_line_and_exit_2(tmp_path):
    """Recipes run as scripts speak like the CLI: one ``error:`` line naming what is wrong, status 2."""
    import subprocess
    import sys

    recipe = Path(__file__).resolve().parents[1] / "recipes" / "eval_estimator.py"
    missing = tmp_path / "nothing_here"
    cmd = [sys.executable, str(recipe), f"--checkpoint={missing}", "--dataset.repo_id=x/y", f"--dataset.root={missing}"]
    r = subprocess.run(cmd, capture_output=True, text=True, cwd=tmp_path, timeout=300)
    lines = [line for line in r.stderr.splitlines() if line.strip()]
    assert r.returncode == 2 and len(lines) == 1 and lines[0].startswith("error: ") and str(missing) in lines[0]
    r = subprocess.run([*cmd, "--debug"], capture_output=True, text=True, cwd=tmp_path, timeout=300)
    assert r.returncode == 1 and "Traceback" in r.stderr
