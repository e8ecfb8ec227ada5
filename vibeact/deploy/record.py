"""``--record``: a deployment run written as a raw recording folder (docs/recording_format.md), then ingested.

:class:`RunRecorder` writes one session folder per run, one ``session.json`` episode per episode of the run:

```
<run>/
├── session.json            format 1, one episode per deployed episode, a "deployment" entry (ingest ignores it)
├── audio.flac              8 channels, 48 kHz, 24 bit, written block by block as the audio arrives
├── robot_states.parquet    J.pos, J.vel, J.target of the 23 joints at the control rate (robot clock)
├── object_poses.parquet    sim backend: every task object's pose at the control rate (mocap tracking)
└── truth.parquet           sim backend: per-finger contact, normal force, slip speed at the control rate
```

Clocks: the robot clock is the loop's control time (continuous over the run's episodes); the audio clock starts
with the first block: its first sample lies one block before the step that received it
(``audio_offset_s = block / 48 kHz - t``). A step without audio (a dropout) writes one control period of zeros so
that the two clocks stay together; at the end the audio is padded to cover the last robot row.

While the run goes, everything lives in ``<run>.partial/`` beside the final folder, and little is kept in memory:

* the audio is encoded into ``<run>.partial/audio.flac`` block by block as it arrives (flushed at every chunk);
* robot, object-pose and truth rows are buffered for ``chunk_rows`` control steps (200: 3 s) and then written as
  complete parquet files ``<run>.partial/parts/<log>-00000.parquet``, ``-00001``, …;
* ``<run>.partial/progress.json`` lists the episodes recorded so far (rewritten at each episode end, and at a
  crash: then its last episode may be one the crash cut short).

:meth:`RunRecorder.finish` concatenates the parts into the three logs, writes ``session.json`` and renames
``<run>.partial`` to ``<run>`` (one ``os.replace``: the final name appears complete or not at all).

What survives a crash: never a folder under the final name. ``<run>.partial`` stays, holding

* after an exception in the run (including Ctrl-C): every row recorded (the buffer is flushed by
  :meth:`RunRecorder.close_partial`) and a cleanly closed ``audio.flac``; ``progress.json`` says
  ``"finished": false`` and lists the episodes (the last one up to the crash);
* after a hard kill (power, SIGKILL): the parts flushed so far (up to the last ``chunk_rows`` steps are lost)
  and the audio encoded so far (its FLAC header may lack the total length; libsndfile / ffmpeg still decode the
  frames);
* a run that crashes before its first recorded step leaves nothing.

A half-recorded run is **not resumable**: the robot's state (and the scene's) is gone, so a continuation would
be a different run. The partial folder is for inspection; a new run with the same ``--record`` path is refused
while it exists (delete it, or record under a new name). The resumable step is the ingest: :func:`ingest_run`
calls :func:`vibeact.data.ingest.ingest`, which is atomic and, re-run after an interruption, reuses its staged
session.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import warnings
from pathlib import Path

import numpy as np
import pandas as pd
import soundfile as sf

from vibeact import schema
from vibeact.audio.synth import quantize
from vibeact.data.lock import DatasetLock, current_holder

AUDIO_FILE = "audio.flac"
ROBOT_FILE = "robot_states.parquet"
MOCAP_FILE = "object_poses.parquet"
TRUTH_FILE = "truth.parquet"
AUDIO_BITS = 24
SR = schema.AUDIO_SAMPLE_RATE
PARTIAL_SUFFIX = ".partial"
PARTS_DIR = "parts"
PROGRESS_FILE = "progress.json"
#: Control steps buffered in memory before a chunk of rows is written (3 s at 1000/15 Hz).
CHUNK_ROWS = 200
_LOGS = {"robot": ROBOT_FILE, "objects": MOCAP_FILE, "truth": TRUTH_FILE}


def partial_dir(run_dir: str | Path) -> Path:
    """The folder a run at ``run_dir`` is written in until it finishes: ``<run>.partial`` beside it."""
    run_dir = Path(run_dir)
    return run_dir.with_name(run_dir.name + PARTIAL_SUFFIX)


class RunRecorder:
    """Writes a deployment run as a raw recording folder at ``out_dir`` (see the module docstring).

    Parameters
    ----------
    out_dir
        The run's folder; neither it nor ``<out_dir>.partial`` may exist.
    task
        Default task string of the episodes.
    objects
        Names of the tracked objects whose poses :meth:`row` gets (sim backend); () on the real rig.
    truth
        Whether :meth:`row` gets the sim's per-finger truth (writes ``truth.parquet``).
    session_id, metadata
        ``session.json``'s ``session_id`` (default: the folder name) and the ``deployment`` entry.
    chunk_rows
        Control steps kept in memory before they are written as a part file.
    """

    def __init__(self, out_dir: str | Path, *, task: str, objects: tuple[str, ...] | list[str] = (),
                 truth: bool = False, session_id: str | None = None, metadata: dict | None = None,
                 chunk_rows: int = CHUNK_ROWS) -> None:
        self.final = Path(out_dir)
        # held until finish / close_partial / abort: a second recorder on the same folder is refused at once
        self._check_free()  # before taking the lock: a live holder found here is another recorder, never this one
        self._lock = DatasetLock(self.final, job="record").acquire()
        try:
            self._check_free()
        except BaseException:
            self._lock.release()
            raise
        self.tmp = partial_dir(self.final)
        self.objects = tuple(objects)
        for name in self.objects:
            schema.object_pose_key(name)  # a valid schema object name
        self.final.parent.mkdir(parents=True, exist_ok=True)
        self.tmp.mkdir()
        (self.tmp / PARTS_DIR).mkdir()
        self.task = task
        self.truth = bool(truth)
        self.session_id = session_id or self.final.name
        self.metadata = dict(metadata or {})
        self.chunk_rows = max(1, int(chunk_rows))
        self.audio_file = sf.SoundFile(self.tmp / AUDIO_FILE, "w", samplerate=SR, channels=schema.NUM_MICROPHONES,
                                       subtype="PCM_24", format="FLAC")
        self.offset: float | None = None  # audio_offset_s
        self.written = 0  # audio samples written
        self.clipped = 0
        self._buf: dict[str, list[np.ndarray]] = {k: [] for k in _LOGS}
        self._parts: dict[str, int] = {k: 0 for k in _LOGS}
        self.n_rows = 0  # robot rows recorded (buffered or written)
        self.last_t: float | None = None
        self.episodes: list[dict] = []
        self._episode: dict | None = None
        self.done = False

    def _check_free(self) -> None:
        if self.final.exists():
            raise FileExistsError(f"{self.final}: the run folder already exists; it is never overwritten "
                                  "(choose a new --record.dir folder)")
        if partial_dir(self.final).exists():
            raise FileExistsError(self.leftover_message(self.final))

    @staticmethod
    def leftover_message(final: Path) -> str:
        tmp = partial_dir(final)
        holder = current_holder(final)
        if holder is not None:
            return f"{tmp}: a run is being recorded there now by {holder.describe()}; record under a new folder"
        return (f"{tmp}: the partial folder of an earlier run recorded to {final} that did not finish (it crashed "
                f"or was interrupted; {tmp / PROGRESS_FILE} lists its episodes). A robot run cannot be "
                f"resumed: the robot's state is gone. Inspect it if useful, then delete {tmp} or record under a new "
                "--record.dir folder")

    # ── audio ──
    def _write(self, x: np.ndarray) -> None:
        q, frac = quantize(x, AUDIO_BITS)
        self.clipped += round(frac * q.size)
        self.audio_file.write(np.ascontiguousarray(q << (32 - AUDIO_BITS)))
        self.written += len(q)

    def audio(self, block: np.ndarray, t: float) -> None:
        """A block of audio ``(n, 8)`` whose last sample is at robot time ``t``."""
        block = np.asarray(block, dtype=np.float32)
        if block.ndim != 2 or block.shape[1] != schema.NUM_MICROPHONES:
            raise ValueError(f"{self.tmp}: audio block: expected shape (n, {schema.NUM_MICROPHONES}), got "
                             f"{block.shape}")
        if self.offset is None:
            self.offset = len(block) / SR - t
        self._write(block)

    def audio_gap(self, t: float) -> None:
        """No audio arrived for the step at robot time ``t``: zeros up to it keep the clocks together."""
        if self.offset is None:
            self.offset = schema.CONTROL_DT - t
        missing = round((t + self.offset) * SR) - self.written
        if missing > 0:
            self._write(np.zeros((missing, schema.NUM_MICROPHONES), dtype=np.float32))

    # ── robot ──
    def begin_episode(self, t: float, task: str | None = None) -> None:
        self._episode = {"start": None, "end": None, "task": task or self.task}

    def row(self, t: float, q: np.ndarray, qd: np.ndarray, target: np.ndarray,
            object_poses: dict[str, np.ndarray] | None = None, truth: tuple | None = None) -> None:
        """One control step at robot time ``t``: joint state, commanded targets, object poses, truth."""
        if self.last_t is not None and t <= self.last_t:
            raise ValueError(f"{self.tmp}: robot row at t = {t}: expected a time after the previous row "
                             f"({self.last_t})")
        if self.objects and object_poses is None:
            raise ValueError(f"{self.tmp}: robot row at t = {t}: no object poses for {self.objects}")
        if self.truth and truth is None:
            raise ValueError(f"{self.tmp}: robot row at t = {t}: no truth")
        self._buf["robot"].append(np.concatenate([[t], q, qd, target]).astype(np.float64))
        if self.objects:
            self._buf["objects"].append(np.concatenate([[t], *(np.asarray(object_poses[n], dtype=np.float64)
                                                               for n in self.objects)]))
        if self.truth:
            contact, force, slip = truth
            self._buf["truth"].append(np.concatenate([[t], np.asarray(contact, dtype=np.float64), force, slip]))
        self.n_rows += 1
        self.last_t = float(t)
        if self._episode is not None:
            if self._episode["start"] is None:
                self._episode["start"] = float(t)
            self._episode["end"] = float(t)
        if len(self._buf["robot"]) >= self.chunk_rows:
            self.flush()

    def end_episode(self) -> None:
        ep, self._episode = self._episode, None
        if ep is None or ep["start"] is None:
            return
        if ep["end"] - ep["start"] < 1.0 / schema.DATASET_FPS:
            warnings.warn(f"{self.final}: an episode of less than one dataset frame "
                          f"({ep['start']:.3f} .. {ep['end']:.3f} s) is not recorded", RuntimeWarning, stacklevel=2)
            return
        self.episodes.append({"start": round(ep["start"], 6), "end": round(ep["end"], 6), "task": ep["task"]})
        self._progress(finished=False)

    # ── chunks ──
    def _frame(self, log: str, rows: np.ndarray) -> pd.DataFrame:
        cols = {schema.RAW_TIME_COLUMN: rows[:, 0]}
        if log == "robot":
            n = schema.NUM_JOINTS
            for k, quantity in enumerate(("pos", "vel", "target")):
                cols.update(dict(zip(schema.raw_joint_columns(quantity), rows[:, 1 + k * n:1 + (k + 1) * n].T,
                                     strict=True)))
        elif log == "objects":
            for i, name in enumerate(self.objects):
                cols.update(dict(zip(schema.raw_pose_columns(name), rows[:, 1 + 7 * i:8 + 7 * i].T, strict=True)))
        else:
            f = schema.NUM_FINGERS
            for k, quantity in enumerate(("contact", "normal_force", "slip_speed")):
                cols.update(dict(zip(schema.raw_truth_columns(quantity), rows[:, 1 + k * f:1 + (k + 1) * f].T,
                                     strict=True)))
        return pd.DataFrame(cols)

    def _part_path(self, log: str, k: int) -> Path:
        return self.tmp / PARTS_DIR / f"{Path(_LOGS[log]).stem}-{k:05d}.parquet"

    def flush(self) -> None:
        """Write the buffered rows as one part file per log (each written under a temporary name and renamed,
        so a part on disk is always complete) and flush the audio encoder."""
        for log, rows in self._buf.items():
            if not rows:
                continue
            path = self._part_path(log, self._parts[log])
            tmp = path.with_suffix(".tmp")
            self._frame(log, np.stack(rows)).to_parquet(tmp, index=False)
            os.replace(tmp, path)
            self._parts[log] += 1
            rows.clear()
        with contextlib.suppress(Exception):
            self.audio_file.flush()

    def _progress(self, finished: bool) -> None:
        info = {"run": str(self.final), "finished": finished, "episodes": self.episodes,
                "rows_written": self.n_rows - len(self._buf["robot"]), "audio_samples": self.written,
                "audio_offset_s": self.offset, "deployment": self.metadata}
        tmp = self.tmp / (PROGRESS_FILE + ".tmp")
        tmp.write_text(json.dumps(info, indent=2) + "\n")
        os.replace(tmp, self.tmp / PROGRESS_FILE)

    def _assemble(self, log: str) -> None:
        parts = [self._part_path(log, k) for k in range(self._parts[log])]
        frame = pd.concat([pd.read_parquet(p) for p in parts], ignore_index=True)
        frame.to_parquet(self.tmp / _LOGS[log], index=False)

    # ── finish ──
    def finish(self) -> Path | None:
        """Write the logs and ``session.json`` and move the folder into place; None (and nothing left behind)
        if the run recorded no episode."""
        if self.done:
            return self.final if self.final.exists() else None
        if self._episode is not None:
            self.end_episode()
        if not self.episodes or not self.n_rows:
            self.abort()
            warnings.warn(f"{self.final}: the run recorded no complete episode; nothing written", RuntimeWarning,
                          stacklevel=2)
            return None
        self.flush()
        self.audio_gap(self.last_t + schema.CONTROL_DT)  # the audio covers the last robot row
        self.audio_file.close()
        self._assemble("robot")
        objects = []
        if self.objects:
            self._assemble("objects")
            objects = [{"name": name, "tracking": "mocap", "file": MOCAP_FILE} for name in self.objects]
        info = {
            "format_version": schema.RECORDING_FORMAT_VERSION,
            "session_id": self.session_id,
            "robot": "xarm7", "hand": "leap", "hand_side": "right",
            "kind": "deployment",
            "task": self.task,
            "calibration_id": self.metadata.get("calibration_id", "deployment"),
            "audio": {"file": AUDIO_FILE, "sample_rate": SR, "channels": list(schema.MICROPHONES)},
            "clock": {"audio_offset_s": float(self.offset or 0.0), "audio_drift_ppm": 0.0},
            "robot_log": {"file": ROBOT_FILE},
            "objects": objects,
            "episodes": self.episodes,
            "deployment": {**self.metadata, "audio_clipped_fraction": self.clipped / max(1, self.written * 8)},
        }
        if self.truth:
            self._assemble("truth")
            info["truth"] = {"file": TRUTH_FILE}
        shutil.rmtree(self.tmp / PARTS_DIR)
        (self.tmp / PROGRESS_FILE).unlink(missing_ok=True)
        (self.tmp / schema.SESSION_FILE).write_text(json.dumps(info, indent=2) + "\n")
        if self.final.exists():
            raise FileExistsError(f"{self.final}: appeared while the run was recorded; not overwritten (the "
                                  f"recording stays in {self.tmp})")
        os.replace(self.tmp, self.final)
        self.done = True
        self._lock.release()
        return self.final

    def close_partial(self) -> Path | None:
        """The run failed: flush what was recorded, close the audio and leave ``<run>.partial`` (see the module
        docstring); a run that recorded no step leaves nothing. Returns the partial folder, or None."""
        if self.done:
            return self.tmp if self.tmp.exists() else None
        if self.n_rows == 0:
            self.abort()
            return None
        try:
            self.flush()
            self._progress(finished=False)
        finally:
            with contextlib.suppress(Exception):
                self.audio_file.close()
            self.done = True
            self._lock.release()
        warnings.warn(f"{self.final}: the run did not finish; what it recorded is in {self.tmp} (not resumable: "
                      "delete it before recording to the same folder again)", RuntimeWarning, stacklevel=2)
        return self.tmp

    def abort(self) -> None:
        """Drop the partial folder (nothing is kept)."""
        with contextlib.suppress(Exception):
            self.audio_file.close()
        shutil.rmtree(self.tmp, ignore_errors=True)
        self.done = True
        self._lock.release()


def ingest_run(run_dir: str | Path, repo_id: str, root: str | Path, *, progress: bool = False):
    """Ingest a recorded run folder into a dataset at ``root`` (:func:`vibeact.data.ingest.ingest`: atomic;
    the same call after an interruption resumes). Returns the ingest report."""
    from vibeact.data.ingest import ingest

    return ingest([Path(run_dir)], repo_id, root, progress=progress)


__all__ = ["CHUNK_ROWS", "RunRecorder", "ingest_run", "partial_dir"]
