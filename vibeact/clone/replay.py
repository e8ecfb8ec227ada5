"""Kinematic replay of a recorded episode in the clone, and per-fingertip contact extraction.

Each frame puts the recorded arm and hand joint positions and velocities into ``qpos``/``qvel``, every
object at its recorded pose (free joint) with the velocity of its recorded motion (central differences of
the pose column; zero for a fixed transform), and runs ``mj_forward``. Then, for every contact between a
fingertip geom and anything that is not the hand (or another fingertip):

* **in contact** — the contact exists with ``dist <= 0`` (touching or penetrating);
* **slip speed** — the relative tangential speed at the contact point: with elliptic cones the contact's
  two friction rows of ``efc_vel`` are the relative velocity along the contact tangents (``J v``), so the
  speed is their norm (checked against a known sliding speed in the tests);
* **normal force** — the normal row of ``efc_force``. A rigid kinematic replay does not prevent
  penetration: the recorded hand may sink into an object. MuJoCo's soft contact turns that penetration into
  a restoring force (its solref/solimp spring-damper), so the "normal force" of a replay is a penetration
  proxy that grows with depth, not a measured force. The deepest penetration per tip is reported too;
  contact and slip labels do not depend on the force.

Several contacts on one tip aggregate as :func:`vibeact.tactile.aggregate_contacts` says: in contact if any
is, summed force, largest slip speed.
"""

from __future__ import annotations

import copy
import dataclasses
from dataclasses import dataclass

import mujoco
import numpy as np

from vibeact import schema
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

    def __post_init__(self) -> None:
        if self.mode != "kinematic":
            raise ValueError(f"replay mode {self.mode!r}: only 'kinematic' is implemented")
        if self.contacts not in ("fingertips", "all"):
            raise ValueError(f"replay contacts {self.contacts!r}: expected 'fingertips' or 'all'")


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

    def as_columns(self) -> dict[str, np.ndarray]:
        """The raw label columns of the schema."""
        return {
            schema.LABEL_CONTACT_KEY: self.contact.astype(np.float32),
            schema.LABEL_NORMAL_FORCE_KEY: self.normal_force.astype(np.float32),
            schema.LABEL_SLIP_SPEED_KEY: self.slip_speed.astype(np.float32),
        }


def object_velocities(poses: np.ndarray, fps: float) -> np.ndarray:
    """Free-joint velocities (frames, 6) of a pose track (frames, 7: xyz, wxyz).

    MuJoCo's free-joint convention: linear velocity of the body origin in the world frame, angular velocity
    in the body frame. Central differences inside the track, one-sided at its ends.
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
    return out


class ContactExtractor:
    """Per-fingertip contact quantities of the current ``mj_forward`` state of a scene."""

    def __init__(self, scene: Scene) -> None:
        self.scene = scene
        m = scene.model
        self.finger_of_geom = np.full(m.ngeom, -1, dtype=np.int64)
        for f, finger in enumerate(schema.FINGERS):
            self.finger_of_geom[np.asarray(scene.fingertip_geoms[finger], dtype=np.int64)] = f
        is_hand = np.zeros(m.ngeom, dtype=bool)
        is_hand[np.asarray(scene.hand_geoms, dtype=np.int64)] = True
        # a tip touches "the world" when the other geom is outside the hand, or another finger's tip
        self.is_hand_not_tip = (is_hand & (self.finger_of_geom < 0)).tolist()
        self._finger = self.finger_of_geom.tolist()
        if m.opt.cone != mujoco.mjtCone.mjCONE_ELLIPTIC:
            raise ValueError("the clone needs elliptic friction cones (efc_vel rows are then tangent velocities)")

    def into(self, data: mujoco.MjData, out: ReplayResult, t: int) -> None:
        """Write frame ``t``'s per-finger quantities into ``out`` (rows are zero on entry)."""
        n = data.ncon
        if n == 0:
            return
        con = data.contact
        geom = con.geom[:n].tolist()
        finger, not_world = self._finger, self.is_hand_not_tip
        hits = [(i, g1, g2) for i, (g1, g2) in enumerate(geom) if finger[g1] >= 0 or finger[g2] >= 0]
        if not hits:
            return
        dist = con.dist[:n]
        efc = con.efc_address[:n]
        dim = con.dim[:n]
        efc_vel, efc_force = data.efc_vel, data.efc_force
        count = 0
        for i, g1, g2 in hits:
            if dist[i] > 0.0:
                continue
            for f, other in ((finger[g1], g2), (finger[g2], g1)):
                # a tip-tip contact counts once for each of the two fingers
                if f < 0 or not_world[other]:
                    continue
                adr = int(efc[i])
                if adr >= 0:
                    fn = float(efc_force[adr])
                    v = float(np.hypot(efc_vel[adr + 1], efc_vel[adr + 2])) if dim[i] >= 3 else 0.0
                else:  # geometric contact the solver does not see (e.g. excluded by gap)
                    fn, v = 0.0, 0.0
                out.contact[t, f] = True
                out.normal_force[t, f] += fn
                if v > out.slip_speed[t, f]:
                    out.slip_speed[t, f] = v
                if -dist[i] > out.penetration[t, f]:
                    out.penetration[t, f] = -dist[i]
                count += 1
        out.contacts_per_frame[t] = count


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
    state = np.asarray(state, dtype=np.float64)
    velocity = np.asarray(velocity, dtype=np.float64)
    n = len(state)
    object_poses = {k: np.asarray(v, dtype=np.float64) for k, v in (object_poses or {}).items()}
    missing = set(scene.objects) - set(object_poses)
    if missing:
        raise ValueError(f"no pose column for scene object(s) {sorted(missing)}")
    object_vels = {k: object_velocities(v, fps) for k, v in object_poses.items()}
    qpos, qvel = scene.episode_states(state, velocity, object_poses, object_vels)
    model = scene.model
    data = data or mujoco.MjData(model)
    extractor = extractor or ContactExtractor(scene)
    out = ReplayResult(
        contact=np.zeros((n, schema.NUM_FINGERS), dtype=bool),
        normal_force=np.zeros((n, schema.NUM_FINGERS)),
        slip_speed=np.zeros((n, schema.NUM_FINGERS)),
        penetration=np.zeros((n, schema.NUM_FINGERS)),
        contacts_per_frame=np.zeros(n, dtype=np.int64),
    )
    for t in range(n):
        data.qpos[:] = qpos[t]
        data.qvel[:] = qvel[t]
        mujoco.mj_forward(model, data)
        extractor.into(data, out, t)
    return out
