"""Log one dataset episode to rerun: fingertip audio, spectrograms, labels, predictions, joints, the clone scene.

Conventions follow LeRobot's own viewer (``lerobot-dataset-viz``): a ``frame_index`` sequence timeline and a
``timestamp`` timeline (here a *duration*: seconds since the episode's first frame, so the viewer shows
``+1.234 s`` rather than a 1970 date), ``rr.Scalars`` for signals, and a default blueprint. Everything of an
episode is sent in columns (``send_columns``), never one ``rr.log`` per sample or frame.

The entity layout is :mod:`vibeact.viz.paths` (:class:`~vibeact.viz.live.LiveLogger` uses the same), the
default layout and the series styles :mod:`vibeact.viz.layout`.

Audio is shown peak-preserving decimated: with ``audio_decimation`` k > 1 every block of ``2k`` samples is
shown by its minimum and maximum sample (at their own sample times), ``2 * sample_rate / (2k)`` points per
second; ``k = 1`` logs every sample. The spectrogram images are 64 mel rows (high frequencies at the top) by
the frames of the last ``spectrogram_window_s`` seconds ending at the frame, computed with the estimator's
log-mel (n_fft 2048, hop 512, f_min 500 Hz, absolute dB) and quantised to 8 bits over the episode's
1st–99.9th percentile of dB values (that range is logged beside the images as ``db_low``/``db_high``); they
are shown with the Inferno colormap.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numpy as np

from vibeact import schema
from vibeact.viz import layout
from vibeact.viz.layout import FINGER_COLORS, blueprint  # noqa: F401  (re-exported)
from vibeact.viz.paths import (  # noqa: F401  (re-exported: the entity layout)
    AUDIO,
    ENTITY_PATHS,
    FRAME_TIMELINE,
    INFO,
    JOINT_PARTS,
    JOINT_SIGNALS,
    JOINTS,
    LABEL_QUANTITIES,
    LABELS,
    PREDICTION_QUANTITIES,
    PREDICTIONS,
    PROBABILITY_QUANTITIES,
    SCENE,
    SPECTROGRAM,
    TIME_TIMELINE,
    audio_path,
    body_path,
    contact_path,
    joint_path,
    label_path,
    prediction_path,
    slip_path,
    spectrogram_path,
)


def _rr():
    import rerun as rr

    return rr


def frame_indexes(frame_index: np.ndarray, timestamp: np.ndarray) -> list:
    """The two timelines of frame-rate data."""
    rr = _rr()
    return [rr.TimeColumn(FRAME_TIMELINE, sequence=np.asarray(frame_index, dtype=np.int64)),
            rr.TimeColumn(TIME_TIMELINE, duration=np.asarray(timestamp, dtype=np.float64))]


# ── audio ──────────────────────────────────────────────────────────────────────────────────────────


def decimate_audio(audio: np.ndarray, factor: int) -> tuple[np.ndarray, np.ndarray]:
    """Peak-preserving decimation of ``(channels, n)`` audio: sample indices ``(channels, m)`` and values.

    ``factor`` 1 keeps every sample. Otherwise each block of ``2 * factor`` samples (the last one may be
    shorter) is represented by its minimum and its maximum sample, in time order: ``m = 2 * ceil(n / (2k))``.
    """
    audio = np.asarray(audio)
    c, n = audio.shape
    if factor <= 1 or n == 0:
        idx = np.broadcast_to(np.arange(n), (c, n))
        return idx, audio
    block = 2 * factor
    nb = -(-n // block)
    padded = np.empty((c, nb * block), dtype=audio.dtype)
    padded[:, :n] = audio
    padded[:, n:] = audio[:, -1:]  # repeat the last sample: never a new extreme
    blocks = padded.reshape(c, nb, block)
    lo, hi = blocks.argmin(-1), blocks.argmax(-1)
    first, second = np.minimum(lo, hi), np.maximum(lo, hi)
    base = (np.arange(nb) * block)[None]
    idx = np.stack([base + first, base + second], axis=-1).reshape(c, -1)
    idx = np.minimum(idx, n - 1)
    return idx, np.take_along_axis(audio, idx, axis=1)


def send_audio(rec, audio: np.ndarray, t0: float, *, sample_rate: int = schema.AUDIO_SAMPLE_RATE,
               clock_scale: float = 1.0, decimation: int = 12) -> int:
    """Send ``(8, n)`` audio whose first sample is at dataset time ``t0`` to ``audio/<mic>``; returns the
    number of points sent per microphone."""
    rr = _rr()
    idx, values = decimate_audio(audio, decimation)
    for ch, mic in enumerate(schema.MICROPHONES):
        times = t0 + idx[ch] / (sample_rate * clock_scale)
        rec.send_columns(audio_path(mic), indexes=[rr.TimeColumn(TIME_TIMELINE, duration=times)],
                         columns=rr.Scalars.columns(scalars=values[ch].astype(np.float64)))
    return int(idx.shape[1])


# ── spectrograms ───────────────────────────────────────────────────────────────────────────────────


def log_mel(audio: np.ndarray, sample_rate: int = schema.AUDIO_SAMPLE_RATE) -> tuple[np.ndarray, float]:
    """Estimator log-mel (absolute dB) of ``(8, n)`` audio: ``(8, frames, n_mels)`` and the hop [s]."""
    import torch

    from vibeact.audio.features import FeatureConfig, LogMel

    cfg = FeatureConfig(sample_rate=sample_rate)
    with torch.no_grad():
        mel = LogMel(cfg)(torch.as_tensor(np.ascontiguousarray(audio), dtype=torch.float32)).numpy()
    return mel, cfg.hop_length / sample_rate


def spectrogram_images(mel: np.ndarray, hop_s: float, times: np.ndarray, window_s: float,
                       db_range: tuple[float, float]) -> np.ndarray:
    """Images ``(len(times), 8, n_mels, columns)`` uint8 of the mel frames whose centres lie in the last
    ``window_s`` before each time (mel frame ``k`` is centred at ``k * hop_s``); high mels in row 0, the newest
    frame in the last column; frames before the audio's start are 0. ``db_range`` maps to 0..255."""
    c, n_frames, n_mels = mel.shape
    cols = max(1, int(round(window_s / hop_s)))
    lo, hi = db_range
    q = np.clip((mel - lo) / max(hi - lo, 1e-6) * 255.0, 0, 255).astype(np.uint8)  # (8, T, M)
    q = np.concatenate([np.zeros((c, cols, n_mels), dtype=np.uint8), q], axis=1)  # left padding
    end = np.clip(np.floor(np.asarray(times) / hop_s + 1e-9).astype(np.int64), -1, n_frames - 1) + 1 + cols
    idx = end[:, None] - cols + np.arange(cols)[None]  # (N, cols) into the padded axis
    img = q[:, idx]  # (8, N, cols, M)
    return np.ascontiguousarray(img.transpose(1, 0, 3, 2)[:, :, ::-1])  # (N, 8, M, cols), high mels on top


def db_range_of(mel: np.ndarray) -> tuple[float, float]:
    lo, hi = np.percentile(mel, [1.0, 99.9]) if mel.size else (-100.0, 0.0)
    return float(lo), float(max(hi, lo + 1.0))


def send_spectrograms(rec, images: np.ndarray, indexes: list, db_range: tuple[float, float]) -> None:
    """Send ``(N, 8, H, W)`` uint8 images to ``spectrogram/<mic>`` (format and colormap static)."""
    rr = _rr()
    n, _, h, w = images.shape
    fmt = rr.components.ImageFormat(width=w, height=h, color_model="L", channel_datatype="U8")
    for ch, mic in enumerate(schema.MICROPHONES):
        rec.log(spectrogram_path(mic), rr.DepthImage.from_fields(
            format=fmt, colormap=rr.components.Colormap.Inferno, depth_range=(0.0, 255.0)), static=True)
        rec.log(spectrogram_path(mic), rr.AnyValues(db_low=db_range[0], db_high=db_range[1]), static=True)
        rec.send_columns(spectrogram_path(mic), indexes=indexes,
                         columns=rr.DepthImage.columns(buffer=images[:, ch].reshape(n, -1)))


def spectrogram_ticks(height: int, width: int, f_min: float, f_max: float) -> tuple[np.ndarray, list[str]]:
    """Image positions (pixels, y down) and texts of the scale marks drawn on a spectrogram: the top and bottom
    band edges near the left edge, "now" near the right edge (the newest frame). The viewer centres a label
    on its point and draws it just below, so the points sit a little inside the image."""
    pos = [[0.14 * width, 0.0], [0.16 * width, 0.8 * height], [0.9 * width, 0.8 * height]]
    return np.array(pos), [f"{f_max / 1000:g} kHz", f"{f_min / 1000:g} kHz", "now"]


def log_spectrogram_scale(rec, height: int, width: int, f_min: float, f_max: float) -> None:
    """Static frequency and time marks in every spectrogram view (``spectrogram/<mic>/scale``)."""
    rr = _rr()
    pos, texts = spectrogram_ticks(height, width, f_min, f_max)
    for mic in schema.MICROPHONES:
        rec.log(f"{spectrogram_path(mic)}/scale", rr.Points2D(pos, labels=texts, radii=0.5, colors=[(255, 255, 255)],
                                                             show_labels=True), static=True)


# ── per-finger scalars ───────────────────────────────────────────────────────────────────────────────


def log_series_styles(rec, styles: Mapping[str, Mapping]) -> None:
    """Static ``SeriesLines`` of scalar entities: ``{path: SeriesLines fields}``."""
    rr = _rr()
    for path, fields in styles.items():
        rec.log(path, rr.SeriesLines(**fields), static=True)


def log_fixed_styles(rec) -> None:
    """Names and colours of the joint and audio series (the same in episodes and live runs)."""
    log_series_styles(rec, {joint_path(s, part): {"names": layout.joint_names(part),
                                                  "colors": layout.joint_colors(part)}
                            for s in JOINT_SIGNALS for part in JOINT_PARTS})
    log_series_styles(rec, {audio_path(f"{f}-{k + 1}"): {"names": [f"{f}-{k + 1}"], "colors": [c], "widths": [1.0]}
                            for f in schema.FINGERS for k, c in enumerate(layout.mic_colors(f))})


def send_finger_scalars(rec, root: str, quantity: str, values: np.ndarray, indexes: list) -> None:
    """``values`` (frames, 4) → ``<root>/<quantity>/<finger>``."""
    rr = _rr()
    values = np.asarray(values, dtype=np.float64).reshape(len(values), schema.NUM_FINGERS)
    for f, finger in enumerate(schema.FINGERS):
        rec.send_columns(f"{root}/{quantity}/{finger}", indexes=indexes,
                         columns=rr.Scalars.columns(scalars=values[:, f]))


def send_vector(rec, path: str, values: np.ndarray, indexes: list) -> None:
    """``values`` (frames, d) → one entity with ``d`` series."""
    rr = _rr()
    values = np.asarray(values, dtype=np.float64)
    rec.send_columns(path, indexes=indexes, columns=rr.Scalars.columns(scalars=values).partition(
        np.full(len(values), values.shape[1])))


def send_joints(rec, signal: str, values: np.ndarray, indexes: list) -> None:
    """``values`` (frames, 23) in ``schema.JOINTS`` order → ``joints/<signal>/arm`` and ``.../hand``."""
    values = np.asarray(values, dtype=np.float64)
    for part, cols in JOINT_PARTS.items():
        send_vector(rec, joint_path(signal, part), values[:, cols], indexes)


# ── the clone scene ──────────────────────────────────────────────────────────────────────────────────


def _geom_color(model: mujoco.MjModel, g: int) -> list[int]:
    rgba = np.array(model.geom_rgba[g], dtype=np.float64)
    mat = int(model.geom_matid[g])
    if mat >= 0 and np.allclose(rgba, [0.5, 0.5, 0.5, 1.0]):
        rgba = np.array(model.mat_rgba[mat], dtype=np.float64)
    return [int(round(255 * x)) for x in np.clip(rgba, 0, 1)]


def geom_archetype(model: mujoco.MjModel, g: int, color: Sequence[int] | None = None):
    """A rerun archetype of geom ``g`` in its own frame (None for a type it cannot show)."""
    rr = _rr()
    t, size = int(model.geom_type[g]), np.asarray(model.geom_size[g], dtype=np.float64)
    color = [list(color or _geom_color(model, g))]
    solid = rr.components.FillMode.Solid
    G = mujoco.mjtGeom
    if t == G.mjGEOM_BOX:
        return rr.Boxes3D(half_sizes=[size], colors=color, fill_mode=solid)
    if t == G.mjGEOM_PLANE:
        hx, hy = (size[0] or 1.5), (size[1] or 1.5)
        return rr.Boxes3D(half_sizes=[[hx, hy, 1e-3]], centers=[[0, 0, -1e-3]], colors=color, fill_mode=solid)
    if t == G.mjGEOM_SPHERE:
        return rr.Ellipsoids3D(half_sizes=[[size[0]] * 3], colors=color, fill_mode=solid)
    if t == G.mjGEOM_ELLIPSOID:
        return rr.Ellipsoids3D(half_sizes=[size], colors=color, fill_mode=solid)
    if t == G.mjGEOM_CAPSULE:  # rerun: from the translation along +z; MuJoCo: centred, half-length size[1]
        return rr.Capsules3D(lengths=[2 * size[1]], radii=[size[0]], translations=[[0, 0, -size[1]]], colors=color)
    if t == G.mjGEOM_CYLINDER:
        return rr.Cylinders3D(lengths=[2 * size[1]], radii=[size[0]], centers=[[0, 0, 0]], colors=color,
                              fill_mode=solid)
    if t == G.mjGEOM_MESH:
        m = int(model.geom_dataid[g])
        va, vn = int(model.mesh_vertadr[m]), int(model.mesh_vertnum[m])
        fa, fn = int(model.mesh_faceadr[m]), int(model.mesh_facenum[m])
        return rr.Mesh3D(vertex_positions=model.mesh_vert[va:va + vn], triangle_indices=model.mesh_face[fa:fa + fn],
                         albedo_factor=color[0])
    return None


def _xyzw(q_wxyz: np.ndarray) -> np.ndarray:
    q = np.asarray(q_wxyz, dtype=np.float64)
    return np.concatenate([q[..., 1:], q[..., :1]], axis=-1)


def _name(model: mujoco.MjModel, obj: mujoco.mjtObj, i: int, prefix: str) -> str:
    return (mujoco.mj_id2name(model, obj, i) or f"{prefix}{i}").replace("/", ".")


def scene_bodies(model: mujoco.MjModel) -> list[int]:
    """Bodies shown in the 3D view: every non-world body that has a visible geom."""
    return sorted({int(model.geom_bodyid[g]) for g in range(model.ngeom)
                   if model.geom_bodyid[g] != 0 and model.geom_rgba[g, 3] > 0})


def log_scene_geometry(rec, model: mujoco.MjModel, highlight: Mapping[int, Sequence[int]] | None = None) -> list[int]:
    """Log the model's geoms statically: world geoms under ``scene/world``, others under their body's entity
    (each with its local pose). ``highlight`` maps geom ids to colours. Returns the bodies logged."""
    rr = _rr()
    highlight = highlight or {}
    for g in range(model.ngeom):
        if model.geom_rgba[g, 3] <= 0:
            continue
        arch = geom_archetype(model, g, highlight.get(g))
        if arch is None:
            continue
        b = int(model.geom_bodyid[g])
        gname = _name(model, mujoco.mjtObj.mjOBJ_GEOM, g, "geom")
        path = f"{SCENE}/world/{gname}" if b == 0 else f"{body_path(model.body(b).name)}/{gname}"
        pos, quat = model.geom_pos[g], model.geom_quat[g]  # in the body frame (world geoms: the world frame)
        rec.log(path, rr.Transform3D(translation=pos, quaternion=_xyzw(quat)), static=True)
        rec.log(path, arch, static=True)
    return scene_bodies(model)


def send_body_poses(rec, model: mujoco.MjModel, bodies: Sequence[int], xpos: np.ndarray, xquat: np.ndarray,
                    indexes: list | None) -> None:
    """Body world poses ``xpos`` (frames, nbody, 3) and ``xquat`` (frames, nbody, 4 wxyz) as Transform3D columns;
    a body that does not move in the episode is logged once, statically. ``indexes`` None: log one frame."""
    rr = _rr()
    for b in bodies:
        path = body_path(model.body(b).name)
        p, q = xpos[:, b], _xyzw(xquat[:, b])
        if indexes is None:
            rec.log(path, rr.Transform3D(translation=p[-1], quaternion=q[-1]))
        elif np.ptp(p, axis=0).max(initial=0.0) < 1e-9 and np.ptp(q, axis=0).max(initial=0.0) < 1e-9:
            rec.log(path, rr.Transform3D(translation=p[0], quaternion=q[0]), static=True)
        else:
            rec.send_columns(path, indexes=indexes, columns=rr.Transform3D.columns(translation=p, quaternion=q))


@dataclass
class FingertipContacts:
    """Contact points and slip velocities of one frame, per finger."""

    points: list[list[np.ndarray]] = field(default_factory=lambda: [[] for _ in schema.FINGERS])
    slip: list[list[np.ndarray]] = field(default_factory=lambda: [[] for _ in schema.FINGERS])


class ContactReader:
    """Fingertip contacts of an ``mj_forward`` state with their world position and slip velocity: the
    labels' contact records (:class:`vibeact.clone.contacts.FingertipContactReader`; the slip velocity is the
    fingertip's tangential velocity relative to the other geom, whose norm is the label's slip speed)."""

    def __init__(self, model: mujoco.MjModel, fingertip_geoms: Mapping[str, Sequence[int]],
                 hand_geoms: Sequence[int]) -> None:
        from vibeact.clone.contacts import FingertipContactReader

        self._reader = FingertipContactReader(model, fingertip_geoms, hand_geoms)

    @classmethod
    def of_scene(cls, scene) -> ContactReader:
        return cls(scene.model, scene.fingertip_geoms, scene.hand_geoms)

    def read(self, data: mujoco.MjData, surface: bool = False) -> FingertipContacts:
        """``surface``: slip taken at the touched surface (``ReplayParams.slip_point == "surface"``)."""
        out = FingertipContacts()
        rec = self._reader.read(data, surface=surface)
        for f, point, v in zip(rec.finger.tolist(), rec.point, rec.tangential_velocity, strict=True):
            out.points[f].append(point)
            out.slip[f].append(v)
        return out


def send_contacts(rec, frames: Sequence[FingertipContacts], indexes: list | None, arrow_scale_s: float) -> None:
    """Contact points and slip arrows (vector = slip velocity x ``arrow_scale_s``) of each frame, per finger;
    frames without a contact log empty batches (nothing drawn). ``indexes`` None: log the last frame.
    Points and arrows are drawn in ``layout.CONTACT_COLOR``, which no geom uses."""
    rr = _rr()
    color = [layout.CONTACT_COLOR]
    points_style = {"radii": layout.CONTACT_RADIUS_M, "colors": color}
    arrows_style = {"radii": layout.SLIP_ARROW_RADIUS_M, "colors": color}
    for f, finger in enumerate(schema.FINGERS):
        pts = [np.asarray(fr.points[f]).reshape(-1, 3) for fr in frames]
        vel = [np.asarray(fr.slip[f]).reshape(-1, 3) for fr in frames]
        if indexes is None:
            rec.log(contact_path(finger), rr.Points3D(pts[-1], **points_style))
            rec.log(slip_path(finger), rr.Arrows3D(vectors=vel[-1] * arrow_scale_s, origins=pts[-1], **arrows_style))
            continue
        lengths = np.array([len(p) for p in pts], dtype=np.int64)
        allp = np.concatenate(pts) if lengths.sum() else np.zeros((0, 3))
        allv = np.concatenate(vel) if lengths.sum() else np.zeros((0, 3))
        rec.log(contact_path(finger), rr.Points3D.from_fields(**points_style), static=True)
        rec.log(slip_path(finger), rr.Arrows3D.from_fields(**arrows_style), static=True)
        rec.send_columns(contact_path(finger), indexes=indexes,
                         columns=rr.Points3D.columns(positions=allp).partition(lengths))
        rec.send_columns(slip_path(finger), indexes=indexes,
                         columns=rr.Arrows3D.columns(vectors=allv * arrow_scale_s, origins=allp).partition(lengths))


# ── the episode ──────────────────────────────────────────────────────────────────────────────────────


@dataclass
class EpisodeLogReport:
    """What :func:`log_episode` logged."""

    episode: int
    frames: int
    audio_samples: int  # samples of the episode's audio
    audio_points: int  # points sent per microphone (after decimation)
    spectrogram_images: int  # per microphone
    bodies: int
    contact_frames: int  # frames with at least one fingertip contact
    predictions: bool
    seconds: dict[str, float] = field(default_factory=dict)

    def table(self) -> str:
        rows = [f"episode {self.episode}: {self.frames} frames, {self.audio_samples} audio samples "
                f"({self.audio_points} points per microphone), {self.spectrogram_images} spectrogram images per "
                f"microphone, {self.bodies} bodies, {self.contact_frames} frames with fingertip contact"
                + (", estimator predictions" if self.predictions else "")]
        rows.append("  ".join(f"{k} {v:.2f} s" for k, v in self.seconds.items()))
        return "\n".join(rows)


def _replay_params(ds):
    from vibeact.clone.replay import ReplayParams

    for h in reversed(ds.meta.history):
        if h.get("op") == "label":
            replay = (h.get("params") or {}).get("replay")
            if isinstance(replay, Mapping):
                known = ReplayParams.__dataclass_fields__
                return ReplayParams(**{k: v for k, v in replay.items() if k in known})
    return ReplayParams()


def _object_assets(ds) -> dict[str, Path]:
    for h in reversed(ds.meta.history):
        if h.get("op") == "label":
            assets = (h.get("params") or {}).get("object_assets") or {}
            return {k: Path(v["path"]) for k, v in assets.items() if Path(v.get("path", "")).is_file()}
    return {}


def replay_kinematics(ds, episode: int, cols: Mapping[str, np.ndarray], rig=None, object_assets=None):
    """Replay an episode's recorded states in the clone as labelling does: body poses (frames, nbody, 3/4)
    and the fingertip contacts of every frame; returns ``(scene, xpos, xquat, contacts)``."""
    from vibeact.clone.label import scene_for
    from vibeact.clone.replay import replay_scene, replay_states
    from vibeact.clone.scene import RigConfig

    params = _replay_params(ds)
    assets = _object_assets(ds) if object_assets is None else object_assets
    scene = replay_scene(scene_for(ds, rig or RigConfig(), assets), params)
    state = np.asarray(cols[schema.STATE_KEY], dtype=np.float64)
    poses = {o: np.asarray(cols[schema.object_pose_key(o)], dtype=np.float64) for o in ds.objects}
    qpos, qvel = replay_states(scene, state, np.asarray(cols[schema.VELOCITY_KEY], dtype=np.float64), poses, ds.fps,
                               params)
    model, data = scene.model, mujoco.MjData(scene.model)
    reader = ContactReader.of_scene(scene)
    n = len(state)
    xpos, xquat = np.zeros((n, model.nbody, 3)), np.zeros((n, model.nbody, 4))
    contacts = []
    for t in range(n):
        data.qpos[:], data.qvel[:] = qpos[t], qvel[t]
        mujoco.mj_forward(model, data)
        xpos[t], xquat[t] = data.xpos, data.xquat
        contacts.append(reader.read(data, surface=params.slip_point == "surface"))
    return scene, xpos, xquat, contacts


def predict_episode(model, ds, episode: int, timestamps: np.ndarray, *, batch_size: int = 128,
                    device: str = "cpu") -> dict[str, np.ndarray]:
    """Estimator outputs on the window of every timestamp: ``onset_prob``, ``slip_prob`` (frames, 4) and
    ``tactile`` (frames, 12)."""
    import torch

    model.check_compatible(ds)
    model.to(device)
    outs: dict[str, list] = {"onset_prob": [], "slip_prob": [], "tactile": []}
    window_s = model.feature_config.window_samples / model.feature_config.sample_rate
    for a in range(0, len(timestamps), batch_size):
        ts = np.asarray(timestamps[a:a + batch_size], dtype=np.float64)
        audio, pad = ds.audio.windows(np.full(len(ts), episode), ts, window_s)
        p = model.predict(torch.from_numpy(audio).to(device), torch.from_numpy(pad).to(device))
        for k in outs:
            outs[k].append(p[k].float().cpu().numpy())
    return {k: np.concatenate(v) if v else np.zeros((0, 12 if k == "tactile" else 4)) for k, v in outs.items()}


def log_episode(
    rec,
    ds,
    episode: int,
    *,
    estimator=None,
    audio_decimation: int = 12,
    spectrogram_stride: int = 10,
    spectrogram_window_s: float = 1.0,
    arrow_scale_s: float = layout.ARROW_SCALE_S,
    scene: bool = True,
    prediction_stride: int = 1,
    device: str = "cpu",
    send_blueprint: bool = True,
) -> EpisodeLogReport:
    """Log one episode of a :class:`~vibeact.data.dataset.VibeactDataset` to the recording stream ``rec``.

    Parameters
    ----------
    estimator
        A :class:`~vibeact.estimator.model.TactileEstimator` (or a checkpoint folder / Hub id): its
        predictions on every frame's window are logged under ``predictions/``.
    audio_decimation
        See the module docstring (1: every sample).
    spectrogram_stride, spectrogram_window_s
        One spectrogram image per microphone every ``stride`` frames, covering the last ``window_s`` seconds.
    arrow_scale_s
        Slip arrows are the slip velocity times this (4 s: 2.5 mm/s → 1 cm, 25 mm/s → 10 cm).
    prediction_stride
        Predict every k-th frame only (the estimator costs tens of ms per window on a CPU).
    scene
        Replay the episode in the clone and log the 3D scene.
    """
    if not 0 <= episode < ds.num_episodes:
        raise IndexError(f"{ds.root}: episode {episode} out of range: the dataset has {ds.num_episodes} episodes")
    seconds: dict[str, float] = {}
    t0 = time.perf_counter()
    checkpoint_name = None
    if isinstance(estimator, str | Path):
        from vibeact.estimator.model import TactileEstimator

        checkpoint_name = str(estimator)
        estimator = TactileEstimator.from_pretrained(str(estimator))
    cols = ds.episode_columns(episode)
    idx = ds.columns([schema.TIMESTAMP_KEY, schema.FRAME_INDEX_KEY], [episode])
    ts = np.asarray(idx[schema.TIMESTAMP_KEY], dtype=np.float64).reshape(-1)
    fi = np.asarray(idx[schema.FRAME_INDEX_KEY], dtype=np.int64).reshape(-1)
    indexes = frame_indexes(fi, ts)
    n = len(ts)
    log_fixed_styles(rec)

    # joints
    for s, key in zip(JOINT_SIGNALS, (schema.STATE_KEY, schema.VELOCITY_KEY, schema.ACTION_KEY), strict=True):
        send_joints(rec, s, cols[key], indexes)
    seconds["read+joints"] = time.perf_counter() - t0

    # audio and spectrograms
    t1 = time.perf_counter()
    audio_ep = ds.audio.episodes[episode]
    audio = ds.audio.episode_audio(episode)
    sr = ds.audio.sample_rate
    points = send_audio(rec, audio, 0.0, sample_rate=sr, clock_scale=audio_ep.clock_scale,
                        decimation=audio_decimation)
    seconds["audio"] = time.perf_counter() - t1
    t1 = time.perf_counter()
    mel, hop_s = log_mel(audio, sr)
    rows = np.arange(0, n, max(1, spectrogram_stride))
    db = db_range_of(mel)
    images = spectrogram_images(mel, hop_s, ts[rows] * audio_ep.clock_scale, spectrogram_window_s, db)
    send_spectrograms(rec, images, frame_indexes(fi[rows], ts[rows]), db)
    mel_cfg = mel_parameters(sr)
    log_spectrogram_scale(rec, images.shape[2], images.shape[3], mel_cfg["f_min"], mel_cfg["f_max"])
    seconds["spectrograms"] = time.perf_counter() - t1

    # labels
    y_max: dict[str, float] = {}
    if ds.has_labels:
        tac = cols[schema.LABEL_TACTILE_KEY]
        values = {"contact": cols[schema.LABEL_CONTACT_KEY], "onset": cols[schema.LABEL_ONSET_KEY],
                  "slip": cols[schema.LABEL_SLIP_KEY], "slip_magnitude": tac[:, 1::3],
                  "normal_force": cols[schema.LABEL_NORMAL_FORCE_KEY]}
        log_series_styles(rec, layout.series_styles(LABELS, LABEL_QUANTITIES))
        for q in LABEL_QUANTITIES:
            send_finger_scalars(rec, LABELS, q, values[q], indexes)
        y_max = {q: float(np.max(values[q], initial=0.0)) for q in ("slip_magnitude", "normal_force")}

    # predictions
    if estimator is not None:
        t1 = time.perf_counter()
        sel = np.arange(0, n, max(1, prediction_stride))
        pred = predict_episode(estimator, ds, episode, ts[sel], device=device)
        seconds["predictions"] = time.perf_counter() - t1
        log_predictions(rec, pred["tactile"], frame_indexes(fi[sel], ts[sel]), pred["onset_prob"], pred["slip_prob"])
        y_max["slip_magnitude"] = max(y_max.get("slip_magnitude", 0.0),
                                      float(np.max(pred["tactile"][:, 1::3], initial=0.0)))

    # the clone scene
    bodies, contact_frames, camera = 0, 0, None
    if scene:
        t1 = time.perf_counter()
        sc, xpos, xquat, contacts = replay_kinematics(ds, episode, cols)
        tips = {int(g): FINGER_COLORS[f] + (255,) for f in schema.FINGERS for g in sc.fingertip_geoms[f]}
        body_ids = log_scene_geometry(rec, sc.model, tips)
        send_body_poses(rec, sc.model, body_ids, xpos, xquat, indexes)
        send_contacts(rec, contacts, indexes, arrow_scale_s)
        bodies = len(body_ids)
        contact_frames = sum(1 for c in contacts if any(len(p) for p in c.points))
        camera = episode_camera(sc.model, xpos, contacts)
        seconds["scene"] = time.perf_counter() - t1

    duration = float(ts[-1] - ts[0]) if n else 0.0
    facts = [("dataset", f"`{ds.repo_id}` (content version {ds.meta.content_version}, {ds.num_episodes} episodes)"),
             ("episode", f"{episode}: {n} frames at {ds.fps} Hz, {duration:.2f} s"),
             ("task", ds.episode_tasks()[episode]),
             ("objects", ", ".join(ds.objects) or "—"),
             ("labels", "clone replay labels" if ds.has_labels else "none (an unlabelled dataset)"),
             ("estimator", _short(checkpoint_name) if checkpoint_name else
              ("given in memory" if estimator is not None else "none"))]
    log_info(rec, layout.info_markdown(title=f"{ds.repo_id} · episode {episode}", facts=facts, sample_rate=sr,
                                       audio_window_s=spectrogram_window_s, audio_decimation=audio_decimation,
                                       mel=mel_cfg, db_range=db, arrow_scale_s=arrow_scale_s))
    if send_blueprint:
        rec.send_blueprint(episode_blueprint(ds.has_labels, estimator is not None, scene, camera, y_max,
                                             spectrogram_window_s))
    seconds["total"] = time.perf_counter() - t0
    return EpisodeLogReport(episode=episode, frames=n, audio_samples=int(audio.shape[1]), audio_points=points,
                            spectrogram_images=len(rows), bodies=bodies, contact_frames=contact_frames,
                            predictions=estimator is not None, seconds=seconds)


def _short(path: str, parts: int = 2) -> str:
    """The last ``parts`` components of a path (a long unbroken path would widen the text panel)."""
    p = Path(path)
    return str(Path(*p.parts[-parts:])) if len(p.parts) > parts else path


def episode_blueprint(labels: bool, predictions: bool, scene: bool, camera: layout.Camera | None,
                      y_max: Mapping[str, float], audio_window_s: float = 1.0):
    """The blueprint of a logged episode: the plots' tops twice the largest value (the legend's room)."""
    tops = {q: 2.0 * v for q, v in y_max.items() if v > 0}
    return blueprint(predictions=predictions, audio_window_s=audio_window_s, labels=labels, scene=scene,
                     quantities=LABEL_QUANTITIES if labels else PREDICTION_QUANTITIES, camera=camera, y_max=tops)


def mel_parameters(sample_rate: int) -> dict[str, float]:
    """The estimator's log-mel settings that the spectrogram views show (the scale stated in the text panel)."""
    from vibeact.audio.features import FeatureConfig

    cfg = FeatureConfig(sample_rate=sample_rate)
    return {"n_mels": cfg.n_mels, "f_min": cfg.f_min, "f_max": cfg.f_max or sample_rate / 2, "n_fft": cfg.n_fft,
            "hop": cfg.hop_length}


def episode_camera(model: mujoco.MjModel, xpos: np.ndarray, contacts: Sequence[FingertipContacts]) -> layout.Camera:
    """A camera on the hand (its palm over the episode) and what it touches (every contact point)."""
    palm = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "hand/palm")
    hand = xpos[:, palm] if palm >= 0 else xpos[:, -1]
    touched = [p for c in contacts for per in c.points for p in per]
    pts = np.concatenate([hand, np.asarray(touched).reshape(-1, 3)])
    base = xpos[0, 1] if model.nbody > 1 else np.zeros(3)
    return layout.camera_on(pts, base)


def log_info(rec, markdown: str) -> None:
    """The episode text panel (``episode/info``)."""
    rr = _rr()
    rec.log(INFO, rr.TextDocument(markdown, media_type=rr.MediaType.MARKDOWN), static=True)


def log_predictions(rec, tactile_vec: np.ndarray, indexes: list, onset_prob: np.ndarray | None = None,
                    slip_prob: np.ndarray | None = None, *, root: str = PREDICTIONS, styles: bool = True) -> None:
    """The 12-D tactile vector (frames, 12: finger-major ``[b, m, e]``) → ``<root>/{slip,slip_magnitude,onset}``,
    and the probabilities when given."""
    tactile_vec = np.asarray(tactile_vec, dtype=np.float64).reshape(-1, schema.TACTILE_DIM)
    quantities = list(PREDICTION_QUANTITIES) + (["onset_prob", "slip_prob"] if onset_prob is not None else [])
    if styles:
        log_series_styles(rec, layout.series_styles(root, quantities))
    parts = {"slip": tactile_vec[:, 0::3], "slip_magnitude": tactile_vec[:, 1::3], "onset": tactile_vec[:, 2::3]}
    if onset_prob is not None:
        parts["onset_prob"] = onset_prob
    if slip_prob is not None:
        parts["slip_prob"] = slip_prob
    for q, v in parts.items():
        send_finger_scalars(rec, root, q, v, indexes)


def visualize_episode(
    repo_id: str,
    root: str | Path | None,
    episode: int,
    *,
    checkpoint: str | Path | None = None,
    save: str | Path | None = None,
    serve: bool = False,
    revision: str | None = None,
    grpc_port: int = 9876,
    web_port: int = 9090,
    **kwargs,
) -> tuple[EpisodeLogReport, Path | None]:
    """Open a dataset and log one episode: to an ``.rrd`` file (``save``), to a served gRPC + web viewer
    (``serve``), or to a spawned local viewer (neither). Returns the report and the saved path."""
    from vibeact.data.dataset import open_dataset
    from vibeact.viz.rrd import new_recording

    ds = open_dataset(repo_id, root, revision)
    app = f"vibeact/{repo_id}/episode_{episode}"
    rec = new_recording(app)
    # no default blueprint here: log_episode sends it, since its camera and plot ranges depend on the episode
    if save is not None:
        save = Path(save)
        save.parent.mkdir(parents=True, exist_ok=True)
        rec.save(save)
    elif serve:
        import rerun as rr

        uri = rec.serve_grpc(grpc_port=grpc_port)
        rr.serve_web_viewer(web_port=web_port, open_browser=False, connect_to=uri)
        print(f"serving: open http://localhost:{web_port} or `rerun {uri}`")
    else:
        rec.spawn()
    report = log_episode(rec, ds, episode, estimator=checkpoint, send_blueprint=True, **kwargs)
    rec.flush()
    if save is not None:
        rec.disconnect()
    elif serve:
        try:
            while True:
                time.sleep(1.0)
        except KeyboardInterrupt:
            pass
    return report, save
