"""The rerun entity paths of vibeact's recordings (episodes and live runs share them), and nothing else.

Layout (``ENTITY_PATHS`` lists the fixed ones)::

    episode/info                      TextDocument (static)       dataset, episode, task, microphones, scales
    audio/<mic>                       Scalars, timestamp only     8 waveforms (schema.MICROPHONES order)
    spectrogram/<mic>                 DepthImage + colormap       log-mel of the last second, every stride
    labels/<quantity>/<finger>        Scalars                     contact, onset, slip, slip_magnitude [m/s],
                                                                  normal_force [N] (clone labels)
    predictions/<quantity>/<finger>   Scalars                     onset, slip, slip_magnitude (the estimator's
                                                                  12-D tactile vector [b, m, e]) and
                                                                  onset_prob, slip_prob
    joints/<signal>/arm | hand        Scalars (7 | 16 series)     signal: state, velocity, action
    scene/world/<geom>                static primitives           floor, pedestal (world-body geoms)
    scene/bodies/<body>               Transform3D over time       one per body with geoms (``/`` → ``.``)
    scene/bodies/<body>/<geom>        static Transform3D + shape  boxes, capsules, cylinders, spheres, ...
    scene/contacts/<finger>           Points3D over time          fingertip contact points (dist <= 0)
    scene/slip/<finger>               Arrows3D over time          tangential slip velocity x arrow_scale_s
"""

from __future__ import annotations

from vibeact import schema

AUDIO = "audio"
SPECTROGRAM = "spectrogram"
LABELS = "labels"
PREDICTIONS = "predictions"
JOINTS = "joints"
SCENE = "scene"
INFO = "episode/info"
FRAME_TIMELINE = "frame_index"
TIME_TIMELINE = "timestamp"

#: label quantities logged per finger (``labels/<quantity>/<finger>``)
LABEL_QUANTITIES = ("contact", "onset", "slip", "slip_magnitude", "normal_force")
#: prediction quantities: the tactile vector's components, and (episodes only) the two probabilities
PREDICTION_QUANTITIES = ("onset", "slip", "slip_magnitude")
PROBABILITY_QUANTITIES = ("onset_prob", "slip_prob")
JOINT_SIGNALS = ("state", "velocity", "action")
#: the two joint groups, each its own entity (and plot): slices of ``schema.JOINTS``
JOINT_PARTS = {"arm": slice(0, schema.NUM_ARM_JOINTS), "hand": slice(schema.NUM_ARM_JOINTS, schema.NUM_JOINTS)}


def audio_path(mic: str) -> str:
    return f"{AUDIO}/{mic}"


def spectrogram_path(mic: str) -> str:
    return f"{SPECTROGRAM}/{mic}"


def label_path(quantity: str, finger: str) -> str:
    return f"{LABELS}/{quantity}/{finger}"


def prediction_path(quantity: str, finger: str) -> str:
    return f"{PREDICTIONS}/{quantity}/{finger}"


def joint_path(signal: str, part: str = "arm") -> str:
    """``joints/<signal>/<part>``, part ``arm`` (7 series) or ``hand`` (16)."""
    if part not in JOINT_PARTS:
        raise ValueError(f"joint part {part!r}: expected one of {sorted(JOINT_PARTS)}")
    return f"{JOINTS}/{signal}/{part}"


def body_path(body_name: str) -> str:
    return f"{SCENE}/bodies/{body_name.replace('/', '.')}"


def contact_path(finger: str) -> str:
    return f"{SCENE}/contacts/{finger}"


def slip_path(finger: str) -> str:
    return f"{SCENE}/slip/{finger}"


ENTITY_PATHS = {
    "info": [INFO],
    "audio": [audio_path(m) for m in schema.MICROPHONES],
    "spectrogram": [spectrogram_path(m) for m in schema.MICROPHONES],
    "labels": [label_path(q, f) for q in LABEL_QUANTITIES for f in schema.FINGERS],
    "predictions": [prediction_path(q, f) for q in (*PREDICTION_QUANTITIES, *PROBABILITY_QUANTITIES)
                    for f in schema.FINGERS],
    "joints": [joint_path(s, p) for s in JOINT_SIGNALS for p in JOINT_PARTS],
    "contacts": [contact_path(f) for f in schema.FINGERS],
    "slip": [slip_path(f) for f in schema.FINGERS],
}
