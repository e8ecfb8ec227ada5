"""Kinematic replay of a recorded episode in the clone, and per-fingertip contact extraction.

Each frame puts the recorded arm and hand joint positions into ``qpos`` and their velocities (by default
Savitzky-Golay derivatives of the positions over 100 ms; see ReplayParams) into ``qvel``, every
object at its recorded pose (free joint; a mocap track first smoothed in the palm's or the world's frame
where it rests in one, :func:`filter_object_track`) with the velocity of its recorded motion (derivatives
of the pose column; zero for a fixed transform), and runs ``mj_forward``. The fingertip contacts are read
with the one contact rule of :mod:`vibeact.clone.contacts` (in contact: ``dist <= 0``; slip speed: the
relative tangential speed at the contact point; normal force: the normal row of ``efc_force``) and
aggregated per tip as :func:`vibeact.tactile.aggregate_contacts` says: in contact if any is, summed force,
largest slip speed.

A rigid kinematic replay does not prevent penetration: the recorded hand may sink into an object. MuJoCo's
soft contact turns that penetration into a restoring force (its solref/solimp spring-damper), so the
"normal force" of a replay is a penetration proxy that grows with depth, not a measured force. The deepest
penetration per tip is reported too; contact and slip labels do not depend on the force.
"""

from __future__ import annotations

import copy
import dataclasses
from dataclasses import dataclass

import mujoco
import numpy as np

from vibeact import schema
from vibeact.clone.contacts import FingerContacts, FingertipContactReader
from vibeact.clone.scene import Scene


@dataclass(frozen=True)
class ReplayParams:
    """How a recording is replayed.

    ``contacts="fingertips"`` keeps only the contacts the labels read (fingertip–world, fingertip–fingertip):
    object–table, object–object and non-tip hand contacts are filtered out of the replay model, and joint
    frictionloss constraints are disabled (``frictionloss=False``). Contact flags and slip speeds do not
    change (geometry and ``J v`` do not depend on other constraints); the normal-force proxy becomes local
    to each tip's own penetration. ``contacts="all"`` replays the full simulation model.
    """

    mode: str = "kinematic"  # the only mode so far: recorded states, no dynamics
    contacts: str = "fingertips"
    frictionloss: bool = False
    #: joint velocities differentiated from the recorded positions ("positions") or as recorded ("recorded").
    #: Measured with label-quality on the synthetic fixed-object demo set: recorded velocities' noise gave
    #: slip F1 0.39 / MAE 8.3 mm/s, smoothed position derivatives 0.92 / 1.0 mm/s.
    joint_velocity: str = "positions"
    #: Savitzky-Golay window [s] for velocities taken from positions (joints and objects); 0: central differences
    smoothing_s: float = 0.1
    #: Savitzky-Golay window [s] of the object velocities; None: ``smoothing_s``
    object_smoothing_s: float | None = None
    #: mocap pose tracks: "none" (as recorded) or "hand" (filtered in the frame they move least in: the palm's
    #: for a held object, the world's for a resting one; see :func:`filter_object_track`). docs/labels.md.
    object_filter: str = "hand"
    #: Savitzky-Golay window [s] of the "hand" object filter (positions and orientations)
    object_window_s: float = 0.3
    #: a smoothed track is used where it fits the recorded one within this many times the track's noise level
    object_fit_tolerance: float = 2.0
    #: ... and never where it is further than this from it (RMS over the window, m): no mocap is that noisy
    object_fit_max_m: float = 0.002
    #: start each frame's constraint solve from the previous frame's accelerations (``qacc_warmstart``; the
    #: first frame of an episode from zero, so an episode's labels never depend on another's). Contact and slip
    #: labels are unchanged (they do not come from the solver); the normal-force proxy changes within the
    #: solver's tolerance (relative 5e-6 on the labelling benchmark, 4e-4 at most in the tests); docs/labels.md.
    warmstart: bool = True
    #: where a penetrating tip's slip velocity is taken: "contact" (MuJoCo's contact point, midway through the
    #: penetration) or "surface" (the touched object's surface point: a rotating tip pressed straight in
    #: does not read depth/2 x its angular velocity as slip). Measured effect: docs/labels.md.
    slip_point: str = "surface"

    def __post_init__(self) -> None:
        if self.mode != "kinematic":
            raise ValueError(f"replay mode {self.mode!r}: only 'kinematic' is implemented")
        if self.contacts not in ("fingertips", "all"):
            raise ValueError(f"replay contacts {self.contacts!r}: expected 'fingertips' or 'all'")
        if self.joint_velocity not in ("recorded", "positions"):
            raise ValueError(f"replay joint_velocity {self.joint_velocity!r}: expected 'recorded' or 'positions'")
        if self.smoothing_s < 0:
            raise ValueError(f"replay smoothing_s {self.smoothing_s}: expected >= 0")
        if self.object_filter not in ("none", "hand"):
            raise ValueError(f"replay object_filter {self.object_filter!r}: expected 'none' or 'hand'")
        if self.object_smoothing_s is not None and self.object_smoothing_s < 0:
            raise ValueError(f"replay object_smoothing_s {self.object_smoothing_s}: expected >= 0 or None")
        if self.slip_point not in ("contact", "surface"):
            raise ValueError(f"replay slip_point {self.slip_point!r}: expected 'contact' or 'surface'")
        if self.object_window_s < 0:
            raise ValueError(f"replay object_window_s {self.object_window_s}: expected >= 0")


def replay_scene(scene: Scene, params: ReplayParams = ReplayParams()) -> Scene:  # noqa: B008
    """The scene with the replay model ``params`` ask for (a modified copy of the model; the spec is shared)."""
    model = copy.copy(scene.model)
    if not params.frictionloss:
        model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_FRICTIONLOSS
    if params.contacts == "fingertips":
        tips = np.concatenate([np.asarray(scene.fingertip_geoms[f], dtype=np.int64) for f in schema.FINGERS])
        contype = np.zeros(model.ngeom, dtype=np.int32)
        conaffinity = np.ones(model.ngeom, dtype=np.int32)  # the world accepts contacts ...
        conaffinity[np.asarray(scene.hand_geoms, dtype=np.int64)] = 0  # ... but starts none; the hand takes none
        contype[tips], conaffinity[tips] = 3, 2  # tips start contacts with the world (1) and other tips (2)
        model.geom_contype[:] = contype
        model.geom_conaffinity[:] = conaffinity
    return dataclasses.replace(scene, model=model)


@dataclass
class ReplayResult:
    """Per-frame, per-finger raw quantities of an episode (frames, 4)."""

    contact: np.ndarray  # bool
    normal_force: np.ndarray  # N
    slip_speed: np.ndarray  # m/s
    penetration: np.ndarray  # m, deepest penetration (>= 0)
    contacts_per_frame: np.ndarray  # (frames,) number of fingertip contacts

    @classmethod
    def of(cls, per: FingerContacts) -> ReplayResult:
        """The replay's quantities of a per-finger reduction of fingertip contact records."""
        return cls(contact=per.contact, normal_force=per.normal_force, slip_speed=per.slip_speed,
                   penetration=per.depth, contacts_per_frame=per.count)

    def add(self, per: FingerContacts, t: int) -> None:
        """Write a one-state reduction into frame ``t`` (whose rows are zero)."""
        self.contact[t], self.normal_force[t], self.slip_speed[t] = per.contact[0], per.normal_force[0], \
            per.slip_speed[0]
        self.penetration[t], self.contacts_per_frame[t] = per.depth[0], per.count[0]

    def as_columns(self) -> dict[str, np.ndarray]:
        """The raw label columns of the schema."""
        return {
            schema.LABEL_CONTACT_KEY: self.contact.astype(np.float32),
            schema.LABEL_NORMAL_FORCE_KEY: self.normal_force.astype(np.float32),
            schema.LABEL_SLIP_SPEED_KEY: self.slip_speed.astype(np.float32),
        }


def _savgol(x: np.ndarray, fps: float, window_s: float, deriv: int) -> np.ndarray | None:
    """Savitzky-Golay smoothing (deriv 0) or derivative (deriv 1) along frames; None if the track is too short."""
    from scipy.signal import savgol_filter

    n = len(x)
    w = int(round(window_s * fps)) | 1  # odd
    w = min(w, n if n % 2 else n - 1)
    if w < 5:
        return None
    return savgol_filter(x, w, 2, deriv=deriv, delta=1.0 / fps, axis=0, mode="interp")


def joint_velocities(state: np.ndarray, fps: float, window_s: float = 0.0) -> np.ndarray:
    """Joint velocities (frames, 23) differentiated from positions: Savitzky-Golay over ``window_s``, or
    central differences when the window is 0 (or longer than the track)."""
    state = np.asarray(state, dtype=np.float64)
    smooth = _savgol(state, fps, window_s, 1) if window_s > 0 else None
    if smooth is not None:
        return smooth
    return np.gradient(state, 1.0 / fps, axis=0) if len(state) > 1 else np.zeros_like(state)


def object_velocities(poses: np.ndarray, fps: float, window_s: float = 0.0) -> np.ndarray:
    """Free-joint velocities (frames, 6) of a pose track (frames, 7: xyz, wxyz).

    MuJoCo's free-joint convention: linear velocity of the body origin in the world frame, angular velocity
    in the body frame. Central differences inside the track, one-sided at its ends; with ``window_s`` > 0 the
    linear velocity is a Savitzky-Golay derivative and the angular velocity is smoothed over that window
    (mocap noise differentiated at 100 Hz is otherwise tens of mm/s).
    """
    poses = np.asarray(poses, dtype=np.float64)
    n = len(poses)
    out = np.zeros((n, 6))
    if n < 2:
        return out
    nxt = np.minimum(np.arange(n) + 1, n - 1)
    prv = np.maximum(np.arange(n) - 1, 0)
    dt = (nxt - prv) / fps
    out[:, :3] = (poses[nxt, :3] - poses[prv, :3]) / dt[:, None]
    qa = poses[nxt, 3:] / np.linalg.norm(poses[nxt, 3:], axis=1, keepdims=True)
    qb = poses[prv, 3:] / np.linalg.norm(poses[prv, 3:], axis=1, keepdims=True)
    # rotation from qb to qa in qb's frame: r = conj(qb) * qa; its rotation vector over dt (= mju_subQuat)
    w0, v0 = qb[:, :1], -qb[:, 1:]
    w1, v1 = qa[:, :1], qa[:, 1:]
    rw = w0 * w1 - np.sum(v0 * v1, axis=1, keepdims=True)
    rv = w0 * v1 + w1 * v0 + np.cross(v0, v1)
    rv = np.where(rw < 0, -rv, rv)  # shorter arc
    sin = np.linalg.norm(rv, axis=1, keepdims=True)
    angle = 2.0 * np.arctan2(sin, np.abs(rw))
    scale = np.where(sin > 1e-12, angle / np.where(sin > 1e-12, sin, 1.0), 2.0)
    out[:, 3:] = rv * scale / dt[:, None]
    if window_s > 0:
        lin, ang = _savgol(poses[:, :3], fps, window_s, 1), _savgol(out[:, 3:], fps, window_s, 0)
        if lin is not None:
            out[:, :3], out[:, 3:] = lin, ang
    return out


# ── object pose tracks: filtering in the palm's or the world's frame ───────────────────────────────


def _qmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack([aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw], axis=-1)


def _qconj(q: np.ndarray) -> np.ndarray:
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def _qrot(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vectors (..., 3) by unit quaternions (..., 4)."""
    w, u = q[..., :1], q[..., 1:]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def relative_poses(ref: np.ndarray, poses: np.ndarray) -> np.ndarray:
    """Poses (frames, 7) expressed in the frames of ``ref`` (frames, 7): ``ref^-1 * pose``."""
    qc = _qconj(ref[:, 3:])
    return np.concatenate([_qrot(qc, poses[:, :3] - ref[:, :3]), _qmul(qc, poses[:, 3:])], axis=1)


def compose_poses(ref: np.ndarray, rel: np.ndarray) -> np.ndarray:
    """World poses (frames, 7) of poses ``rel`` given in the frames of ``ref``: ``ref * rel``."""
    return np.concatenate([ref[:, :3] + _qrot(ref[:, 3:], rel[:, :3]), _qmul(ref[:, 3:], rel[:, 3:])], axis=1)


def _continuous(q: np.ndarray) -> np.ndarray:
    """Unit quaternions with signs flipped so neighbours are in the same hemisphere (smoothable)."""
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    flip = np.r_[False, np.sum(q[1:] * q[:-1], axis=1) < 0]
    return q * np.where(np.logical_xor.accumulate(flip), -1.0, 1.0)[:, None]


def smooth_poses(poses: np.ndarray, fps: float, window_s: float) -> np.ndarray:
    """Savitzky-Golay (quadratic) smoothing of a pose track's positions and quaternion components."""
    pos, quat = poses[:, :3], _continuous(poses[:, 3:])
    sp, sq = _savgol(pos, fps, window_s, 0), _savgol(quat, fps, window_s, 0)
    if sp is None:
        return np.concatenate([pos, quat], axis=1)
    return np.concatenate([sp, sq / np.linalg.norm(sq, axis=1, keepdims=True)], axis=1)


#: Lever arm [m] that turns an object's rotation error into a distance when comparing fits of its track.
MOTION_LEVER_M = 0.05


def _pose_error(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Per-frame distance between two pose tracks: position error plus rotation angle times the lever."""
    dot = np.abs(np.sum(a[:, 3:] * b[:, 3:], axis=1))
    return np.linalg.norm(a[:, :3] - b[:, :3], axis=1) + MOTION_LEVER_M * 2.0 * np.arccos(np.clip(dot, 0.0, 1.0))


def _moving_rms(x: np.ndarray, w: int) -> np.ndarray:
    pad = np.pad(x * x, w // 2, mode="edge")
    return np.sqrt(np.convolve(pad, np.ones(w) / w, mode="valid"))


def filter_object_track(poses: np.ndarray, palm: np.ndarray, fps: float, window_s: float,
                        tolerance: float = 2.0, max_fit_m: float = 0.002) -> np.ndarray:
    """A mocap pose track (frames, 7) smoothed in the frame it rests in, where it rests in one.

    A held object hardly moves relative to the palm (whose pose the joint encoders give almost exactly) and a
    resting one hardly moves in the world: a long smoothing window in that frame removes the mocap noise that
    contact and slip labels would otherwise read as touches and sliding, without lagging the hand's motion.
    Both smoothed tracks are made, and each frame takes the one that fits the recorded track better, over
    the window around it, provided that fit is within ``tolerance`` times the track's noise level (the
    median over the episode of the better fit) and within ``max_fit_m``; frames that neither fits (a slip
    in the hand, a drop, a push) keep the recorded pose. The choice is softened over 5 frames so switching
    does not jump (never into frames the track does not fit).
    """
    poses = np.asarray(poses, dtype=np.float64)
    palm = np.asarray(palm, dtype=np.float64)
    if len(poses) < 5 or window_s <= 0:
        return poses
    raw = np.concatenate([poses[:, :3], _continuous(poses[:, 3:])], axis=1)
    world = smooth_poses(raw, fps, window_s)
    in_hand = compose_poses(palm, smooth_poses(relative_poses(palm, raw), fps, window_s))
    w = int(round(window_s * fps)) | 1
    fit = np.stack([_moving_rms(_pose_error(raw, est), w) for est in (world, in_hand)], axis=1)
    noise = float(np.median(fit.min(axis=1)))
    good = fit <= min(tolerance * max(noise, 1e-9), max_fit_m)  # (frames, 2): where each smoothed track may be used
    best = np.where(good.any(axis=1), fit.argmin(axis=1), 2)
    choice = np.zeros((len(raw), 3))
    choice[np.arange(len(raw)), best] = 1.0
    k = np.ones(5) / 5
    choice = np.stack([np.convolve(np.pad(c, 2, mode="edge"), k, mode="valid") for c in choice.T], axis=1)
    choice[:, :2] *= good  # softening never brings a track into frames it does not fit
    choice[:, 2] = 1.0 - choice[:, :2].sum(axis=1)
    tracks = np.stack([world, in_hand, raw])  # (3, frames, 7)
    q = tracks[:, :, 3:] * np.where(np.sum(tracks[:, :, 3:] * raw[None, :, 3:], axis=2, keepdims=True) < 0,
                                   -1.0, 1.0)
    pos = np.einsum("fk,kfi->fi", choice, tracks[:, :, :3])
    quat = np.einsum("fk,kfi->fi", choice, q)
    return np.concatenate([pos, quat / np.linalg.norm(quat, axis=1, keepdims=True)], axis=1)


def scene_fixed(track: np.ndarray) -> bool:
    """Whether a pose track is one fixed transform (a calibrated object, not a mocap track)."""
    return bool(len(track) == 0 or (track == track[:1]).all())


def _axis_angle(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    half = 0.5 * angle[:, None]
    return np.concatenate([np.cos(half), np.sin(half) * axis], axis=1)


def palm_poses(scene: Scene, state: np.ndarray) -> np.ndarray:
    """World poses (frames, 7) of the hand's root body for recorded joint positions (frames, 23).

    MuJoCo's forward kinematics of the chain from the world to that body, for all frames at once (the
    chain's joints are hinges and slides; anything else falls back to ``mj_kinematics`` frame by frame)."""
    model = scene.model
    state = np.asarray(state, dtype=np.float64)
    body = int(model.body(scene.rig.hand_prefix + scene.rig.hand_root_body).id)
    qpos = np.repeat(model.qpos0[None], len(state), axis=0)
    qpos[:, scene.qpos_adr] = state
    chain = []
    b = body
    while b > 0:
        chain.append(b)
        b = int(model.body_parentid[b])
    joints = [j for j in range(model.njnt) if model.jnt_bodyid[j] in chain]
    hinge, slide = int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)
    simple = all(int(model.jnt_type[j]) in (hinge, slide) for j in joints)
    if not simple or any(model.body_mocapid[b] >= 0 for b in chain):
        return _palm_poses_stepwise(scene, qpos, body)
    n = len(state)
    pos, quat = np.zeros((n, 3)), np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
    for b in reversed(chain):  # as mj_kinematics: body offset in the parent frame, then its joints in order
        pos = pos + _qrot(quat, np.broadcast_to(model.body_pos[b], (n, 3)))
        quat = _qmul(quat, np.broadcast_to(model.body_quat[b], (n, 4)))
        for j in (j for j in joints if model.jnt_bodyid[j] == b):
            adr = int(model.jnt_qposadr[j])
            value = qpos[:, adr] - model.qpos0[adr]
            if int(model.jnt_type[j]) == slide:
                pos = pos + _qrot(quat, np.broadcast_to(model.jnt_axis[j], (n, 3))) * value[:, None]
                continue
            anchor = pos + _qrot(quat, np.broadcast_to(model.jnt_pos[j], (n, 3)))
            quat = _qmul(quat, _axis_angle(model.jnt_axis[j], value))
            quat /= np.linalg.norm(quat, axis=1, keepdims=True)
            pos = anchor - _qrot(quat, np.broadcast_to(model.jnt_pos[j], (n, 3)))
        quat /= np.linalg.norm(quat, axis=1, keepdims=True)
    return np.concatenate([pos, quat], axis=1)


def _palm_poses_stepwise(scene: Scene, qpos: np.ndarray, body: int) -> np.ndarray:
    model = scene.model
    data = mujoco.MjData(model)
    out = np.empty((len(qpos), 7))
    for t, q in enumerate(qpos):
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        out[t, :3], out[t, 3:] = data.xpos[body], data.xquat[body]
    return out


class ContactExtractor(FingertipContactReader):
    """The fingertip contact reader (:mod:`vibeact.clone.contacts`) of a scene, reduced per finger into a
    :class:`ReplayResult` row."""

    def __init__(self, scene: Scene) -> None:
        super().__init__(scene.model, scene.fingertip_geoms, scene.hand_geoms)
        self.scene = scene

    def into(self, data: mujoco.MjData, out: ReplayResult, t: int) -> None:
        """Write frame ``t``'s per-finger quantities into ``out`` (rows are zero on entry)."""
        if data.ncon:
            out.add(self.read(data).per_finger(1), t)


def replay_states(scene: Scene, state: np.ndarray, velocity: np.ndarray, object_poses: dict[str, np.ndarray],
                  fps: float, params: ReplayParams) -> tuple[np.ndarray, np.ndarray]:
    """The clone's (qpos, qvel) of every frame as the replay sets them: object tracks filtered and velocities
    differentiated as ``params`` say (labels and the viewer both replay these)."""
    state = np.asarray(state, dtype=np.float64)
    velocity = np.asarray(velocity, dtype=np.float64)
    object_poses = {k: np.asarray(v, dtype=np.float64) for k, v in (object_poses or {}).items()}
    missing = set(scene.objects) - set(object_poses)
    if missing:
        raise ValueError(f"no pose column for scene object(s) {sorted(missing)}")
    if params.object_filter == "hand" and object_poses:
        palm = palm_poses(scene, state)
        object_poses = {k: v if scene_fixed(v) else filter_object_track(v, palm, fps, params.object_window_s,
                                                                          params.object_fit_tolerance,
                                                                          params.object_fit_max_m)
                        for k, v in object_poses.items()}
    window = params.smoothing_s if params.object_smoothing_s is None else params.object_smoothing_s
    object_vels = {k: object_velocities(v, fps, window) for k, v in object_poses.items()}
    if params.joint_velocity == "positions":
        velocity = joint_velocities(state, fps, params.smoothing_s)
    return scene.episode_states(state, velocity, object_poses, object_vels)


def replay_episode(
    scene: Scene,
    state: np.ndarray,
    velocity: np.ndarray,
    object_poses: dict[str, np.ndarray] | None = None,
    *,
    fps: float,
    params: ReplayParams = ReplayParams(),  # noqa: B008 - frozen dataclass
    data: mujoco.MjData | None = None,
    extractor: ContactExtractor | None = None,
) -> ReplayResult:
    """Replay one episode: ``state``/``velocity`` (frames, 23), object poses (frames, 7) by object name."""
    n = len(state)
    qpos, qvel = replay_states(scene, state, velocity, object_poses or {}, fps, params)
    model = scene.model
    data = data or mujoco.MjData(model)
    extractor = extractor or ContactExtractor(scene)
    extractor.flush()
    forward, log, warm = mujoco.mj_forward, extractor.log, params.warmstart
    surface = params.slip_point == "surface"
    data.qacc_warmstart[:] = 0.0
    for t in range(n):
        data.qpos[:] = qpos[t]
        data.qvel[:] = qvel[t]
        forward(model, data)
        if warm:
            data.qacc_warmstart[:] = data.qacc
        if data.ncon:
            log(data, t, surface)
    return ReplayResult.of(extractor.flush().per_finger(n))
