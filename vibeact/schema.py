"""The one vibeact dataset schema.

Every module takes its feature keys, shapes, rates, finger and microphone order, label layout and version
constants from here; nothing else spells a key string.

Units
-----
Everything is SI: seconds, metres, radians, newtons, metres per second (slip speeds too: 5 mm/s is
``0.005``), radians per second, quaternions as ``(w, x, y, z)``. Audio samples are float32 in ``[-1, 1)``
(full scale of the recorded bit depth). Time in a dataset is the LeRobot ``timestamp``: seconds since
the episode's first frame on the robot clock.

This module imports nothing of vibeact's.
"""

from __future__ import annotations

from typing import Final

# ── versions ───────────────────────────────────────────────────────────────────────────────────────
#: Version of this schema (feature keys, shapes, label layout). A dataset records the schema version it
#: was written with; readers refuse a different major version.
SCHEMA_VERSION: Final = "1.0"
#: Version of the raw teleop recording format read by ``vibeact ingest`` (docs/recording_format.md).
RECORDING_FORMAT_VERSION: Final = 1
#: Our own metadata file beside LeRobot's ``info.json`` (audio location, versions, history).
VIBEACT_META_PATH: Final = "meta/vibeact.json"
#: Content version of a freshly ingested dataset; every later operation bumps the minor number.
FIRST_CONTENT_VERSION: Final = "1.0"
#: Prefix of the Hub tag that names a content version (``vibeact-1.2``). It is deliberately not a PEP 440
#: version so LeRobot's ``v3.0`` codebase-tag resolution never mistakes it for one.
CONTENT_TAG_PREFIX: Final = "vibeact-"

# ── rates ──────────────────────────────────────────────────────────────────────────────────────────
#: Frame rate of datasets ingested from teleop recordings (LeRobot stores fps as an integer).
DATASET_FPS: Final = 100
#: Simulator physics rate and substeps per action: the control rate is 1000/15 Hz (about 66.7 Hz).
SIM_PHYSICS_HZ: Final = 1000
SIM_SUBSTEPS: Final = 15
CONTROL_HZ: Final = SIM_PHYSICS_HZ / SIM_SUBSTEPS
CONTROL_DT: Final = 1.0 / CONTROL_HZ

# ── robot ──────────────────────────────────────────────────────────────────────────────────────────
ROBOT_TYPE: Final = "xarm7_leap_right"
ARM_JOINTS: Final = tuple(f"joint{i}" for i in range(1, 8))
#: Fingers in the paper's order. Every per-finger array in vibeact follows it.
FINGERS: Final = ("index", "middle", "ring", "thumb")
NUM_FINGERS: Final = len(FINGERS)
_FINGER_PREFIX: Final = {"index": "if", "middle": "mf", "ring": "rf", "thumb": "th"}
#: LEAP hand joints, four per finger, in finger order (names as in the LEAP hand's MJCF).
HAND_JOINTS: Final = (
    *(f"{_FINGER_PREFIX[f]}_{j}" for f in FINGERS[:3] for j in ("mcp", "rot", "pip", "dip")),
    "th_cmc",
    "th_axl",
    "th_mcp",
    "th_ipl",
)
JOINTS: Final = tuple(f"arm.{j}" for j in ARM_JOINTS) + tuple(f"hand.{j}" for j in HAND_JOINTS)
NUM_ARM_JOINTS: Final = len(ARM_JOINTS)
NUM_HAND_JOINTS: Final = len(HAND_JOINTS)
NUM_JOINTS: Final = len(JOINTS)

# ── audio ──────────────────────────────────────────────────────────────────────────────────────────
AUDIO_SAMPLE_RATE: Final = 48_000
MICS_PER_FINGER: Final = 2
#: Microphone channel order of every audio file: index-1, index-2, middle-1, ..., thumb-2.
MICROPHONES: Final = tuple(f"{f}-{k}" for f in FINGERS for k in range(1, MICS_PER_FINGER + 1))
NUM_MICROPHONES: Final = len(MICROPHONES)
#: The fingertip audio stream. Named like the upstream LeRobot audio work (``observation.audio.<name>``)
#: so a native LeRobot audio feature can take it over; it is kept outside parquet.
AUDIO_KEY: Final = "observation.audio.fingertips"
#: Pad mask of an audio window in a training sample (LeRobot's ``_is_pad`` convention: True = padding).
AUDIO_PAD_KEY: Final = AUDIO_KEY + "_is_pad"
AUDIO_CODEC: Final = "flac"
#: FLAC subtypes we store losslessly (soundfile names). Recordings keep their bit depth.
AUDIO_SUBTYPES: Final = {"PCM_16": 16, "PCM_24": 24}
AUDIO_PATH_TEMPLATE: Final = "audio/{audio_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.flac"
AUDIO_FILES_PER_CHUNK: Final = 1000
#: Estimator window: the last 200 ms of audio ending at a frame's timestamp.
AUDIO_WINDOW_S: Final = 0.2
AUDIO_WINDOW_SAMPLES: Final = round(AUDIO_WINDOW_S * AUDIO_SAMPLE_RATE)

# ── parquet features ───────────────────────────────────────────────────────────────────────────────
STATE_KEY: Final = "observation.state"  # joint positions [rad], arm then hand
VELOCITY_KEY: Final = "observation.velocity"  # joint velocities [rad/s]
ACTION_KEY: Final = "action"  # commanded joint position targets [rad]
OBJECT_POSE_PREFIX: Final = "observation.object_pose."
POSE_NAMES: Final = ("x", "y", "z", "qw", "qx", "qy", "qz")
TIMESTAMP_KEY: Final = "timestamp"
TASK_KEY: Final = "task"
FRAME_INDEX_KEY: Final = "frame_index"
EPISODE_INDEX_KEY: Final = "episode_index"
INDEX_KEY: Final = "index"

# Labels, filled by the clone's labelling run (one value per finger unless noted).
LABEL_CONTACT_KEY: Final = "label.contact"  # 1.0 while the fingertip touches anything
LABEL_NORMAL_FORCE_KEY: Final = "label.normal_force"  # [N], summed over the fingertip's contacts
LABEL_SLIP_SPEED_KEY: Final = "label.slip_speed"  # [m/s], max tangential speed over the contacts
LABEL_ONSET_KEY: Final = "label.onset"  # e: 3-step onset pulse
LABEL_SLIP_KEY: Final = "label.slip"  # b: slip presence (speed above the threshold)
LABEL_TACTILE_KEY: Final = "label.tactile"  # z: [b, m, e] x 4 fingers, the paper's 12-D vector
#: Raw per-finger quantities: every tactile variant can be recomputed from these without a replay.
LABEL_RAW_KEYS: Final = (LABEL_CONTACT_KEY, LABEL_NORMAL_FORCE_KEY, LABEL_SLIP_SPEED_KEY)
LABEL_KEYS: Final = (*LABEL_RAW_KEYS, LABEL_ONSET_KEY, LABEL_SLIP_KEY, LABEL_TACTILE_KEY)
#: The labels the estimator (and its linear probe) learns from: onset, slip presence, slip speed.
ESTIMATOR_LABEL_KEYS: Final = (LABEL_ONSET_KEY, LABEL_SLIP_KEY, LABEL_SLIP_SPEED_KEY)

# Ground truth of a simulated world (synthetic rig only), same meaning and units as the raw labels.
TRUTH_CONTACT_KEY: Final = "truth.contact"
TRUTH_NORMAL_FORCE_KEY: Final = "truth.normal_force"
TRUTH_SLIP_SPEED_KEY: Final = "truth.slip_speed"
TRUTH_KEYS: Final = (TRUTH_CONTACT_KEY, TRUTH_NORMAL_FORCE_KEY, TRUTH_SLIP_SPEED_KEY)

#: Layout of the 12-D tactile vector: finger-major, then (slip presence b, slip magnitude m, onset e).
TACTILE_COMPONENTS: Final = ("slip", "slip_magnitude", "onset")
TACTILE_DIM: Final = NUM_FINGERS * len(TACTILE_COMPONENTS)
TACTILE_NAMES: Final = tuple(f"{f}.{c}" for f in FINGERS for c in TACTILE_COMPONENTS)

# ── simulation policy observations (vibeact.envs, vibeact.policy, vibeact.deploy) ─────────────────────
OBS_PROPRIO_KEY: Final = "proprio"  # 23 joint positions + 23 joint targets, each mapped to [-1, 1] by its range
OBS_POINT_CLOUD_KEY: Final = "point_cloud"  # (N, 3) points in the task frame [m]
OBS_TACTILE_KEY: Final = "tactile"  # the observed components of z (absent for the "none" variant)


# ── raw recording format (docs/recording_format.md) ──────────────────────────────────────────────
SESSION_FILE: Final = "session.json"
RAW_TIME_COLUMN: Final = "timestamp"  # seconds on the logging device's own clock


def raw_joint_columns(quantity: str) -> tuple[str, ...]:
    """Columns of the robot-state log for ``quantity`` in ``("pos", "vel", "target")``, in JOINTS order."""
    if quantity not in ("pos", "vel", "target"):
        raise ValueError(f"quantity {quantity!r}: expected 'pos', 'vel' or 'target'")
    return tuple(f"{j}.{quantity}" for j in JOINTS)


def raw_pose_columns(name: str) -> tuple[str, ...]:
    """Columns of the object-pose (mocap) log for one object."""
    return tuple(f"{name}.{c}" for c in POSE_NAMES)


def raw_truth_columns(quantity: str) -> tuple[str, ...]:
    """Columns of a simulated world's truth log for ``quantity`` in ``("contact", "normal_force",
    "slip_speed")``, in finger order."""
    return tuple(f"{f}.{quantity}" for f in FINGERS)


#: truth dataset key -> truth-log quantity
TRUTH_QUANTITIES: Final = {
    TRUTH_CONTACT_KEY: "contact",
    TRUTH_NORMAL_FORCE_KEY: "normal_force",
    TRUTH_SLIP_SPEED_KEY: "slip_speed",
}


def tactile_index(finger: str, component: str) -> int:
    """Position of ``finger``'s ``component`` (one of TACTILE_COMPONENTS) in the 12-D tactile vector."""
    return FINGERS.index(finger) * len(TACTILE_COMPONENTS) + TACTILE_COMPONENTS.index(component)


def object_pose_key(name: str) -> str:
    """Feature key of a tracked object's pose (position [m] + quaternion wxyz)."""
    if not name or not name.replace("_", "").isalnum():
        raise ValueError(f"object name {name!r}: expected letters, digits and '_' only")
    return OBJECT_POSE_PREFIX + name


def _vector(n_or_names: tuple[str, ...], dtype: str = "float32") -> dict:
    return {"dtype": dtype, "shape": (len(n_or_names),), "names": list(n_or_names)}


def dataset_features(
    objects: tuple[str, ...] | list[str] = (),
    *,
    labels: bool = False,
    truth: bool = False,
) -> dict[str, dict]:
    """LeRobot ``features`` of a vibeact dataset.

    Parameters
    ----------
    objects
        Names of the tracked objects; each gets a 7-D pose feature.
    labels
        Include the label columns written by the clone's labelling run.
    truth
        Include the ground-truth columns a simulated world records.

    The audio stream is not a parquet feature; its layout is in ``meta/vibeact.json`` (``AUDIO_KEY``).
    LeRobot adds ``timestamp``, ``frame_index``, ``episode_index``, ``index`` and ``task_index`` itself.
    """
    features: dict[str, dict] = {
        STATE_KEY: _vector(JOINTS),
        VELOCITY_KEY: _vector(JOINTS),
        ACTION_KEY: _vector(JOINTS),
    }
    for name in objects:
        features[object_pose_key(name)] = _vector(POSE_NAMES)
    if labels:
        for key in (LABEL_CONTACT_KEY, LABEL_NORMAL_FORCE_KEY, LABEL_SLIP_SPEED_KEY, LABEL_ONSET_KEY,
                    LABEL_SLIP_KEY):
            features[key] = _vector(FINGERS)
        features[LABEL_TACTILE_KEY] = _vector(TACTILE_NAMES)
    if truth:
        for key in TRUTH_KEYS:
            features[key] = _vector(FINGERS)
    return features


def objects_of(features: dict[str, dict]) -> tuple[str, ...]:
    """Names of the tracked objects in a feature dict, in their order."""
    return tuple(k[len(OBJECT_POSE_PREFIX):] for k in features if k.startswith(OBJECT_POSE_PREFIX))


def audio_info() -> dict:
    """Static description of the fingertip audio stream, stored in ``meta/vibeact.json``."""
    return {
        "sample_rate": AUDIO_SAMPLE_RATE,
        "channels": NUM_MICROPHONES,
        "channel_names": list(MICROPHONES),
        "codec": AUDIO_CODEC,
        "path": AUDIO_PATH_TEMPLATE,
    }
