"""One writer per dataset root (vibeact.data.lock): refusals, stale locks, leftovers of killed runs.

The concurrency tests use real processes. A writer is held at a known point by a gate: the child process
wraps ``_place_audio`` (called inside the temporary root, after the first episode is saved) so that it
announces itself and waits for a file to appear; nothing else of the writer is changed.
"""

from __future__ import annotations

import json
import os
import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

import vibeact
from vibeact.clone.label import label_dataset
from vibeact.data.dataset import open_dataset
from vibeact.data.example import write_example_session
from vibeact.data.hub import push_dataset
from vibeact.data.ingest import ingest
from vibeact.data.lock import DatasetLock, dataset_lock, lock_path
from vibeact.data.tools import delete_episodes, split_dataset
from vibeact.deploy.record import RunRecorder, partial_dir
from vibeact.errors import DatasetBusyError, VibeactDataError

REPO = "vibeact-tests/lock"
SRC = str(Path(vibeact.__file__).resolve().parent.parent)

GATED_CLI = """
import sys, time
from pathlib import Path
import vibeact.data.writer as writer
gate, here = Path(sys.argv[1]), Path(sys.argv[2])
place = writer._place_audio
def gated(src, dst):
    place(src, dst)
    here.write_text("inside")
    while not gate.exists():
        time.sleep(0.05)
writer._place_audio = gated
from vibeact.cli import main
sys.exit(main(sys.argv[3:]))
"""

HOLDER = """
import sys
from vibeact.data.lock import dataset_lock
with dataset_lock(sys.argv[1], job="holder-test"):
    print("held", flush=True)
    sys.stdin.read()
"""


def _env() -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [SRC, os.environ.get("PYTHONPATH")]))}


def _python(code: str, *args, **kwargs) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-c", code, *map(str, args)], env=_env(), text=True, **kwargs)


def _wait_for(path: Path, proc: subprocess.Popen, timeout: float = 300.0) -> None:
    t0 = time.monotonic()
    while not path.exists():
        assert proc.poll() is None, f"the writer exited early ({proc.returncode})"
        assert time.monotonic() - t0 < timeout, f"{path} never appeared"
        time.sleep(0.05)


@pytest.fixture(scope="module")
def raw(tmp_path_factory) -> Path:
    base = tmp_path_factory.mktemp("lock_raw")
    write_example_session(base / "s0", seconds=2.0, episodes=2, seed=21)
    return base


@pytest.fixture
def holder(tmp_path):
    """Start a process holding the lock of a root; yields (root, process); the process ends on exit."""
    procs = []

    def start(root: Path) -> subprocess.Popen:
        p = _python(HOLDER, root, stdin=subprocess.PIPE, stdout=subprocess.PIPE)
        assert p.stdout.readline().strip() == "held"
        procs.append(p)
        return p

    yield start
    for p in procs:
        p.stdin.close()
        p.wait(timeout=60)


def _holder_named(text: str, root: Path, pid: int, job: str) -> None:
    assert str(root) in text
    assert f"{job} (pid {pid} on host {socket.gethostname()}, started " in text
    assert re.search(r"started \d{4}-\d\d-\d\dT\d\d:\d\d:\d\d\+00:00", text)


def _contents(root: Path) -> dict[str, object]:
    """Every file of a dataset: parquet as frames, JSON parsed without its clock times, the rest as bytes."""
    out: dict[str, object] = {}
    for p in sorted(root.rglob("*")):
        rel = str(p.relative_to(root))
        if p.suffix == ".parquet":
            out[rel] = pd.read_parquet(p)
        elif p.suffix == ".json":
            out[rel] = json.loads(re.sub(r'"time": "[^"]*"', '"time": null', p.read_text()))
        elif p.is_file():
            out[rel] = p.read_bytes()
    return out


def _assert_same_files(a: Path, b: Path) -> None:
    ca, cb = _contents(a), _contents(b)
    assert sorted(ca) == sorted(cb)
    for k in ca:
        if isinstance(ca[k], pd.DataFrame):
            pd.testing.assert_frame_equal(ca[k], cb[k], obj=k)
        else:
            assert ca[k] == cb[k], k


def test_two_concurrent_ingests_one_refused_the_other_equal_to_a_lone_run(raw, tmp_path):
    root, gate, here = tmp_path / "ds", tmp_path / "go", tmp_path / "inside"
    args = ["ingest", raw, "--repo-id", REPO, "--root", root]
    first = _python(GATED_CLI, gate, here, *args, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    _wait_for(here, first)  # the first ingest is inside its temporary root, holding the lock
    assert not root.exists()  # a reader meanwhile finds no dataset, never a half-written one
    with pytest.raises(VibeactDataError, match="no dataset here"):
        open_dataset(REPO, root)

    second = subprocess.run([sys.executable, "-m", "vibeact.cli", *map(str, args)], env=_env(), text=True,
                            capture_output=True, timeout=300)
    assert second.returncode == 2
    lines = second.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"error: {root}: dataset root is locked by ")
    _holder_named(lines[0], root, first.pid, "ingest")

    gate.touch()
    out, err = first.communicate(timeout=300)
    assert first.returncode == 0, err
    ingest([raw], REPO, tmp_path / "lone", progress=False)
    _assert_same_files(root, tmp_path / "lone")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ds", "go", "inside", "lone"]  # no lock, no staging


def test_a_killed_writer_leaves_a_lock_the_next_run_takes_over(raw, tmp_path, capsys):
    root, gate, here = tmp_path / "ds", tmp_path / "never", tmp_path / "inside"
    writer = _python(GATED_CLI, gate, here, "ingest", raw, "--repo-id", REPO, "--root", root,
                     stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    _wait_for(here, writer)
    writer.send_signal(signal.SIGKILL)
    writer.wait(timeout=60)
    left = json.loads(lock_path(root).read_text())
    assert (left["pid"], left["job"]) == (writer.pid, "ingest")
    orphan = root.with_name(f".{root.name}.writing-{writer.pid}")
    assert orphan.is_dir()  # what the issue measured: 124 MB of it after a killed labelling run

    capsys.readouterr()
    report = ingest([raw], REPO, root, progress=False)
    messages = [m for m in capsys.readouterr().err.splitlines() if m.startswith("warning: ")]
    assert any("took over the stale lock" in m and f"pid {writer.pid} " in m for m in messages), messages
    assert any(str(orphan) in m and "removed" in m for m in messages), messages
    assert report.resumed_sessions == 1  # the killed run had staged the session
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ds", "inside"]
    ingest([raw], REPO, tmp_path / "lone", progress=False)
    _assert_same_files(root, tmp_path / "lone")


def test_every_writing_tool_is_refused_while_another_process_holds_the_root(two_sessions, holder, tmp_path):
    out = tmp_path / "out"
    proc = holder(out)
    with pytest.raises(DatasetBusyError) as err:
        delete_episodes(two_sessions, [0], out)
    _holder_named(str(err.value), out, proc.pid, "holder-test")
    assert err.value.holder.pid == proc.pid
    with pytest.raises(DatasetBusyError):
        label_dataset(two_sessions, out, progress=False)
    assert sorted(p.name for p in tmp_path.iterdir()) == [f".{out.name}.lock"]  # nothing written, nothing staged


def test_split_holds_every_output_root_before_writing_any(two_sessions, holder, tmp_path):
    holder(tmp_path / "splits" / "b")
    with pytest.raises(DatasetBusyError, match="splits/b"):
        split_dataset(two_sessions, {"a": [0], "b": [1]}, tmp_path / "splits")
    assert not (tmp_path / "splits" / "a").exists()


def test_lock_is_reentrant_in_one_process_and_removed_after(tmp_path):
    root = tmp_path / "ds"
    with dataset_lock(root, job="outer"):
        with dataset_lock(root, job="inner"):
            assert json.loads(lock_path(root).read_text())["job"] == "outer"
        assert lock_path(root).exists()
    assert not lock_path(root).exists()
    with dataset_lock(root, job="again"):  # free again
        pass


def _fake_lock(root: Path, **holder) -> None:
    entry = {"pid": os.getpid(), "host": socket.gethostname(), "job": "old", "started": "2026-01-01T00:00:00+00:00",
             "proc_start": None, **holder}
    lock_path(root).write_text(json.dumps(entry))


def test_a_reused_pid_is_a_stale_lock(tmp_path, capsys):
    root = tmp_path / "ds"
    # the parent runs, but it is not the process that took the lock: its start time differs
    _fake_lock(root, pid=os.getppid(), proc_start=1)
    with DatasetLock(root, "new"):
        assert json.loads(lock_path(root).read_text())["pid"] == os.getpid()
    (line,) = capsys.readouterr().err.splitlines()
    assert line.startswith(f"warning: {lock_path(root)}: took over the stale lock of {root} left by old (pid "
                           f"{os.getppid()} on host") and line.endswith("that process is gone")


def test_a_lock_of_another_host_is_never_taken_over(tmp_path):
    root = tmp_path / "ds"
    _fake_lock(root, host="elsewhere.example", pid=1)
    with pytest.raises(DatasetBusyError) as err:
        DatasetLock(root, "new").acquire()
    text = str(err.value)
    assert "pid 1 on host elsewhere.example" in text and f"delete {lock_path(root)}" in text
    assert "\n" not in text


def test_a_completed_labelling_run_removes_writing_folders_of_dead_runs(two_sessions, tmp_path):
    out = tmp_path / "labelled"
    dead = subprocess.Popen(["true"])
    dead.wait()
    orphan = out.with_name(f".{out.name}.writing-{dead.pid}")
    (orphan / "data").mkdir(parents=True)
    (orphan / "data" / "file-000.parquet").write_bytes(b"x" * 1000)
    report = label_dataset(two_sessions, out, progress=False)
    assert report.root == out and out.is_dir()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["labelled"]
    assert open_dataset(two_sessions.repo_id, out).has_labels


def test_record_and_push_are_refused_while_another_process_holds_their_root(holder, tmp_path):
    run = tmp_path / "run"
    proc = holder(run)
    with pytest.raises(DatasetBusyError) as err:
        RunRecorder(run, task="t")
    _holder_named(str(err.value), run, proc.pid, "holder-test")
    assert not partial_dir(run).exists()
    holder(tmp_path / "ds")
    with pytest.raises(DatasetBusyError):
        push_dataset(tmp_path / "ds", "someone/ds")  # refused before any Hub call


def test_a_recorder_holds_its_lock_until_the_run_ends(tmp_path):
    run = tmp_path / "run"
    recorder = RunRecorder(run, task="t")
    assert json.loads(lock_path(run).read_text())["job"] == "record"
    with pytest.raises(FileExistsError, match="being recorded there now by record"):
        RunRecorder(run, task="t")  # same process: the lock re-enters, the live partial folder refuses
    recorder.abort()
    assert not lock_path(run).exists() and not partial_dir(run).exists()
