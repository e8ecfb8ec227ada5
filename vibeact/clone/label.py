"""``vibeact label``: fill the label columns of a dataset by replaying it in the clone.

The labelled dataset is a new content version written beside the source (the source, and every earlier
version, stays as it is). Episodes are independent and replayed in worker processes; each finished episode
is staged (``.<out>.label/episode-NNNNNN.npz``) so an interrupted run resumes where it stopped. The
history entry records the clone model's hash, the rig, the replay and tactile parameters and the code
version, so labels can be traced to what made them.
"""

from __future__ import annotations

import concurrent.futures as cf
import copy
import dataclasses
import hashlib
import json
import multiprocessing
import shutil
import sys
import time
import warnings
from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numpy as np

from vibeact import schema, tactile
from vibeact.clone.onsets import OnsetParams, OnsetRefinement, refine_onsets
from vibeact.clone.replay import ContactExtractor, ReplayParams, replay_episode, replay_scene
from vibeact.clone.scene import ObjectPlacement, RigConfig, Scene, build_scene
from vibeact.data.dataset import VibeactDataset
from vibeact.data.lock import locks_output
from vibeact.data.meta import atomic_write_json
from vibeact.data.writer import EpisodeData, write_dataset
from vibeact.errors import VibeactDataError
from vibeact.metrics import rising_edges
from vibeact.parallel import TaskFailedError, Where, run_tasks


@dataclass
class LabelReport:
    """What a labelling run did."""

    root: Path
    content_version: str
    episodes: int
    resumed: int
    frames: int
    wall_seconds: float
    fps: float
    per_finger: list[dict] = field(default_factory=list)

    @property
    def realtime_factor(self) -> float:
        """Seconds of recording labelled per second of wall time."""
        return self.frames / self.fps / self.wall_seconds if self.wall_seconds else float("inf")

    def table(self) -> str:
        head = f"{'finger':<8} {'contact %':>9} {'slip %':>7} {'onsets':>6} {'slip p50':>9} {'p90':>7} {'p99':>7}"
        rows = [head, "-" * len(head)]
        for r in self.per_finger:
            rows.append(f"{r['finger']:<8} {100 * r['contact_fraction']:9.1f} {100 * r['slip_fraction']:7.1f} "
                        f"{r['onsets']:6d} {r['slip_p50_mm_s']:9.1f} {r['slip_p90_mm_s']:7.1f} "
                        f"{r['slip_p99_mm_s']:7.1f}")
        rows.append("(slip-speed percentiles in mm/s over slipping frames)")
        return "\n".join(rows)


def _placements(objects: tuple[str, ...], assets: dict[str, Path]) -> list[ObjectPlacement]:
    return [ObjectPlacement(name, asset=assets.get(name)) for name in objects]


def scene_for(ds: VibeactDataset, rig: RigConfig, assets: dict[str, Path] | None = None) -> Scene:
    """The clone scene of a dataset: the rig plus one body per tracked object (``assets/objects/<name>.xml``
    unless ``assets`` names another MJCF file for it)."""
    return build_scene(rig, _placements(ds.objects, assets or {}))


def _file_hash(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()[:16]


# ── worker side ────────────────────────────────────────────────────────────────────────────────────

_WORKER: dict = {}


def _init_worker(rig: RigConfig, objects: tuple[str, ...], assets: dict[str, Path], replay: ReplayParams) -> None:
    import scipy.signal  # noqa: F401  (the replay's velocity smoothing; imported once here, not in the first episode)

    scene = replay_scene(build_scene(rig, _placements(objects, assets)), replay)
    _WORKER.update(scene=scene, data=mujoco.MjData(scene.model), extractor=ContactExtractor(scene))


def _label_one(episode: int, columns: dict[str, np.ndarray], objects: tuple[str, ...], fps: float,
               replay: ReplayParams) -> tuple[int, dict[str, np.ndarray]]:
    poses = {name: columns[schema.object_pose_key(name)] for name in objects}
    result = replay_episode(_WORKER["scene"], columns[schema.STATE_KEY], columns[schema.VELOCITY_KEY], poses,
                            fps=fps, params=replay, data=_WORKER["data"], extractor=_WORKER["extractor"])
    return episode, {**result.as_columns(), "penetration": result.penetration.astype(np.float32)}


# ── parent side ────────────────────────────────────────────────────────────────────────────────────


def label_columns(raw: dict[str, np.ndarray], fps: float, params: tactile.TactileParams) -> dict[str, np.ndarray]:
    """All label columns from the raw ones (contact, normal force, slip speed)."""
    z = tactile.legacy_vector(raw[schema.LABEL_CONTACT_KEY] > 0.5, raw[schema.LABEL_SLIP_SPEED_KEY], fps, params)
    return {
        schema.LABEL_CONTACT_KEY: raw[schema.LABEL_CONTACT_KEY],
        schema.LABEL_NORMAL_FORCE_KEY: raw[schema.LABEL_NORMAL_FORCE_KEY],
        schema.LABEL_SLIP_SPEED_KEY: raw[schema.LABEL_SLIP_SPEED_KEY],
        schema.LABEL_ONSET_KEY: z[:, 2::3].astype(np.float32),
        schema.LABEL_SLIP_KEY: z[:, 0::3].astype(np.float32),
        schema.LABEL_TACTILE_KEY: z.astype(np.float32),
    }


def audio_onsets(ds: VibeactDataset, episode: int, raw: dict[str, np.ndarray],
                 onsets: OnsetParams) -> tuple[dict[str, np.ndarray], OnsetRefinement]:
    """Raw label columns of one episode with the contact onsets moved to the fingertip audio's transients."""
    a = ds.audio.episodes[episode]
    contact, report = refine_onsets(raw[schema.LABEL_CONTACT_KEY] > 0.5, ds.audio.episode_audio(episode), ds.fps,
                                    ds.audio.sample_rate, onsets, clock_scale=a.clock_scale)
    return {**raw, schema.LABEL_CONTACT_KEY: contact.astype(np.float32)}, report


def label_episodes(
    ds: VibeactDataset,
    episodes: list[int] | None = None,
    *,
    rig: RigConfig | None = None,
    replay: ReplayParams | None = None,
    params: tactile.TactileParams | None = None,
    object_assets: dict[str, Path] | None = None,
    onsets: OnsetParams | None = None,
    refinement: OnsetRefinement | None = None,
) -> Iterator[tuple[int, dict[str, np.ndarray]]]:
    """Label episodes in this process without writing anything: yields ``(episode, label columns)``.

    With ``onsets`` the contact onsets are refined with the audio; the counts are added to ``refinement``."""
    rig, replay, params = rig or RigConfig(), replay or ReplayParams(), params or tactile.TactileParams()
    scene = replay_scene(scene_for(ds, rig, object_assets), replay)
    data, extractor = mujoco.MjData(scene.model), ContactExtractor(scene)
    keys = [schema.STATE_KEY, schema.VELOCITY_KEY, *(schema.object_pose_key(o) for o in ds.objects)]
    for e in range(ds.num_episodes) if episodes is None else episodes:
        c = ds.columns(keys, [e])
        poses = {name: c[schema.object_pose_key(name)] for name in ds.objects}
        result = replay_episode(scene, c[schema.STATE_KEY], c[schema.VELOCITY_KEY], poses, fps=ds.fps,
                                params=replay, data=data, extractor=extractor)
        raw = result.as_columns()
        if onsets is not None:
            raw, rep = audio_onsets(ds, e, raw, onsets)
            if refinement is not None:
                refinement.merge(rep)
        yield e, label_columns(raw, ds.fps, params)


def _refinement(staging: Path, episodes: int) -> OnsetRefinement:
    total = OnsetRefinement()
    for e in range(episodes):
        with np.load(staging / f"episode-{e:06d}.npz") as z:
            total.merge(OnsetRefinement.from_array(z["onset_refinement"]))
    return total


def _summary(staging: Path, episodes: int) -> list[dict]:
    contact, slip, speed, onsets = [], [], [], np.zeros(schema.NUM_FINGERS, dtype=int)
    for e in range(episodes):
        with np.load(staging / f"episode-{e:06d}.npz") as z:
            contact.append(z[schema.LABEL_CONTACT_KEY] > 0.5)
            slip.append(z[schema.LABEL_SLIP_KEY] > 0.5)
            speed.append(z[schema.LABEL_SLIP_SPEED_KEY])
            onset = z[schema.LABEL_ONSET_KEY] > 0.5
            onsets += [len(rising_edges(onset[:, f])) for f in range(schema.NUM_FINGERS)]
    c, s, v = np.vstack(contact), np.vstack(slip), np.vstack(speed)
    rows = []
    for f, finger in enumerate(schema.FINGERS):
        sv = v[s[:, f], f] * 1000.0
        pct = np.percentile(sv, [50, 90, 99]) if len(sv) else np.zeros(3)
        rows.append({
            "finger": finger, "contact_fraction": float(c[:, f].mean()), "slip_fraction": float(s[:, f].mean()),
            "onsets": int(onsets[f]), "slip_p50_mm_s": float(pct[0]), "slip_p90_mm_s": float(pct[1]),
            "slip_p99_mm_s": float(pct[2]),
        })
    return rows


def _can_fork() -> bool:
    return sys.platform.startswith("linux") and "fork" in multiprocessing.get_all_start_methods()


def _replay_in_order(todo: list[int], task: Callable[[int], tuple], setup_args: tuple, workers: int,
                     save: Callable[[int, dict], None]) -> Iterator[int]:
    """Replay episodes ``todo`` (this process, or ``workers`` forked processes), stage each (``save``) and
    yield them in order. The scene is built here once; forked workers inherit it (copy-on-write), so they
    start in milliseconds and run only MuJoCo and numpy (none of the parent's threads' libraries). A failing
    episode stops the yielding; the others are still replayed and staged (a rerun resumes), then the
    failure is raised naming its episode."""
    _init_worker(*setup_args)
    failures: list[tuple[str, BaseException]] = []

    def finish(e: int, get: Callable[[], tuple]) -> bool:
        try:
            _, raw = get()
        except Exception as exc:  # noqa: BLE001  (kept, named and raised after the others finished)
            failures.append((f"episode {e}", exc))
            return False
        save(e, raw)
        return not failures

    if workers <= 1:
        for e in todo:
            if finish(e, lambda e=e: _label_one(*task(e))):
                yield e
    else:
        ctx = multiprocessing.get_context("fork")
        with warnings.catch_warnings():
            # fork with the parent's pyarrow threads alive is safe here: the workers never call pyarrow
            warnings.filterwarnings("ignore", "This process .* is multi-threaded", DeprecationWarning)
            pool = cf.ProcessPoolExecutor(workers, mp_context=ctx)
        with pool:
            pending: deque = deque()
            queue = iter(todo)

            def submit() -> None:
                for e in queue:
                    with warnings.catch_warnings():
                        warnings.filterwarnings("ignore", "This process .* is multi-threaded", DeprecationWarning)
                        pending.append((e, pool.submit(_label_one, *task(e))))
                    return

            for _ in range(2 * workers):
                submit()
            try:
                while pending:
                    e, fut = pending.popleft()
                    ok = finish(e, fut.result)
                    submit()
                    if ok:
                        yield e
            except BaseException:
                pool.shutdown(wait=True, cancel_futures=True)
                raise
    if len(failures) == 1 and isinstance(failures[0][1], VibeactDataError):
        raise failures[0][1]
    if failures:
        raise TaskFailedError(failures, len(todo)) from failures[0][1]


@locks_output("label", lambda ds, out=None, **_: ds.next_version_root(out))
def label_dataset(
    ds: VibeactDataset,
    out: str | Path | None = None,
    *,
    rig: RigConfig | None = None,
    replay: ReplayParams | None = None,
    params: tactile.TactileParams | None = None,
    object_assets: dict[str, Path] | None = None,
    workers: int = 1,
    ray: str | None = None,
    progress: bool = True,
    onsets: OnsetParams | None = None,
) -> LabelReport:
    """Replay every episode of ``ds`` in the clone and write the labelled dataset (a new content version).

    ``out`` defaults to ``<root>_v<new content version>`` beside the source. ``object_assets`` maps object
    names to MJCF files that replace ``assets/objects/<name>.xml``. Episodes are replayed in ``workers``
    local processes, or as Ray tasks on the cluster at ``ray`` (see :mod:`vibeact.parallel`). ``onsets`` refines
    the contact onsets with the fingertip audio (:mod:`vibeact.clone.onsets`); ``None`` keeps the clone's.
    """
    t0 = time.perf_counter()
    rig, replay, params = rig or RigConfig(), replay or ReplayParams(), params or tactile.TactileParams()
    out = ds.next_version_root(out)
    if out.exists():
        raise FileExistsError(f"{out}: output root already exists; choose another --out")
    objects = ds.objects
    assets = {k: Path(v).resolve() for k, v in (object_assets or {}).items()}
    scene = scene_for(ds, rig, assets)  # fails early, in this process, on unknown objects or a bad rig
    provenance = {
        "source": {"repo_id": ds.repo_id, "root": str(ds.root), "content_version": ds.meta.content_version},
        "clone_model_sha256": scene.model_hash(),
        "rig": {"arm_xml": str(rig.arm_xml), "arm_xml_sha256": _file_hash(rig.arm_xml),
                "hand_xml": str(rig.hand_xml), "hand_xml_sha256": _file_hash(rig.hand_xml)},
        "object_assets": {k: {"path": str(v), "sha256": _file_hash(v)} for k, v in sorted(assets.items())},
        "replay": dataclasses.asdict(replay),
        "tactile": dataclasses.asdict(params),
        "onsets": {"source": "clone"} if onsets is None else {"source": "audio", **dataclasses.asdict(onsets)},
        "fps": ds.fps,
    }
    staging = out.with_name(f".{out.name}.label")
    plan_file = staging / "plan.json"
    if plan_file.exists() and json.loads(plan_file.read_text()) != provenance:
        raise VibeactDataError("an interrupted labelling run with other settings is staged here", file=staging,
                               field="plan.json", expected="the same dataset and parameters, or remove the folder")
    staging.mkdir(parents=True, exist_ok=True)
    atomic_write_json(plan_file, provenance)

    todo = [e for e in range(ds.num_episodes) if not (staging / f"episode-{e:06d}.npz").exists()]
    resumed = ds.num_episodes - len(todo)
    keys = [schema.STATE_KEY, schema.VELOCITY_KEY, *(schema.object_pose_key(o) for o in objects)]

    def save(e: int, raw: dict[str, np.ndarray]) -> None:
        extra = {}
        if onsets is not None:
            raw, rep = audio_onsets(ds, e, raw, onsets)
            extra["onset_refinement"] = rep.as_array()
        cols = label_columns(raw, ds.fps, params)
        tmp = staging / f".episode-{e:06d}.tmp.npz"
        np.savez(tmp, **cols, penetration=raw["penetration"], **extra)
        tmp.rename(staging / f"episode-{e:06d}.npz")

    read: dict[int, dict[str, np.ndarray]] = {}  # columns read for a task, kept until the writer takes them

    def task(e: int) -> tuple:
        read[e] = ds.episode_columns(e)
        return e, {k: read[e][k] for k in keys}, objects, ds.fps, replay

    setup_args = (rig, objects, assets, replay)
    if ray or (workers > 1 and not _can_fork()):
        # every episode is replayed and staged before the writing starts
        tasks = ((f"episode {e}", (e, ds.columns(keys, [e]), objects, ds.fps, replay)) for e in todo)
        run_tasks(_label_one, tasks, where=Where(workers, ray), total=len(todo), on_result=lambda _, r: save(*r),
                  setup=_init_worker, setup_args=setup_args, desc="labelling episodes", unit="episode",
                  progress=progress)
        replayed: Iterator[int] = iter(())
    else:
        replayed = _replay_in_order(todo, task, setup_args, workers, save)

    meta = copy.deepcopy(ds.meta)
    features = {**ds.features, **schema.dataset_features(labels=True)}
    features = {k: v for k, v in features.items()
                if k in ds.features or k in schema.LABEL_KEYS}

    def episodes() -> Iterator[EpisodeData]:
        # episodes are written as they are labelled, in order, while the workers replay the next ones
        tasks = ds.episode_tasks()
        for e in range(ds.num_episodes):
            if not (staging / f"episode-{e:06d}.npz").exists():
                done = next(replayed)
                assert done == e, (done, e)
            cols = read.pop(e, None) or ds.episode_columns(e)
            with np.load(staging / f"episode-{e:06d}.npz") as z:
                cols.update({k: z[k] for k in schema.LABEL_KEYS})
            a = ds.audio.episodes[e]
            yield EpisodeData(task=tasks[e], columns=cols, audio_file=ds.root / a.file,
                              from_timestamp=a.from_timestamp, to_timestamp=a.to_timestamp,
                              clock_scale=a.clock_scale, source=f"{ds.root} episode {e}")
        # every episode is staged now; write_dataset saves ``meta`` after its last episode
        entry = {**provenance, "episodes": ds.num_episodes}
        if onsets is not None:
            entry["onset_refinement"] = _refinement(staging, ds.num_episodes).to_json()
        meta.record("label", entry)

    write_dataset(out, ds.repo_id, features, episodes(), meta, fps=ds.fps, total=ds.num_episodes,
                  desc="labelling and writing", progress=progress)
    per_finger = _summary(staging, ds.num_episodes)
    shutil.rmtree(staging, ignore_errors=True)
    return LabelReport(root=out, content_version=meta.content_version, episodes=ds.num_episodes, resumed=resumed,
                       frames=ds.num_frames, wall_seconds=time.perf_counter() - t0, fps=ds.fps,
                       per_finger=per_finger)
