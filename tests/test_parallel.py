"""Where tasks run (vibeact.parallel): this process, local worker processes and Ray tasks give the same results;
a failing task is named and the others' results are kept; the data jobs on Ray equal the local path."""

from __future__ import annotations

import os

import numpy as np
import pytest

from vibeact import schema
from vibeact.cli import main
from vibeact.clone import label as label_mod
from vibeact.clone.label import label_dataset
from vibeact.data.dataset import open_dataset
from vibeact.data.ingest import ingest
from vibeact.errors import VibeactDataError
from vibeact.parallel import TaskFailedError, Where, run_tasks
from vibeact.synth.session import synthesize

# ── tasks (module level: the workers import them by name) ───────────────────────────────────────────

_PREPARED: list[int] = []


def _prepare(offset: int) -> None:
    _PREPARED.append(offset)


def _work(i: int, x: np.ndarray) -> tuple[int, np.ndarray, tuple[int, int]]:
    """``x`` squared plus the prepared offset, and which process did it after how many preparations."""
    if i == 3:
        raise ArithmeticError(f"no luck with {i}")
    if i == 5:
        raise VibeactDataError("bad frame", file="f.parquet", episode=i, field="x")
    return i, x * x + _PREPARED[-1], (os.getpid(), len(_PREPARED))


def _run(where: Where, items: list[int]) -> tuple[dict[str, tuple], BaseException | None]:
    got: dict[str, tuple] = {}
    try:
        run_tasks(_work, ((f"episode {i}", (i, np.arange(4.0) + i)) for i in items), where=where, total=len(items),
                  on_result=got.__setitem__, setup=_prepare, setup_args=(10,), progress=False)
    except Exception as exc:  # noqa: BLE001
        return got, exc
    return got, None


def _expected(i: int) -> np.ndarray:
    return (np.arange(4.0) + i) ** 2 + 10


BACKENDS = {"serial": Where(), "processes": Where(workers=2), "ray": Where(ray="auto")}


@pytest.mark.parametrize("backend", list(BACKENDS))
def test_every_backend_gives_the_same_results_and_names_the_failed_task(backend, request):
    if backend == "ray":
        request.getfixturevalue("ray_local")
    got, err = _run(BACKENDS[backend], [0, 1, 2, 3, 4])
    assert sorted(got) == ["episode 0", "episode 1", "episode 2", "episode 4"]  # the others' results came back
    for name, (i, y, _) in got.items():
        assert name == f"episode {i}"
        np.testing.assert_array_equal(y, _expected(i))
    assert isinstance(err, TaskFailedError) and isinstance(err, VibeactDataError)
    assert [n for n, _ in err.failures] == ["episode 3"] and isinstance(err.failures[0][1], ArithmeticError)
    assert str(err).startswith("episode 3: ArithmeticError: no luck with 3") and "4 of 5 tasks" in str(err)


@pytest.mark.parametrize("backend", ["serial", "ray"])
def test_a_located_data_error_is_raised_as_it_is_and_several_failures_are_listed(backend, request):
    if backend == "ray":
        request.getfixturevalue("ray_local")
    got, err = _run(BACKENDS[backend], [5, 6])
    assert list(got) == ["episode 6"]
    assert type(err) is VibeactDataError and err.episode == 5 and err.field == "x" and "f.parquet" in str(err)
    got, err = _run(BACKENDS[backend], [3, 5, 6])
    assert isinstance(err, TaskFailedError) and sorted(n for n, _ in err.failures) == ["episode 3", "episode 5"]
    assert "and 1 more" in str(err) and "1 of 3 tasks" in str(err)


def test_setup_runs_once_per_process_and_job(ray_local):
    got, _ = _run(Where(ray="auto"), [0, 1, 2, 4, 6, 7, 8, 9])
    prepared: dict[int, set[int]] = {}
    for *_, (pid, count) in got.values():
        prepared.setdefault(pid, set()).add(count)
    assert all(len(c) == 1 for c in prepared.values()), prepared  # no process prepared twice within the job
    _PREPARED.clear()
    got, _ = _run(Where(), [0, 1, 2])
    assert _PREPARED == [10]  # this process: prepared once for the three tasks


def test_the_tasks_are_read_lazily(ray_local):
    made: list[int] = []

    def tasks():
        for i in range(40):
            made.append(i)
            yield f"task {i}", (i, np.zeros(2))

    seen: list[int] = []

    def on_result(_name, result):
        seen.append(len(made))

    run_tasks(_work, (t for t in tasks() if t[1][0] not in (3, 5)), where=Where(ray="auto"), total=38,
              on_result=on_result, setup=_prepare, setup_args=(0,), progress=False)
    assert len(seen) == 38
    assert seen[0] <= 2 * 2 + 2  # when the first result came back, about two per CPU had been read, not 40


# ── the data jobs: Ray tasks against the local path ────────────────────────────────────────────────


def _same_dataset(a, b) -> None:
    assert (a.num_episodes, a.num_frames, a.episode_tasks()) == (b.num_episodes, b.num_frames, b.episode_tasks())
    keys = sorted(a.features)
    assert keys == sorted(b.features)
    ca, cb = a.columns(keys), b.columns(keys)
    for k in keys:
        np.testing.assert_array_equal(ca[k], cb[k], err_msg=k)
    for e in range(a.num_episodes):
        np.testing.assert_array_equal(a.audio.episode_audio(e), b.audio.episode_audio(e), err_msg=f"episode {e}")


def test_synth_ingest_and_label_on_ray_equal_the_local_path(ray_local, tmp_path, monkeypatch):
    local, cluster = tmp_path / "local", tmp_path / "ray"
    # synth: two short sessions, the same bytes whoever wrote them
    a = synthesize("fixed-object", 14 / 60, 7, local / "raw", session_seconds=7.0, progress=False)
    b = synthesize("fixed-object", 14 / 60, 7, cluster / "raw", session_seconds=7.0, ray="auto", progress=False)
    assert [p.name for p in a] == [p.name for p in b] == ["fixed-object-7-000", "fixed-object-7-001"]
    for pa, pb in zip(a, b, strict=True):
        names = sorted(f.name for f in pa.iterdir())
        assert names == sorted(f.name for f in pb.iterdir()) and "audio.flac" in names
        for n in names:
            assert (pa / n).read_bytes() == (pb / n).read_bytes(), n

    # ingest: the same dataset
    ingest([local / "raw"], "test/local", local / "ds", progress=False)
    ingest([cluster / "raw"], "test/local", cluster / "ds", ray="auto", progress=False)
    ds_local, ds_ray = open_dataset("test/local", local / "ds"), open_dataset("test/local", cluster / "ds")
    _same_dataset(ds_local, ds_ray)
    assert ds_local.num_episodes >= 2

    # label: two local workers against Ray tasks through the CLI, after an interrupted local run (resume)
    two = label_dataset(ds_local, local / "labelled", workers=2, progress=False)
    real = label_mod._label_one

    def interrupted(episode, *args):
        if episode == 1:
            raise KeyboardInterrupt
        return real(episode, *args)

    monkeypatch.setattr(label_mod, "_label_one", interrupted)
    with pytest.raises(KeyboardInterrupt):
        label_dataset(ds_ray, cluster / "labelled", progress=False)
    monkeypatch.setattr(label_mod, "_label_one", real)
    assert main(["label", "--repo-id", "test/local", "--root", str(cluster / "ds"), "--out",
                 str(cluster / "labelled"), "--ray", "auto"]) == 0
    assert not (cluster / ".labelled.label").exists()
    assert open_dataset("test/local", cluster / "labelled").meta.content_version == two.content_version
    _same_dataset(open_dataset("test/local", two.root), open_dataset("test/local", cluster / "labelled"))
    labels = open_dataset("test/local", two.root).columns([schema.LABEL_CONTACT_KEY])[schema.LABEL_CONTACT_KEY]
    assert labels.any()  # the comparison is between labels, not between empty columns


def test_a_failing_episode_is_named_the_others_are_staged_and_ray_resumes(ray_local, ingested, tmp_path, capsys,
                                                                          monkeypatch):
    ds = open_dataset(ingested.repo_id, ingested.root)
    assert ds.num_episodes == 3
    out = tmp_path / "labelled"
    real = label_mod._label_one

    def broken(episode, *args):
        if episode == 1:
            raise FloatingPointError("the replay diverged")
        return real(episode, *args)

    monkeypatch.setattr(label_mod, "_label_one", broken)
    argv = ["label", "--repo-id", ingested.repo_id, "--root", str(ingested.root), "--out", str(out)]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]  # after the progress bar
    assert err.startswith("error: episode 1: FloatingPointError: the replay diverged") and "2 of 3" in err
    staged = sorted(p.name for p in (tmp_path / ".labelled.label").glob("episode-*.npz"))
    assert staged == ["episode-000000.npz", "episode-000002.npz"] and not out.exists()

    monkeypatch.setattr(label_mod, "_label_one", real)
    report = label_dataset(ds, out, ray="auto", progress=False)
    assert report.resumed == 2 and report.episodes == 3
    fresh = label_dataset(ds, tmp_path / "fresh", progress=False)
    _same_dataset(open_dataset(ingested.repo_id, out), open_dataset(ingested.repo_id, fresh.root))
