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

from dataclasses import dataclass

import mujoco
import numpy as np

from vibeact import schema
from vibeact.clone.scene import Scene


@dataclass(frozen=True)
class ReplayParams:
    """How a recording is replayed."""

    mode: str = "kinematic"  # the only mode so far: recorded states, no dynamics

    def __post_init__(self) -> None:
        if self.mode != "kinematic":
            raise ValueError(f"replay mode {self.mode!r}: only 'kinematic' is implemented")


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
    w = np.zeros(3)
    for t in range(n):
        qa, qb = poses[nxt[t], 3:], poses[prv[t], 3:]
        if np.array_equal(qa, qb):
            continue
        mujoco.mju_subQuat(w, qa / np.linalg.norm(qa), qb / np.linalg.norm(qb))  # qa = qb * exp(w), body frame
        out[t, 3:] = w / dt[t]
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
        self.is_hand_not_tip = is_hand & (self.finger_of_geom < 0)
        if m.opt.cone != mujoco.mjtCone.mjCONE_ELLIPTIC:
            raise ValueError("the clone needs elliptic friction cones (efc_vel rows are then tangent velocities)")

    def __call__(self, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, int]:
        n = data.ncon
        contact = np.zeros(schema.NUM_FINGERS, dtype=bool)
        force = np.zeros(schema.NUM_FINGERS)
        speed = np.zeros(schema.NUM_FINGERS)
        depth = np.zeros(schema.NUM_FINGERS)
        if n == 0:
            return contact, force, speed, depth, 0
        con = data.contact
        geom = con.geom[:n]
        f1, f2 = self.finger_of_geom[geom[:, 0]], self.finger_of_geom[geom[:, 1]]
        other1, other2 = self.is_hand_not_tip[geom[:, 1]], self.is_hand_not_tip[geom[:, 0]]
        touching = con.dist[:n] <= 0.0
        count = 0
        for side_finger, other_is_hand in ((f1, other1), (f2, other2)):
            sel = np.flatnonzero((side_finger >= 0) & ~other_is_hand & touching)
            # a tip-tip contact appears once with each finger on a side: both tips feel it
            for i in sel:
                f = int(side_finger[i])
                adr = int(con.efc_address[i])
                if adr < 0:  # excluded from the solver (e.g. contype filtering): still geometric contact
                    v, fn = 0.0, 0.0
                else:
                    dim = int(con.dim[i])
                    v = float(np.hypot(*data.efc_vel[adr + 1: adr + 3])) if dim >= 3 else 0.0
                    fn = float(data.efc_force[adr])
                contact[f] = True
                force[f] += fn
                speed[f] = max(speed[f], v)
                depth[f] = max(depth[f], -float(con.dist[i]))
                count += 1
        return contact, force, speed, depth, count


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
    data = data or mujoco.MjData(scene.model)
    extractor = extractor or ContactExtractor(scene)
    out = ReplayResult(
        contact=np.zeros((n, schema.NUM_FINGERS), dtype=bool),
        normal_force=np.zeros((n, schema.NUM_FINGERS)),
        slip_speed=np.zeros((n, schema.NUM_FINGERS)),
        penetration=np.zeros((n, schema.NUM_FINGERS)),
        contacts_per_frame=np.zeros(n, dtype=np.int64),
    )
    for t in range(n):
        scene.set_frame(data, state[t], velocity[t], {k: v[t] for k, v in object_poses.items()},
                        {k: v[t] for k, v in object_vels.items()})
        mujoco.mj_forward(scene.model, data)
        c, f, s, d, k = extractor(data)
        out.contact[t], out.normal_force[t], out.slip_speed[t], out.penetration[t] = c, f, s, d
        out.contacts_per_frame[t] = k
    return out
