"""``vibeact ingest``: raw teleop sessions → one LeRobot v3.0 dataset with fingertip audio.

Robot states are put on the dataset frame clock ``start + k / fps`` (robot clock) of each episode:
joint positions, velocities and object positions by linear interpolation between the two neighbouring log
rows, object orientations by slerp, commanded targets and contact flags by zero-order hold (a command
holds until the next one is sent; interpolating would invent commands). The audio is not resampled: an
episode records where its first frame falls on the audio clock.

Each session is checked and staged on its own (``.<root>.ingest/session-NNNN``, moved into place when
complete); the dataset is assembled from the staged sessions under a temporary root and renamed into
place. A failed or interrupted ingest leaves no dataset root behind, and running the same command again
resumes: a staged session is reused when its source folder and files (names, sizes, modification times)
are unchanged, and staged again otherwise, so fixing one bad session re-stages only that one. The whole
ingest holds the root's lock (:mod:`vibeact.data.lock`): a second ingest into the same root is refused.
"""

from __future__ import annotations

import json
import shutil
import time
import warnings
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from vibeact import schema
from vibeact.audio.storage import StoredAudio, store_audio
from vibeact.data.lock import locks_output
from vibeact.data.meta import VibeactMeta, atomic_write_json
from vibeact.data.recording import (
    DEFAULT_MAX_CLOCK_OFFSET_S,
    Session,
    frame_times,
    interp_hold,
    interp_linear,
    interp_pose,
    load_session,
)
from vibeact.data.writer import EpisodeData, write_dataset
from vibeact.errors import IngestError
from vibeact.parallel import Where, run_tasks

STAGED_AUDIO = "audio.flac"
STAGED_FRAMES = "frames.npz"
STAGED_INFO = "staged.json"


@dataclass
class IngestReport:
    """What an ingest did."""

    root: Path
    sessions: int = 0
    resumed_sessions: int = 0
    episodes: int = 0
    frames: int = 0
    audio_seconds: float = 0.0
    wall_seconds: float = 0.0
    warnings: list[str] = field(default_factory=list)

    @property
    def realtime_factor(self) -> float:
        return self.audio_seconds / self.wall_seconds if self.wall_seconds else float("inf")


def find_sessions(paths: Sequence[str | Path]) -> list[Path]:
    """Session folders named directly, or found one level below a named folder (sorted)."""
    found: list[Path] = []
    for p in map(Path, paths):
        if (p / schema.SESSION_FILE).exists():
            found.append(p)
            continue
        below = sorted(c for c in p.iterdir() if (c / schema.SESSION_FILE).exists()) if p.is_dir() else []
        if not below:
            raise IngestError("no session.json here or in its sub-folders", file=p, field="session")
        found.extend(below)
    return found


def _fingerprint(session_dir: Path) -> list:
    """Names, sizes and modification times of a session's files: a staged copy is reused only while it matches."""
    return sorted([f.name, f.stat().st_size, f.stat().st_mtime_ns] for f in session_dir.iterdir() if f.is_file())


def _reusable_stage(dst: Path, session_dir: Path) -> dict | None:
    """The staged info of ``dst`` if it was staged from ``session_dir`` as it is now, else ``None``."""
    try:
        info = json.loads((dst / STAGED_INFO).read_text())
    except (OSError, json.JSONDecodeError):
        return None
    if info.get("source") != str(session_dir.resolve()) or info.get("fingerprint") != _fingerprint(session_dir):
        return None
    return info


def _episode_columns(session: Session, fps: int) -> list[dict[str, np.ndarray]]:
    out = []
    robot = session.robot
    for span in session.episodes:
        t = frame_times(span, fps)
        cols = {
            schema.STATE_KEY: interp_linear(robot.t, robot.columns["pos"], t),
            schema.VELOCITY_KEY: interp_linear(robot.t, robot.columns["vel"], t),
            schema.ACTION_KEY: interp_hold(robot.t, robot.columns["target"], t),
        }
        for obj in session.objects:
            key = schema.object_pose_key(obj.name)
            if obj.tracking == "fixed":
                cols[key] = np.repeat(obj.pose[None], len(t), axis=0)
            else:
                cols[key] = interp_pose(obj.log.t, obj.log.columns["pose"], t)
        if session.truth is not None:
            tr = session.truth
            cols[schema.TRUTH_CONTACT_KEY] = interp_hold(tr.t, tr.columns[schema.TRUTH_CONTACT_KEY], t)
            for key in (schema.TRUTH_NORMAL_FORCE_KEY, schema.TRUTH_SLIP_SPEED_KEY):
                cols[key] = interp_linear(tr.t, tr.columns[key], t)
        out.append({k: v.astype(np.float32) for k, v in cols.items()})
    return out


def _check_audio_span(session: Session, stored: StoredAudio, fps: int) -> None:
    duration = stored.frames / stored.sample_rate
    log_end = session.audio_time(float(session.robot.t[-1]))
    if log_end > duration + 1.0 / fps:
        raise IngestError(
            "audio shorter than the robot log", file=session.audio_file, field="audio.frames",
            expected=f"audio up to {log_end:.3f} s (robot log end on the audio clock)",
            found=f"{duration:.3f} s",
        )
    for i, span in enumerate(session.episodes):
        start = session.audio_time(span.start)
        if start < 0:
            raise IngestError(
                "audio starts after the episode begins", file=session.audio_file, episode=i,
                field="clock.audio_offset_s", expected="episode start on the audio clock >= 0",
                found=f"{start:.3f} s",
            )


def _stage_session(session_dir: Path, dst: Path, fps: int, max_clock_offset_s: float) -> dict:
    """Check one session and write its frames and audio under ``dst`` (atomically)."""
    fingerprint = _fingerprint(session_dir)  # taken before reading: a file changed meanwhile re-stages next time
    session = load_session(session_dir, max_clock_offset_s=max_clock_offset_s)
    tmp = dst.with_name(dst.name + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    try:
        stored = store_audio(session.audio_file, tmp / STAGED_AUDIO, channels=schema.NUM_MICROPHONES,
                             sample_rate=schema.AUDIO_SAMPLE_RATE)
        _check_audio_span(session, stored, fps)
        columns = _episode_columns(session, fps)
        np.savez(tmp / STAGED_FRAMES, **{f"{j}/{k}": v for j, cols in enumerate(columns) for k, v in cols.items()})
        staged = {
            "session_id": session.session_id,
            "source": str(session_dir.resolve()),
            "fingerprint": fingerprint,
            "objects": [o.name for o in session.objects],
            "truth": session.truth is not None,
            "calibration_id": session.info.get("calibration_id"),
            "kind": session.info.get("kind"),
            "clock": {"audio_offset_s": session.audio_offset_s, "audio_drift_ppm": session.audio_drift_ppm},
            "audio": stored.to_json(),
            "audio_seconds": stored.frames / stored.sample_rate,
            "episodes": [
                {
                    "task": span.task,
                    "frames": len(cols[schema.STATE_KEY]),
                    "from_timestamp": session.audio_time(span.start),
                    "to_timestamp": session.audio_time(span.start + (len(cols[schema.STATE_KEY]) - 1) / fps),
                    "clock_scale": session.clock_scale,
                }
                for span, cols in zip(session.episodes, columns, strict=True)
            ],
        }
        atomic_write_json(tmp / STAGED_INFO, staged)
        tmp.rename(dst)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return staged


def _stage_task(i: int, session_dir: Path, dst: Path, fps: int, max_clock_offset_s: float
                ) -> tuple[int, dict, list[str]]:
    """:func:`_stage_session` as a task of :func:`vibeact.parallel.run_tasks`: its warnings come back with it."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        info = _stage_session(session_dir, dst, fps, max_clock_offset_s)
    return i, info, [str(w.message) for w in caught]


def _staged_episodes(staging: Path, staged: list[dict]) -> Iterator[EpisodeData]:
    for i, info in enumerate(staged):
        d = staging / f"session-{i:04d}"
        with np.load(d / STAGED_FRAMES, allow_pickle=False) as frames:
            for j, ep in enumerate(info["episodes"]):
                prefix = f"{j}/"
                yield EpisodeData(
                    task=ep["task"],
                    columns={k[len(prefix):]: frames[k] for k in frames.files if k.startswith(prefix)},
                    audio_file=d / STAGED_AUDIO,
                    from_timestamp=ep["from_timestamp"],
                    to_timestamp=ep["to_timestamp"],
                    clock_scale=ep["clock_scale"],
                    source=info["source"],
                )


@locks_output("ingest", lambda paths, repo_id, root, **_: root)
def ingest(
    paths: Sequence[str | Path],
    repo_id: str,
    root: str | Path,
    *,
    fps: int = schema.DATASET_FPS,
    max_clock_offset_s: float = DEFAULT_MAX_CLOCK_OFFSET_S,
    workers: int = 1,
    ray: str | None = None,
    progress: bool = True,
) -> IngestReport:
    """Turn raw sessions into one dataset at ``root``; resumes an interrupted ingest of the same inputs.

    Sessions are staged in ``workers`` local processes, or as Ray tasks on the cluster at ``ray`` (which
    read the sessions and write the staging folder beside ``root`` themselves: shared storage on a cluster).
    """
    t0 = time.perf_counter()
    root = Path(root)
    if root.exists():
        raise FileExistsError(f"{root}: dataset root already exists; choose a new root or remove it")
    sessions = find_sessions(paths)
    if not sessions:
        raise IngestError("no sessions to ingest", file=root, field="sessions", expected=">= 1 session folder")
    staging = root.with_name(f".{root.name}.ingest")
    # The settings every staged session depends on; the sessions themselves are checked one by one below.
    plan = {"repo_id": repo_id, "fps": fps, "max_clock_offset_s": max_clock_offset_s}
    plan_file = staging / "plan.json"
    if plan_file.exists():
        try:
            previous = json.loads(plan_file.read_text())
        except json.JSONDecodeError:
            previous = {}
        if {k: previous.get(k) for k in plan} != plan:
            raise IngestError(
                "an interrupted ingest with other settings is staged here", file=plan_file, field="plan.json",
                expected=f"the same settings {plan} to resume, or remove the folder",
                found=str({k: previous.get(k) for k in plan}),
            )
    staging.mkdir(parents=True, exist_ok=True)
    atomic_write_json(plan_file, plan)

    report = IngestReport(root=root, sessions=len(sessions))
    staged: list[dict | None] = [_reusable_stage(staging / f"session-{i:04d}", s) for i, s in enumerate(sessions)]
    report.resumed_sessions = sum(info is not None for info in staged)

    def done(_: str, result: tuple[int, dict, list[str]]) -> None:
        i, staged[i], caught = result
        report.warnings.extend(caught)
        clipped = staged[i]["audio"]["clipped_fraction"]
        if clipped > 0:
            msg = f"{sessions[i]}: {clipped:.4%} of audio samples are clipped (at full scale)"
            warnings.warn(msg, stacklevel=3)
            report.warnings.append(msg)

    for i, info in enumerate(staged):
        if info is not None:
            done("", (i, info, []))
        else:
            shutil.rmtree(staging / f"session-{i:04d}", ignore_errors=True)  # other inputs, or files changed since
    todo = [i for i, info in enumerate(staged) if info is None]
    tasks = ((f"session {sessions[i]}", (i, sessions[i], staging / f"session-{i:04d}", fps, max_clock_offset_s))
             for i in todo)
    run_tasks(_stage_task, tasks, where=Where(workers, ray), total=len(todo), on_result=done,
              desc="ingesting sessions", unit="session", progress=progress)

    objects = staged[0]["objects"]
    has_truth = staged[0]["truth"]
    for s, info in zip(sessions, staged, strict=True):
        if info["objects"] != objects or info["truth"] != has_truth:
            raise IngestError(
                "sessions of one dataset must track the same objects (and all or none carry truth)",
                file=s / schema.SESSION_FILE, field="objects",
                expected=f"objects {objects}, truth {has_truth}",
                found=f"objects {info['objects']}, truth {info['truth']}",
            )

    meta = VibeactMeta()
    meta.audio = {**schema.audio_info(), "bit_depth": sorted({i["audio"]["bit_depth"] for i in staged})}
    episode_index = 0
    for info in staged:
        n = len(info["episodes"])
        meta.sessions.append({
            "session_id": info["session_id"],
            "source": info["source"],
            "kind": info["kind"],
            "calibration_id": info["calibration_id"],
            "clock": info["clock"],
            "audio": info["audio"],
            "episodes": list(range(episode_index, episode_index + n)),
        })
        episode_index += n
    meta.record(
        "ingest",
        {
            "sessions": [i["session_id"] for i in staged],
            "fps": fps,
            "max_clock_offset_s": max_clock_offset_s,
            "interpolation": "linear (positions, velocities), slerp (quaternions), "
                             "zero-order hold (commanded targets, contact flags)",
        },
        bump=False,
    )
    features = schema.dataset_features(objects, truth=has_truth)
    write_dataset(root, repo_id, features, _staged_episodes(staging, staged), meta, fps=fps,
                  total=episode_index, desc="assembling dataset", progress=progress, job="ingest")
    shutil.rmtree(staging, ignore_errors=True)

    report.episodes = episode_index
    report.frames = sum(e["frames"] for i in staged for e in i["episodes"])
    report.audio_seconds = sum(i["audio_seconds"] for i in staged)
    report.wall_seconds = time.perf_counter() - t0
    return report
