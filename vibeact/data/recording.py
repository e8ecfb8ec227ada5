"""Reading and checking raw teleop recordings (the format of ``docs/recording_format.md``).

A recording is one folder per session: ``session.json``, the audio file, the robot-state log, optional
object-pose (mocap) and truth logs. ``load_session`` reads and checks everything that can be checked
without decoding the audio; every failure names the file, the episode and the field.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from vibeact import schema
from vibeact.errors import IngestError

#: Largest |audio clock - robot clock| offset accepted by default [s].
DEFAULT_MAX_CLOCK_OFFSET_S = 1.0
#: Largest declared audio clock drift accepted [ppm].
MAX_CLOCK_DRIFT_PPM = 1000.0


@dataclass(frozen=True)
class EpisodeSpan:
    """One episode of a session, in seconds on the robot clock."""

    start: float
    end: float
    task: str


@dataclass(frozen=True)
class TimedTable:
    """A timestamped log: ``t`` (n,) and named columns (n, d)."""

    file: Path
    t: np.ndarray
    columns: dict[str, np.ndarray]


@dataclass(frozen=True)
class TrackedObject:
    """An object whose pose is a fixed transform or comes from the mocap log."""

    name: str
    tracking: str  # "fixed" | "mocap"
    pose: np.ndarray | None  # (7,) for fixed objects
    log: TimedTable | None  # for mocap objects: column "pose" (n, 7)


@dataclass(frozen=True)
class Session:
    """A checked raw recording."""

    dir: Path
    session_id: str
    info: dict
    audio_file: Path
    audio_offset_s: float  # audio_time = robot_time * (1 + drift) + offset
    audio_drift_ppm: float
    robot: TimedTable  # columns "pos", "vel", "target", each (n, 23)
    objects: tuple[TrackedObject, ...]
    truth: TimedTable | None  # columns named by schema.TRUTH_KEYS, each (n, 4)
    episodes: tuple[EpisodeSpan, ...]

    @property
    def clock_scale(self) -> float:
        return 1.0 + self.audio_drift_ppm * 1e-6

    def audio_time(self, robot_time: float) -> float:
        """Audio-clock time of a robot-clock time."""
        return robot_time * self.clock_scale + self.audio_offset_s


def _get(info: dict, path: str, file: Path, kind: type | tuple[type, ...], default=..., *,
         episode: int | None = None, prefix: str = ""):
    """``info[path]`` (dotted) of type ``kind``; errors name the field as ``prefix + path``."""
    node = info
    for part in path.split("."):
        if not isinstance(node, dict) or part not in node:
            if default is not ...:
                return default
            raise IngestError("missing field", file=file, episode=episode, field=prefix + path,
                              expected=_kind_name(kind))
        node = node[part]
    kinds = kind if isinstance(kind, tuple) else (kind,)
    if not isinstance(node, kinds) or (isinstance(node, bool) and bool not in kinds):
        raise IngestError("wrong type", file=file, episode=episode, field=prefix + path,
                          expected=_kind_name(kind), found=type(node).__name__)
    if isinstance(node, float) and not math.isfinite(node):  # Python's json reads and writes NaN/Infinity
        raise IngestError("not a finite number", file=file, episode=episode, field=prefix + path,
                          expected="a finite number", found=repr(node))
    return node


def _kind_name(kind: type | tuple[type, ...]) -> str:
    kinds = kind if isinstance(kind, tuple) else (kind,)
    return " or ".join(k.__name__ for k in kinds)


def _read_table(path: Path) -> pd.DataFrame:
    if not path.exists():
        raise IngestError("file missing", file=path, field="file")
    try:
        if path.suffix == ".parquet":
            return pd.read_parquet(path)
        if path.suffix == ".csv":
            return pd.read_csv(path)
    except Exception as exc:  # pandas / pyarrow raise many types for unreadable files
        raise IngestError(f"unreadable table ({exc})", file=path, field="file") from exc
    raise IngestError("unknown table format", file=path, field="file", expected=".parquet or .csv",
                      found=path.suffix)


def _timed_table(path: Path, groups: dict[str, tuple[str, ...]], required: bool = True) -> TimedTable:
    """Read a log, check its columns and timestamps, and stack column groups into arrays."""
    df = _read_table(path)
    needed = [schema.RAW_TIME_COLUMN, *(c for cols in groups.values() for c in cols)]
    missing = [c for c in needed if c not in df.columns]
    if missing:
        shown = ", ".join(missing[:6]) + (f" and {len(missing) - 6} more" if len(missing) > 6 else "")
        raise IngestError("missing columns", file=path, field=shown, expected="all columns of the recording"
                          " format (docs/recording_format.md)")
    if len(df) < 2:
        raise IngestError("log has fewer than 2 rows", file=path, field=schema.RAW_TIME_COLUMN,
                          expected=">= 2 rows", found=str(len(df)))
    t = _finite(df, schema.RAW_TIME_COLUMN, path).astype(np.float64)
    dt = np.diff(t)
    if (dt <= 0).any():
        row = int(np.flatnonzero(dt <= 0)[0]) + 1
        what = "duplicate" if dt[row - 1] == 0 else "non-monotonic"
        raise IngestError(f"{what} timestamps at row {row}", file=path, field=schema.RAW_TIME_COLUMN,
                          expected="strictly increasing", found=f"{t[row - 1]!r} then {t[row]!r}")
    columns = {name: np.stack([_finite(df, c, path) for c in cols], axis=1) for name, cols in groups.items()}
    return TimedTable(path, t, columns)


def _finite(df: pd.DataFrame, column: str, path: Path) -> np.ndarray:
    try:
        values = df[column].to_numpy(dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise IngestError("non-numeric values", file=path, field=column, expected="numbers") from exc
    bad = ~np.isfinite(values)
    if bad.any():
        row = int(np.flatnonzero(bad)[0])
        raise IngestError(f"NaN or inf at row {row}", file=path, field=column, expected="finite values",
                          found=repr(values[row]))
    return values


def load_session(path: str | Path, *, max_clock_offset_s: float = DEFAULT_MAX_CLOCK_OFFSET_S) -> Session:
    """Read and check one raw session folder (everything but the audio samples)."""
    d = Path(path)
    sj = d / schema.SESSION_FILE
    if not sj.exists():
        raise IngestError("not a session folder (no session.json)", file=sj, field="file")
    try:
        info = json.loads(sj.read_text())
    except json.JSONDecodeError as exc:
        raise IngestError(f"invalid JSON ({exc})", file=sj, field="session.json") from exc
    version = _get(info, "format_version", sj, int)
    if version != schema.RECORDING_FORMAT_VERSION:
        raise IngestError("unsupported recording format", file=sj, field="format_version",
                          expected=str(schema.RECORDING_FORMAT_VERSION), found=str(version))
    session_id = _get(info, "session_id", sj, str)
    default_task = _get(info, "task", sj, str)

    # audio layout as declared; the samples are checked while they are stored
    audio_file = d / _get(info, "audio.file", sj, str)
    if not audio_file.exists():
        raise IngestError("audio file missing", file=audio_file, field="audio.file")
    rate = _get(info, "audio.sample_rate", sj, int)
    if rate != schema.AUDIO_SAMPLE_RATE:
        raise IngestError("declared sample rate is not the rig's", file=sj, field="audio.sample_rate",
                          expected=f"{schema.AUDIO_SAMPLE_RATE} Hz", found=f"{rate} Hz")
    mics = _get(info, "audio.channels", sj, list)
    if list(mics) != list(schema.MICROPHONES):
        raise IngestError("microphone layout differs", file=sj, field="audio.channels",
                          expected=str(list(schema.MICROPHONES)), found=str(mics))
    offset = float(_get(info, "clock.audio_offset_s", sj, (int, float)))
    drift = float(_get(info, "clock.audio_drift_ppm", sj, (int, float), default=0.0))
    if abs(offset) > max_clock_offset_s:
        raise IngestError("clock offset beyond tolerance", file=sj, field="clock.audio_offset_s",
                          expected=f"|offset| <= {max_clock_offset_s} s", found=f"{offset} s")
    if abs(drift) > MAX_CLOCK_DRIFT_PPM:
        raise IngestError("clock drift beyond tolerance", file=sj, field="clock.audio_drift_ppm",
                          expected=f"|drift| <= {MAX_CLOCK_DRIFT_PPM} ppm", found=f"{drift} ppm")

    robot = _timed_table(
        d / _get(info, "robot_log.file", sj, str),
        {q: schema.raw_joint_columns(q) for q in ("pos", "vel", "target")},
    )

    objects = []
    for i, obj in enumerate(_get(info, "objects", sj, list, default=[])):
        field = f"objects[{i}]"
        if not isinstance(obj, dict):
            raise IngestError("wrong type", file=sj, field=field, expected="object")
        name = _get(obj, "name", sj, str, prefix=f"{field}.")
        try:
            schema.object_pose_key(name)
        except ValueError as exc:
            raise IngestError(str(exc), file=sj, field=f"{field}.name") from exc
        tracking = _get(obj, "tracking", sj, str, prefix=f"{field}.")
        if tracking == "fixed":
            pose = np.asarray(_get(obj, "pose", sj, list, prefix=f"{field}."), dtype=np.float64)
            if pose.shape != (7,) or not np.isfinite(pose).all():
                raise IngestError("bad fixed pose", file=sj, field=f"{field}.pose",
                                  expected="7 finite numbers x y z qw qx qy qz", found=str(obj["pose"]))
            objects.append(TrackedObject(name, tracking, _unit_quat(pose, sj, f"{field}.pose"), None))
        elif tracking == "mocap":
            log = _timed_table(d / _get(obj, "file", sj, str, prefix=f"{field}."),
                               {"pose": schema.raw_pose_columns(name)})
            objects.append(TrackedObject(name, tracking, None, log))
        else:
            raise IngestError("unknown tracking", file=sj, field=f"{field}.tracking",
                              expected="'fixed' or 'mocap'", found=repr(tracking))
    if len({o.name for o in objects}) != len(objects):
        raise IngestError("duplicate object names", file=sj, field="objects")

    truth = None
    truth_file = _get(info, "truth.file", sj, str, default=None)
    if truth_file is not None:
        truth = _timed_table(
            d / truth_file, {k: schema.raw_truth_columns(q) for k, q in schema.TRUTH_QUANTITIES.items()}
        )

    episodes = []
    raw_eps = _get(info, "episodes", sj, list)
    if not raw_eps:
        raise IngestError("session has no episodes", file=sj, field="episodes", expected=">= 1 episode")
    for i, ep in enumerate(raw_eps):
        if not isinstance(ep, dict):
            raise IngestError("wrong type", file=sj, episode=i, field="episodes", expected="object",
                              found=type(ep).__name__)
        start = float(_get(ep, "start", sj, (int, float), episode=i, prefix="episodes."))
        end = float(_get(ep, "end", sj, (int, float), episode=i, prefix="episodes."))
        task = _get(ep, "task", sj, str, default=default_task, episode=i, prefix="episodes.")
        if not end - start >= 1.0 / schema.DATASET_FPS:
            raise IngestError("empty episode", file=sj, episode=i, field="episodes.end",
                              expected=f"end >= start + one frame ({start} + 0.01 s)", found=str(end))
        if episodes and start < episodes[-1].end:
            raise IngestError("episodes overlap or are out of order", file=sj, episode=i,
                              field="episodes.start", expected=f">= {episodes[-1].end}", found=str(start))
        for table, label in [(robot, "robot log"), *((o.log, "mocap log") for o in objects if o.log),
                             *([(truth, "truth log")] if truth is not None else [])]:
            if start < table.t[0] or end > table.t[-1]:
                raise IngestError(f"episode outside the {label}", file=table.file, episode=i,
                                  field=schema.RAW_TIME_COLUMN,
                                  expected=f"[{start}, {end}] within [{table.t[0]}, {table.t[-1]}]")
        episodes.append(EpisodeSpan(start, end, task))

    return Session(d, session_id, info, audio_file, offset, drift, robot, tuple(objects), truth,
                   tuple(episodes))


def _unit_quat(pose: np.ndarray, file: Path, field: str) -> np.ndarray:
    norm = np.linalg.norm(pose[3:])
    if not 0.9 < norm < 1.1:
        raise IngestError("quaternion is not unit length", file=file, field=field,
                          expected="|q| = 1", found=f"{norm:.3f}")
    return np.concatenate([pose[:3], pose[3:] / norm])


# ── interpolation onto the dataset frame clock ─────────────────────────────────────────────────────


def frame_times(span: EpisodeSpan, fps: int) -> np.ndarray:
    """Robot-clock times of an episode's frames: ``start + k / fps`` for every frame inside the span."""
    n = int(np.floor((span.end - span.start) * fps + 1e-9)) + 1
    return span.start + np.arange(n) / fps


def interp_linear(t: np.ndarray, values: np.ndarray, at: np.ndarray) -> np.ndarray:
    """Piecewise-linear interpolation of every column of ``values`` (n, d) at times ``at``."""
    i = np.clip(np.searchsorted(t, at, side="right") - 1, 0, len(t) - 2)
    w = ((at - t[i]) / (t[i + 1] - t[i]))[:, None]
    return values[i] * (1.0 - w) + values[i + 1] * w


def interp_hold(t: np.ndarray, values: np.ndarray, at: np.ndarray) -> np.ndarray:
    """Zero-order hold: the last value logged at or before each time (for commands)."""
    i = np.clip(np.searchsorted(t, at, side="right") - 1, 0, len(t) - 1)
    return values[i]


def interp_pose(t: np.ndarray, poses: np.ndarray, at: np.ndarray) -> np.ndarray:
    """Positions linearly, quaternions (wxyz) by slerp along the shorter arc."""
    i = np.clip(np.searchsorted(t, at, side="right") - 1, 0, len(t) - 2)
    w = (at - t[i]) / (t[i + 1] - t[i])
    pos = poses[i, :3] * (1 - w)[:, None] + poses[i + 1, :3] * w[:, None]
    q0 = poses[i, 3:] / np.linalg.norm(poses[i, 3:], axis=1, keepdims=True)
    q1 = poses[i + 1, 3:] / np.linalg.norm(poses[i + 1, 3:], axis=1, keepdims=True)
    dot = np.sum(q0 * q1, axis=1)
    q1 = np.where((dot < 0)[:, None], -q1, q1)
    dot = np.abs(dot)
    theta = np.arccos(np.clip(dot, -1.0, 1.0))
    sin = np.sin(theta)
    near = sin < 1e-6
    s0 = np.where(near, 1 - w, np.sin((1 - w) * theta) / np.where(near, 1, sin))
    s1 = np.where(near, w, np.sin(w * theta) / np.where(near, 1, sin))
    q = s0[:, None] * q0 + s1[:, None] * q1
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return np.concatenate([pos, q], axis=1)
