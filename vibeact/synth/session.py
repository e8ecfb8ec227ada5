"""Synthetic teleop sessions: the world, the scripted operator and the synthesizer, written as raw recordings.

:func:`write_session` runs one session and writes a raw recording folder in exactly the format
``vibeact ingest`` reads (docs/recording_format.md), plus ground truth:

```
session.json            kind, clocks (audio offset and drift), objects, episode boundaries, truth file
robot_states.parquet    joint pos / vel / commanded target at the robot's rate (200-250 Hz), jittered stamps
object_poses.parquet    mocap poses at ~120 Hz with noise (moving-object sessions)
audio.flac              8 channels, 48 kHz, 24 bit, on the audio recorder's own clock
truth.parquet           per-finger contact, normal force and slip speed at 100 Hz
synth.json              the randomised world, sensors and synthesizer, and what every episode did
```

The loop, per 15 ms control step: the operator's command (an IK step every other control step, interpolated
in between), 15 physics steps of the world at 1 kHz with the true per-finger contact state read after each,
the recorders sampling on their schedules.
Every ten control steps the 150 steps of truth go through :class:`vibeact.audio.synth.VibroSynth`, whose
output (world clock) is resampled onto the audio clock (4-point Lagrange fractional delay) and written as
24-bit FLAC as it comes, so memory does not grow with the session.

Truth rows are 10 ms apart, stamped ``k / 100 - 0.005`` s: the contact flag of a row (read by zero-order hold)
says whether the tip was in contact for at least half of the 10 ms after the stamp, i.e. of the 10 ms
centred on ``k / 100``; normal force and slip speed (read by linear interpolation) are the means over the
10 ms centred on the stamp, so that interpolating at ``k / 100`` averages the 20 ms centred there. The slip
speed of a step is the largest over the tip's contacts, the force their sum.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import soundfile as sf
from tqdm import tqdm

from vibeact import schema, tactile
from vibeact.audio.synth import SynthParams, VibroSynth, quantize
from vibeact.clone.scene import TABLE_TOP_Z
from vibeact.parallel import Where, run_tasks
from vibeact.synth.behaviours import (
    OPEN_HAND,
    EpisodeLog,
    HandIK,
    Keyframe,
    Operator,
    SurfaceGeometry,
    make_episode,
    rest_move,
)
from vibeact.synth.world import (
    CONTROL_STEPS,
    FREE_OBJECTS,
    KINDS,
    OBJECT_HALF_HEIGHT,
    RIG_NAME,
    TIMESTEP,
    PhysicsParams,
    RigRecorder,
    SensorParams,
    StepTruth,
    World,
    objects_of_kind,
    quat_angle,
    quat_mul,
    quat_yaw,
    switch_off,
)

SYNTH_FILE = "synth.json"
AUDIO_FILE = "audio.flac"
ROBOT_FILE = "robot_states.parquet"
MOCAP_FILE = "object_poses.parquet"
TRUTH_FILE = "truth.parquet"
AUDIO_BITS = 24
#: Control steps rendered by the synthesizer at once (chunking does not change the samples).
RENDER_BLOCK = 10
#: Control steps per IK solve: the teleop retargeting runs at 33 Hz, the commands in between are interpolated.
IK_EVERY = 2
#: Episode lengths [s] and the gap between episodes after the hand is back at rest [s].
EPISODE_S = (5.0, 20.0)
IDLE_S = (0.3, 1.2)
#: An episode ends at least this long before the end of the session [s].
END_MARGIN_S = 0.3
#: Physics run past the requested length so the audio covers the end of every log [s].
POST_ROLL_S = 0.1
#: Default length of one session when ``synthesize`` splits a budget of minutes [s].
SESSION_S = 180.0

TASKS = {
    "fixed-object": "touch, press and slide the fingertips on the surface rig",
    "moving-object": "grasp, lift and manipulate the {object}",
}


# ── audio on its own clock ─────────────────────────────────────────────────────────────────────────


class AudioClockWriter:
    """Resamples world-clock audio onto the audio recorder's clock and writes it as FLAC as it comes.

    Audio sample ``j`` is at audio time ``j / sr``, i.e. at robot (world) time
    ``(j / sr - offset) / (1 + drift)``; world sample ``w`` of the pushed stream is at world time
    ``(w - preroll) / sr``. Values between world samples come from 4-point Lagrange interpolation.
    """

    def __init__(self, path: Path, offset_s: float, drift_ppm: float, preroll: int,
                 sample_rate: int = schema.AUDIO_SAMPLE_RATE, bits: int = AUDIO_BITS) -> None:
        self.sr, self.bits = sample_rate, bits
        self.offset, self.scale = offset_s, 1.0 + drift_ppm * 1e-6
        self.preroll = preroll
        if self._source(0) < 1.0:
            raise ValueError(f"audio pre-roll of {preroll} samples is shorter than the clock offset {offset_s} s")
        subtype = {16: "PCM_16", 24: "PCM_24"}[bits]
        self.file = sf.SoundFile(path, "w", samplerate=sample_rate, channels=schema.NUM_MICROPHONES,
                                 subtype=subtype, format="FLAC", compression_level=0.0)
        self.buf = np.zeros((schema.NUM_MICROPHONES, 0))  # channel-major
        self.buf_start = 0  # world sample index of buf[0]
        self.next_j = 0
        self.clipped = 0
        self.written = 0

    def _source(self, j: np.ndarray | int) -> np.ndarray:
        """Fractional world-sample index of audio sample(s) ``j``."""
        return ((np.asarray(j, dtype=np.float64) / self.sr - self.offset) / self.scale) * self.sr + self.preroll

    def push(self, x: np.ndarray) -> None:
        """Append world-clock samples (n, 8); write every audio-clock sample they complete."""
        xt = np.asarray(x, dtype=np.float64).T  # channel-major: long inner loops below
        self.buf = np.concatenate([self.buf, xt], axis=1) if self.buf.shape[1] else np.ascontiguousarray(xt)
        end = self.buf_start + self.buf.shape[1]
        # last output sample whose 4 taps (floor(w) - 1 ... floor(w) + 2) are all here
        j_max = math.floor(((end - 3 - self.preroll) / self.sr * self.scale + self.offset) * self.sr)
        if j_max < self.next_j:
            return
        j = np.arange(self.next_j, j_max + 1)
        w = self._source(j)
        i = np.floor(w).astype(np.int64)
        u = w - i
        r = i - self.buf_start
        y = np.empty((schema.NUM_MICROPHONES, len(j)))
        # the source index advances by one per output sample except where the clocks slip by a sample
        # (every 1 / drift samples): between slips the four taps are plain slices of the buffer
        cuts = [0, *(np.flatnonzero(np.diff(r) != 1) + 1).tolist(), len(r)]
        B = self.buf
        for a, b in zip(cuts[:-1], cuts[1:], strict=True):
            r0, m, uu = int(r[a]), b - a, u[a:b]
            um1, um2, up1 = uu - 1.0, uu - 2.0, uu + 1.0
            seg = y[:, a:b]
            np.multiply(-uu * um1 * um2 / 6.0, B[:, r0 - 1:r0 - 1 + m], out=seg)
            seg += up1 * um1 * um2 / 2.0 * B[:, r0:r0 + m]
            seg -= up1 * uu * um2 / 2.0 * B[:, r0 + 1:r0 + 1 + m]
            seg += up1 * uu * um1 / 6.0 * B[:, r0 + 2:r0 + 2 + m]
        q, frac = quantize(y.T, self.bits)
        self.clipped += round(frac * q.size)
        self.file.write(np.ascontiguousarray(q.astype(np.int32) << (32 - self.bits)))
        self.written += len(q)
        self.next_j = j_max + 1
        keep = int(np.floor(self._source(self.next_j))) - 1 - self.buf_start
        if keep > 0:
            self.buf = self.buf[:, keep:]
            self.buf_start += keep

    def close(self) -> None:
        self.file.close()

    @property
    def clipped_fraction(self) -> float:
        return self.clipped / max(1, self.written * schema.NUM_MICROPHONES)


# ── truth at 100 Hz ────────────────────────────────────────────────────────────────────────────────


def truth_log(contact: np.ndarray, force: np.ndarray, slip: np.ndarray) -> dict[str, np.ndarray]:
    """Truth-log columns from per-step arrays (steps, 4); row ``r`` is the state at ``(r + 1)`` ms."""
    n = len(contact)
    per = schema.SIM_PHYSICS_HZ // schema.DATASET_FPS  # 10 steps per row
    half = per // 2
    k = np.arange(1, (n - half) // per + 1)  # rows whose contact window lies inside the run

    def mean(x: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        cs = np.concatenate([np.zeros((1, x.shape[1])), np.cumsum(x, axis=0)])
        a, b = np.clip(a, 0, n), np.clip(b, 0, n)
        return (cs[b] - cs[a]) / np.maximum(b - a, 1)[:, None]

    stamp = k / schema.DATASET_FPS - half * TIMESTEP
    # step time (r + 1) ms in [stamp, stamp + 10 ms) -> r in [10k - 6, 10k + 4)
    c = mean(contact.astype(np.float64), per * k - half - 1, per * k + half - 1) >= 0.5
    # step time in [stamp - 5 ms, stamp + 5 ms) -> r in [10k - 11, 10k - 1)
    fa, fb = per * k - 2 * half - 1, per * k - 1
    cols: dict[str, np.ndarray] = {schema.RAW_TIME_COLUMN: stamp}
    for q, arr in (("contact", c.astype(np.float64)), ("normal_force", mean(force, fa, fb)),
                   ("slip_speed", mean(slip, fa, fb))):
        cols.update(dict(zip(schema.raw_truth_columns(q), arr.T, strict=True)))
    return cols


# ── one session ────────────────────────────────────────────────────────────────────────────────────


@dataclass
class SessionResult:
    """What :func:`write_session` made."""

    path: Path
    seconds: float
    wall_seconds: float
    episodes: list[dict]
    stats: dict
    trace: list[tuple[float, str]]  # (start time, label) of the operator's moves

    @property
    def realtime_factor(self) -> float:
        return self.seconds / self.wall_seconds if self.wall_seconds else float("inf")


def _seeds(seed: int, kind: str) -> dict[str, np.random.Generator | int]:
    ss = np.random.SeedSequence([int(seed), KINDS.index(kind)])
    names = ("physics", "sensors", "synth_params", "synth", "operator", "recorder", "servo", "schedule")
    out: dict = {}
    for name, child in zip(names, ss.spawn(len(names)), strict=True):
        out[name] = int(child.generate_state(1)[0]) if name in ("synth", "recorder", "servo") else \
            np.random.default_rng(child)
    return out


def _start_keyframe(ik: HandIK) -> Keyframe:
    pos, quat = ik.palm_pose()
    return Keyframe(pos, quat, {}, OPEN_HAND.copy())


def _work_centre(world: World) -> np.ndarray:
    if world.kind == "fixed-object":
        return SurfaceGeometry.of(world).centre[1].copy()
    return np.array([0.5, 0.0, TABLE_TOP_Z])


def _reset_objects(world: World, rng: np.random.Generator, log: list[dict], t: float) -> None:
    """A person puts back free objects that fell over or left their area (between episodes)."""
    for name in world.scene.objects:
        nominal = np.asarray(world.params.object_poses[name])
        pose = world.object_pose(name)
        tilted = quat_angle(pose[3:], nominal[3:]) > np.radians(25) and abs(_up_z(pose[3:])) < 0.95
        away = np.linalg.norm(pose[:2] - nominal[:2]) > 0.08 or pose[2] < TABLE_TOP_Z
        if tilted or away:
            q = quat_mul(quat_yaw(rng.uniform(-0.3, 0.3)), nominal[3:])
            new = np.r_[nominal[:2] + rng.uniform(-0.015, 0.015, 2), TABLE_TOP_Z + OBJECT_HALF_HEIGHT[name] + 5e-4,
                        q / np.linalg.norm(q)]
            world.place_object(name, new)
            log.append({"time": round(t, 3), "object": name, "reason": "tilted" if tilted else "moved"})


def _up_z(q: np.ndarray) -> float:
    w, x, y, _ = q
    return float(1 - 2 * (x * x + y * y))


def write_session(out_dir: str | Path, kind: str, seconds: float, seed: int, *, progress: bool = True,
                  session_id: str | None = None, ideal: tuple[str, ...] = ()) -> Path:
    """Run one synthetic session of ``kind`` for ``seconds`` and write its raw recording folder."""
    return run_session(out_dir, kind, seconds, seed, progress=progress, session_id=session_id, ideal=ideal).path


def run_session(out_dir: str | Path, kind: str, seconds: float, seed: int, *, progress: bool = True,
                session_id: str | None = None, ideal: tuple[str, ...] = ()) -> SessionResult:
    """:func:`write_session`, returning what was made and how long it took.

    ``ideal`` names perturbations of :data:`vibeact.synth.world.PERTURBATIONS` to switch off (error budgets).
    """
    if kind not in KINDS:
        raise ValueError(f"session kind {kind!r}: expected one of {KINDS}")
    shortest = EPISODE_S[0] + IDLE_S[1] + END_MARGIN_S
    if not seconds >= shortest:
        raise ValueError(f"session length {seconds} s: expected at least {shortest} s (one episode)")
    t_wall = time.perf_counter()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rngs = _seeds(seed, kind)
    physics = PhysicsParams.sample(rngs["physics"], kind)
    sensors = SensorParams.sample(rngs["sensors"], kind)
    if ideal:
        physics, sensors = switch_off(physics, sensors, tuple(ideal))
    synth_params = SynthParams.sample(rngs["synth_params"])
    world = World(physics)
    ik = HandIK(dt=IK_EVERY * schema.CONTROL_DT)
    q0 = np.r_[world.scene.home_q[: schema.NUM_ARM_JOINTS], OPEN_HAND]
    world.reset(q0, rngs["servo"])
    ik.reset(q0)
    op = Operator(world, ik, rngs["operator"], _start_keyframe(ik))
    sched = rngs["schedule"]
    mocap_objects = tuple(n for n in objects_of_kind(kind) if n not in world.fixed_poses)
    recorder = RigRecorder(sensors, mocap_objects, rngs["recorder"], world, seconds + 1.0)
    synth = VibroSynth(synth_params, rngs["synth"])
    centre = _work_centre(world)

    total_steps = int(math.ceil((seconds + POST_ROLL_S) / TIMESTEP / CONTROL_STEPS)) * CONTROL_STEPS
    n_control = total_steps // CONTROL_STEPS
    preroll_steps = int(math.ceil(sensors.audio_offset_s / TIMESTEP)) + 3
    sps = schema.AUDIO_SAMPLE_RATE // schema.SIM_PHYSICS_HZ
    audio = AudioClockWriter(out / AUDIO_FILE, sensors.audio_offset_s, sensors.audio_drift_ppm, preroll_steps * sps)
    block = StepTruth.zeros(RENDER_BLOCK * CONTROL_STEPS)
    audio.push(synth.render(np.zeros((preroll_steps, 4), bool), *(np.zeros((preroll_steps, 4)),) * 3,
                            np.full((preroll_steps, 4), block.texture_freq[0, 0]),
                            np.zeros((preroll_steps, schema.NUM_JOINTS))))
    contact = np.zeros((total_steps, schema.NUM_FINGERS), dtype=bool)
    force = np.zeros((total_steps, schema.NUM_FINGERS), dtype=np.float32)
    slip = np.zeros((total_steps, schema.NUM_FINGERS), dtype=np.float32)

    episodes: list[EpisodeLog] = []
    resets: list[dict] = []
    ep: EpisodeLog | None = None
    state, state_until = "idle", sched.uniform(*IDLE_S)  # the hand starts at rest, high over the table
    bar = tqdm(total=round(seconds), desc=f"synth {kind}", unit="s", disable=not progress, leave=False)
    shown = 0
    step0 = 0
    for n in range(n_control):
        t = n * CONTROL_STEPS * TIMESTEP
        # ── the session's schedule: rest → idle → episode → rest ...
        if state == "rest" and op.done:
            if kind == "moving-object":
                _reset_objects(world, sched, resets, t)
            state, state_until = "idle", t + sched.uniform(*IDLE_S)
        elif state == "idle" and t >= state_until:
            left = seconds - t - END_MARGIN_S
            if left >= EPISODE_S[0]:
                duration = min(sched.uniform(*EPISODE_S), left)
                target = FREE_OBJECTS[int(sched.integers(len(FREE_OBJECTS)))] if kind == "moving-object" else None
                ep = EpisodeLog("surface_strokes" if kind == "fixed-object" else "object_manipulation",
                                task=TASKS[kind].format(object=target), start=round(t, 3))
                ep.info["planned_s"] = round(duration, 3)
                op.start(make_episode(kind, op, ep, duration, target), t)
                state, state_until = "episode", t + min(EPISODE_S[1], left)
            else:
                state, state_until = "done", math.inf
        elif state == "episode" and ((op.done and t >= ep.start + EPISODE_S[0]) or t >= state_until):
            ep.end = round(t, 3)
            episodes.append(ep)
            ep = None
            op.play(rest_move(op, centre), t)
            state = "rest"
        cmd = op.command(t)
        row = (n % RENDER_BLOCK) * CONTROL_STEPS
        world.run(cmd, block, offset=row, recorder=recorder)
        op.observe(block, slice(row, row + CONTROL_STEPS))
        if (n + 1) % RENDER_BLOCK == 0 or n == n_control - 1:
            k = row + CONTROL_STEPS
            s = slice(step0, step0 + k)
            contact[s], force[s], slip[s] = block.contact[:k], block.normal_force[:k], block.slip_speed[:k]
            audio.push(synth.render(block.contact[:k], block.normal_force[:k], block.slip_speed[:k],
                                    block.approach_speed[:k], block.texture_freq[:k], block.joint_speed[:k]))
            block.clear()
            step0 += k
        if progress and int(t) > shown:
            bar.update(min(int(t), round(seconds)) - shown)
            shown = min(int(t), round(seconds))
    bar.close()
    audio.close()
    if not episodes:
        raise RuntimeError(f"session of {seconds} s produced no episode")

    robot = recorder.robot_log()
    pd.DataFrame(robot).to_parquet(out / ROBOT_FILE, index=False)
    objects: list[dict] = []
    if mocap_objects:
        pd.DataFrame(recorder.mocap_log()).to_parquet(out / MOCAP_FILE, index=False)
        objects = [{"name": n, "tracking": "mocap", "file": MOCAP_FILE} for n in mocap_objects]
    if RIG_NAME in world.fixed_poses:
        objects.insert(0, {"name": RIG_NAME, "tracking": "fixed", "pose": recorder.fixed_pose(world, RIG_NAME)})
    truth = truth_log(contact, force.astype(np.float64), slip.astype(np.float64))
    pd.DataFrame(truth).to_parquet(out / TRUTH_FILE, index=False)

    sid = session_id or f"synth-{kind}-{seed}"
    info = {
        "format_version": schema.RECORDING_FORMAT_VERSION,
        "session_id": sid,
        "robot": "xarm7", "hand": "leap", "hand_side": "right",
        "kind": kind,
        "task": TASKS[kind].format(object="objects"),
        "calibration_id": "synthetic-nominal",
        "audio": {"file": AUDIO_FILE, "sample_rate": schema.AUDIO_SAMPLE_RATE, "channels": list(schema.MICROPHONES)},
        "clock": {"audio_offset_s": sensors.audio_offset_s, "audio_drift_ppm": sensors.audio_drift_ppm},
        "robot_log": {"file": ROBOT_FILE},
        "objects": objects,
        "truth": {"file": TRUTH_FILE},
        "episodes": [{"start": e.start, "end": e.end, "task": e.task} for e in episodes],
        "synthetic": {"generator": "vibeact.synth", "seed": int(seed), "details": SYNTH_FILE},
    }
    (out / schema.SESSION_FILE).write_text(json.dumps(info, indent=2) + "\n")
    stats = session_stats(contact, slip, episodes, audio.clipped_fraction)
    synth_info = {
        "generator": "vibeact.synth",
        "seed": int(seed),
        "kind": kind,
        "seconds": seconds,
        "switched_off": sorted(ideal),
        "physics": physics.to_json(),
        "sensors": sensors.to_json(),
        "synth": synth_params.to_json(),
        "synth_seed": rngs["synth"],
        "episodes": [e.to_json() for e in episodes],
        "object_resets": resets,
        "stats": stats,
    }
    (out / SYNTH_FILE).write_text(json.dumps(synth_info, indent=1) + "\n")
    wall = time.perf_counter() - t_wall
    return SessionResult(out, seconds, wall, [e.to_json() for e in episodes], stats, op.trace)


def session_stats(contact: np.ndarray, slip: np.ndarray, episodes: list[EpisodeLog], clipped: float) -> dict:
    """Per-finger contact / slip fractions and onsets (at 1 kHz), and the behaviours' event counts."""
    onsets = (contact[1:] & ~contact[:-1]).sum(axis=0)
    slipping = contact & (slip > tactile.DEFAULT_PARAMS.slip_threshold)
    events: dict[str, int] = {}
    for e in episodes:
        for k, v in e.events.items():
            events[k] = events.get(k, 0) + v
    return {
        "contact_fraction": {f: round(float(contact[:, i].mean()), 4) for i, f in enumerate(schema.FINGERS)},
        "slip_fraction": {f: round(float(slipping[:, i].mean()), 4) for i, f in enumerate(schema.FINGERS)},
        "onsets": {f: int(onsets[i]) for i, f in enumerate(schema.FINGERS)},
        "events": dict(sorted(events.items())),
        "audio_clipped_fraction": clipped,
    }


# ── several sessions ───────────────────────────────────────────────────────────────────────────────


def session_seed(seed: int, index: int) -> int:
    """Seed of session ``index`` of a :func:`synthesize` run with ``seed``."""
    return int(np.random.SeedSequence([int(seed), int(index)]).generate_state(1)[0])


def synthesize(kind: str, minutes: float, seed: int, out: str | Path, *, session_seconds: float = SESSION_S,
               workers: int = 1, ray: str | None = None, progress: bool = True,
               ideal: tuple[str, ...] = ()) -> list[Path]:
    """Synthesize ``minutes`` of ``kind`` sessions (a few minutes each) under ``out``; returns their folders.

    Session ``i`` is ``out/<kind>-<seed>-<i:03d>`` with seed :func:`session_seed`; the same arguments give
    the same bytes, whatever runs them (``workers`` local processes, or Ray tasks on the cluster at ``ray``,
    which write to ``out`` themselves: an absolute path on a shared filesystem on a cluster).
    """
    if kind not in KINDS:
        raise ValueError(f"session kind {kind!r}: expected one of {KINDS}")
    total = float(minutes) * 60.0
    n = max(1, math.ceil(total / session_seconds - 1e-9))
    seconds = total / n
    out = Path(out)
    jobs = {f"session {kind}-{seed}-{i:03d}": (out / f"{kind}-{seed}-{i:03d}", kind, seconds, session_seed(seed, i),
                                                f"synth-{kind}-{seed}-{i:03d}") for i in range(n)}
    results: dict[str, SessionResult] = {}
    tasks = ((name, (*job, progress and workers <= 1 and not ray, tuple(ideal))) for name, job in jobs.items())
    run_tasks(_one, tasks, where=Where(workers, ray), total=n, on_result=results.__setitem__,
              desc=f"synth {kind}", unit="session", progress=progress)
    ordered = [results[name] for name in jobs]
    if progress:
        print(summary_table(ordered))
    return [r.path for r in ordered]


def _one(path: Path, kind: str, seconds: float, seed: int, sid: str, progress: bool,
         ideal: tuple[str, ...] = ()) -> SessionResult:
    return run_session(path, kind, seconds, seed, progress=progress, session_id=sid, ideal=ideal)


def summary_table(results: list[SessionResult]) -> str:
    """One line per session: length, episodes, contact / slip fractions, events, speed."""
    head = f"{'session':<34} {'s':>6} {'eps':>4} {'contact %':>9} {'slip %':>7} {'onsets':>6} {'x rt':>6}"
    rows = [head, "-" * len(head)]
    for r in results:
        st = r.stats
        c = 100 * np.mean(list(st["contact_fraction"].values()))
        s = 100 * np.mean(list(st["slip_fraction"].values()))
        rows.append(f"{r.path.name:<34} {r.seconds:6.0f} {len(r.episodes):4d} {c:9.1f} {s:7.1f} "
                    f"{sum(st['onsets'].values()):6d} {r.realtime_factor:6.1f}")
    ev: dict[str, int] = {}
    for r in results:
        for k, v in r.stats["events"].items():
            ev[k] = ev.get(k, 0) + v
    if ev:
        rows.append("events: " + ", ".join(f"{k} {v}" for k, v in sorted(ev.items())))
    if "grasp" in ev:
        rows.append(f"grasps lifting the object: {ev.get('lifted', 0)}/{ev['grasp']}")
    return "\n".join(rows)


__all__ = ["FREE_OBJECTS", "run_session", "summary_table", "synthesize", "write_session"]
