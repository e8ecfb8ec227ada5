"""Small generated raw sessions in the recording format, for the demo, the tests and the benchmarks.

These are not physically meaningful (the synthetic rig is): smooth joint trajectories, a tracked cube and
a fixed surface rig, and 8-channel audio with a noise floor and damped resonant bursts. They exercise
every part of the recording format: a jittered robot log at its own rate, a mocap log at another, audio
on its own clock with an offset.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import soundfile as sf

from vibeact import schema

EXAMPLE_OBJECTS = ({"name": "surface_rig", "tracking": "fixed", "pose": [0.55, -0.25, 0.75, 1.0, 0.0, 0.0, 0.0]},
                   {"name": "cube", "tracking": "mocap", "file": "object_poses.parquet"})
#: Arm pose the example trajectories wander around (the xArm7's home pose, hand above the table).
ARM_HOME = np.array([0.0, -0.247, 0.0, 0.909, 0.0, 1.15644, 0.0])
#: Where the cube sweeps to: just beyond the index fingertip of the clone's rig in that pose, so that the
#: example sessions have touches and slides to label.
CUBE_SWEEP_CENTER = np.array([0.558, 0.048, 1.0355])


def example_audio(seconds: float, rng: np.random.Generator, bits: int) -> np.ndarray:
    """(frames, 8) integer samples at full scale of ``bits``: noise floor plus per-finger bursts."""
    sr = schema.AUDIO_SAMPLE_RATE
    n = int(round(seconds * sr))
    x = rng.normal(0.0, 2e-3, size=(n, schema.NUM_MICROPHONES))
    t = np.arange(int(0.05 * sr)) / sr
    for _ in range(max(1, int(seconds * 3))):
        at = int(rng.integers(0, max(1, n - len(t))))
        finger = int(rng.integers(0, schema.NUM_FINGERS))
        for mic in range(schema.MICS_PER_FINGER):
            ch = finger * schema.MICS_PER_FINGER + mic
            f0 = rng.uniform(800, 6000)
            x[at:at + len(t), ch] += rng.uniform(0.05, 0.5) * np.exp(-t * 80) * np.sin(2 * np.pi * f0 * t)
    full = 2 ** (bits - 1)
    return np.clip(np.round(x * full), -full, full - 1).astype(np.int32)


def write_example_session(
    out_dir: str | Path,
    *,
    seconds: float = 6.0,
    episodes: int = 2,
    seed: int = 0,
    robot_hz: float = 250.0,
    jitter_s: float = 2e-4,
    mocap_hz: float = 120.0,
    audio_offset_s: float = 0.013,
    audio_format: str = "flac",
    bits: int = 24,
    truth: bool = False,
    session_id: str | None = None,
) -> Path:
    """Write one raw session folder and return it."""
    rng = np.random.default_rng(seed)
    d = Path(out_dir)
    d.mkdir(parents=True, exist_ok=True)

    # robot log on its own clock, with timestamp jitter
    n = int(seconds * robot_hz) + 1
    t = np.arange(n) / robot_hz + rng.uniform(-jitter_s, jitter_s, n)
    t[0], t[-1] = 0.0, (n - 1) / robot_hz
    t = np.maximum.accumulate(t + np.arange(n) * 1e-9)
    freq = rng.uniform(0.2, 1.0, schema.NUM_JOINTS)
    phase = rng.uniform(0, 2 * np.pi, schema.NUM_JOINTS)
    amp = np.r_[rng.uniform(0.01, 0.04, schema.NUM_ARM_JOINTS), rng.uniform(0.05, 0.3, schema.NUM_HAND_JOINTS)]
    side = np.array(["rot" in j for j in schema.HAND_JOINTS])  # keep the fingers from crossing sideways
    amp[schema.NUM_ARM_JOINTS:][side] = 0.03
    centre = np.r_[ARM_HOME, np.where(side, 0.0, 0.3)]
    w = 2 * np.pi * freq
    pos = centre + amp * np.sin(w * t[:, None] + phase)
    vel = amp * w * np.cos(w * t[:, None] + phase)
    hold = np.floor(t * 50) / 50  # commands at 50 Hz, aimed 20 ms ahead
    target = centre + amp * np.sin(w * (hold[:, None] + 0.02) + phase)
    log = {schema.RAW_TIME_COLUMN: t}
    for q, arr in (("pos", pos), ("vel", vel), ("target", target)):
        log.update(dict(zip(schema.raw_joint_columns(q), arr.T, strict=True)))
    pd.DataFrame(log).to_parquet(d / "robot_states.parquet")

    # mocap log of the cube
    m = int(seconds * mocap_hz) + 1
    tm = np.arange(m) / mocap_hz
    yaw = 0.1 * np.sin(2 * np.pi * 0.3 * tm)
    lift = 0.006 * np.sin(2 * np.pi * 0.5 * tm + rng.uniform(0, 2 * np.pi))  # up against the tip and away
    slide = 0.02 * np.sin(2 * np.pi * 0.3 * tm)  # along it while touching
    poses = np.stack([CUBE_SWEEP_CENTER[0] + slide, CUBE_SWEEP_CENTER[1] + 0 * tm, CUBE_SWEEP_CENTER[2] + lift,
                      np.cos(yaw / 2), 0 * tm, 0 * tm, np.sin(yaw / 2)], axis=1)
    mocap = {schema.RAW_TIME_COLUMN: tm, **dict(zip(schema.raw_pose_columns("cube"), poses.T, strict=True))}
    pd.DataFrame(mocap).to_parquet(d / "object_poses.parquet")

    # audio on its own clock: it starts audio_offset_s before the robot log and runs a little longer
    audio = example_audio(seconds + audio_offset_s + 0.05, rng, bits)
    subtype = {16: "PCM_16", 24: "PCM_24"}[bits]
    audio_file = f"audio.{audio_format}"
    sf.write(d / audio_file, audio << (32 - bits), schema.AUDIO_SAMPLE_RATE, subtype=subtype)

    info: dict = {
        "format_version": schema.RECORDING_FORMAT_VERSION,
        "session_id": session_id or f"example-{seed:03d}",
        "robot": "xarm7",
        "hand": "leap",
        "hand_side": "right",
        "kind": "moving-object",
        "task": "touch and slide on the surface rig, then push the cube",
        "calibration_id": "example",
        "audio": {"file": audio_file, "sample_rate": schema.AUDIO_SAMPLE_RATE,
                  "channels": list(schema.MICROPHONES)},
        "clock": {"audio_offset_s": audio_offset_s, "audio_drift_ppm": 0.0},
        "robot_log": {"file": "robot_states.parquet"},
        "objects": [dict(o) for o in EXAMPLE_OBJECTS],
        "episodes": [],
    }
    edges = np.linspace(0.2, seconds - 0.2, episodes + 1)
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        info["episodes"].append({"start": round(float(a), 4), "end": round(float(b) - 0.1, 4)})

    if truth:
        tt = np.arange(int(seconds * schema.DATASET_FPS) + 1) / schema.DATASET_FPS
        contact = (np.sin(tt[:, None] * 3 + np.arange(4)) > 0.3).astype(float)
        cols = {schema.RAW_TIME_COLUMN: tt}
        values = {"contact": contact, "normal_force": contact * 2.0, "slip_speed": contact * 0.01}
        for q, arr in values.items():
            cols.update(dict(zip(schema.raw_truth_columns(q), arr.T, strict=True)))
        pd.DataFrame(cols).to_parquet(d / "truth.parquet")
        info["truth"] = {"file": "truth.parquet"}

    (d / schema.SESSION_FILE).write_text(json.dumps(info, indent=2) + "\n")
    return d
