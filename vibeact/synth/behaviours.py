"""Scripted teleoperation behaviours: what the synthetic operator does with the hand in each episode.

An operator is a sequence of task-space **moves**: each move goes from one :class:`Keyframe` (palm pose,
target positions of the active fingertips, preferred hand posture) to the next over a duration, linearly
(constant speed: approaches, presses, slides) or smoothly (min-jerk: transits). The keyframes become the 23
joint commands through differential-IK steps of mink (:class:`HandIK`: frame tasks on the palm and on the
active fingertip sites, a posture task; joint ranges enforced by clipping) on the robot-only clone model.
The session solves once every two 15 ms control steps (teleop retargeting at 33 Hz, for speed), for the
keyframe of the second step, and sends the interpolated command in between; a hold stops solving once the
IK has converged. The IK integrates its own configuration (the teleop
retargeting state), not the measured one, so a fingertip commanded below a surface presses into it: the
servos push with their gain times the error. Contacts, forces, slips and drops come out of the world's
dynamics; nothing here writes a contact.

Episodes are generators that yield the next move when the previous one ends, planned from what the operator
sees at that moment (the true object poses and the commanded hand), never from the truth log. The one
feedback an operator has is a slow regulation of the press depth toward a target fingertip force while
pressing or sliding on the rig (as a teleoperator watching the finger deflect keeps a light or a firm touch).

Fixed-object sessions (:func:`surface_episode`): one, two or three fingers, or the thumb, go over one of
the rig's three surfaces, touch at a random approach speed (10-100 mm/s), press to a random force
(0.3-6 N), slide along the surface at 1-60 mm/s (straight strokes, back and forth, circles; the force may
change on the way) or just tap or press harder, and release.

Moving-object sessions (:func:`object_episode`): the hand goes over one of the free objects, opens,
descends, closes the thumb against two or three fingers with a random squeeze, lifts, then while time is
left holds, rotates the object in the hand (thumb and fingers moving tangentially in opposite directions),
gaits a finger (lift it off, place it elsewhere, press again), loosens the grip until the object slips
(and sometimes catches it again), shakes, or regrasps (puts it down, opens, grasps again at another height);
finally it puts the object down and lets go, or drops it.
"""

from __future__ import annotations

from collections.abc import Generator
from dataclasses import dataclass, field

import mink
import mujoco
import numpy as np

from vibeact import schema
from vibeact.clone.scene import TABLE_TOP_Z, RigConfig, build_scene
from vibeact.synth.world import (
    FREE_OBJECTS,
    OBJECT_HALF_HEIGHT,
    RIG_NAME,
    SURFACES,
    StepTruth,
    World,
    quat_mul,
    quat_yaw,
)

F_INDEX, F_MIDDLE, F_RING, F_THUMB = range(schema.NUM_FINGERS)
_UP = np.array([0.0, 0.0, 1.0])


# ── postures ───────────────────────────────────────────────────────────────────────────────────────


def hand_posture(flex: dict[int, tuple[float, float, float]] | None = None, spread: float = 0.0,
                 thumb: tuple[float, float, float, float] = (0.0, 0.3, 0.0, 0.0)) -> np.ndarray:
    """A hand posture (16,): (mcp, pip, dip) flexion per finger, a common ab/adduction, the thumb's 4 joints."""
    q = np.zeros(schema.NUM_HAND_JOINTS)
    flex = flex or {}
    for f in range(3):
        mcp, pip, dip = flex.get(f, (0.1, 0.1, 0.1))
        q[4 * f:4 * f + 4] = (mcp, spread * (1 - f), pip, dip)
    q[12:16] = thumb
    return q


#: Open hand (fingers nearly straight, thumb tucked beside the palm).
OPEN_HAND = hand_posture()


# ── keyframes, moves and the IK ────────────────────────────────────────────────────────────────────


@dataclass
class Keyframe:
    """A task-space target of the hand."""

    palm_pos: np.ndarray  # (3,) world position of the palm body
    palm_quat: np.ndarray  # (4,) wxyz
    tips: dict[int, np.ndarray] = field(default_factory=dict)  # finger -> (3,) world target of its tip site
    hand: np.ndarray = field(default_factory=lambda: OPEN_HAND.copy())  # (16,) preferred hand joints

    def copy(self, **changes) -> Keyframe:
        k = Keyframe(self.palm_pos.copy(), self.palm_quat.copy(), {f: p.copy() for f, p in self.tips.items()},
                     self.hand.copy())
        for name, value in changes.items():
            setattr(k, name, value)
        return k

    def free(self) -> Keyframe:
        """The same pose with no fingertip task (the fingers follow the posture)."""
        return self.copy(tips={})

    def shifted(self, d: np.ndarray, fingers: tuple[int, ...] | None = None) -> Keyframe:
        """The keyframe moved by ``d``: the palm and every tip, or only the tips of ``fingers``."""
        k = self.copy()
        d = np.asarray(d, dtype=np.float64)
        if fingers is None:
            k.palm_pos = k.palm_pos + d
            k.tips = {f: p + d for f, p in k.tips.items()}
        else:
            for f in fingers:
                if f in k.tips:
                    k.tips[f] = k.tips[f] + d
        return k


def _slerp(a: np.ndarray, b: np.ndarray, s: float) -> np.ndarray:
    dot = float(np.dot(a, b))
    if dot < 0:
        b, dot = -b, -dot
    if dot > 0.9995:
        q = a + s * (b - a)
        return q / np.linalg.norm(q)
    th = np.arccos(dot)
    return (np.sin((1 - s) * th) * a + np.sin(s * th) * b) / np.sin(th)


@dataclass
class Move:
    """From keyframe ``a`` to ``b`` over ``duration`` seconds.

    ``profile`` is 'linear' (constant speed) or 'smooth' (min-jerk). ``force`` [N], when set, is the total
    normal force the operator keeps on the active fingertips by adjusting the press depth; ``reset`` drops
    the depth adjustment made so far (a new stroke starts from the keyframes as planned).
    """

    a: Keyframe
    b: Keyframe
    duration: float
    profile: str = "smooth"
    label: str = ""
    force: float | None = None
    reset: bool = False

    def at(self, s: float) -> Keyframe:
        """Keyframe at fraction ``s`` in [0, 1] of the move (tips active at both ends only)."""
        s = min(max(s, 0.0), 1.0)
        if self.profile == "smooth":
            s = s * s * s * (10 - 15 * s + 6 * s * s)
        a, b = self.a, self.b
        tips = {f: a.tips[f] + s * (b.tips[f] - a.tips[f]) for f in a.tips if f in b.tips}
        return Keyframe(a.palm_pos + s * (b.palm_pos - a.palm_pos), _slerp(a.palm_quat, b.palm_quat, s), tips,
                        a.hand + s * (b.hand - a.hand))


class HandIK:
    """One differential-IK step per control step (mink), on the robot-only clone model.

    Costs weigh metres against radians: the fingertip tasks dominate (a millimetre of tip error costs more
    than a tenth of a radian of posture), the palm pose comes next, the posture only resolves redundancy.
    """

    TIP_COST = 30.0
    PALM_COST = (3.0, 2.0)  # position, orientation
    HAND_POSTURE_COST = 0.02
    ARM_POSTURE_COST = 1e-3

    def __init__(self, rig: RigConfig | None = None, dt: float = schema.CONTROL_DT) -> None:
        rig = rig or RigConfig()
        self.scene = build_scene(rig, [], table=False)
        self.model = m = self.scene.model
        self.data = mujoco.MjData(m)
        self.dt = dt
        self.qpos_adr = self.scene.qpos_adr
        self.config = mink.Configuration(m)
        self.palm_body = rig.hand_prefix + rig.hand_root_body
        self.palm_task = mink.FrameTask(self.palm_body, "body", position_cost=self.PALM_COST[0],
                                        orientation_cost=self.PALM_COST[1])
        self.tip_tasks = [mink.FrameTask(m.site(self.scene.fingertip_sites[f]).name, "site",
                                         position_cost=self.TIP_COST, orientation_cost=0.0) for f in schema.FINGERS]
        cost = np.r_[np.full(schema.NUM_ARM_JOINTS, self.ARM_POSTURE_COST),
                     np.full(schema.NUM_HAND_JOINTS, self.HAND_POSTURE_COST)]
        self.posture = mink.PostureTask(m, cost=cost)
        # joint ranges are enforced by clipping the integrated configuration: mink's ConfigurationLimit and
        # VelocityLimit (QP inequalities) would double the cost of a step; targets move smoothly anyway
        self.limits: list = []
        self._lo = np.where(m.jnt_limited.astype(bool), m.jnt_range[:, 0], -np.inf)[m.dof_jntid]
        self._hi = np.where(m.jnt_limited.astype(bool), m.jnt_range[:, 1], np.inf)[m.dof_jntid]
        self.arm_home = self.scene.home_q[: schema.NUM_ARM_JOINTS].copy()
        self._q = np.zeros(m.nq)
        self._palm_id = m.body(self.palm_body).id

    def reset(self, q: np.ndarray) -> None:
        self._q[self.qpos_adr] = q
        self.config.update(self._q)

    @property
    def q(self) -> np.ndarray:
        """The IK's configuration (23,) in schema.JOINTS order: the command."""
        return self.config.q[self.qpos_adr].copy()

    def palm_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """Position and wxyz orientation of the palm in the IK's configuration."""
        T = self.config.get_transform_frame_to_world(self.palm_body, "body")
        return T.translation().copy(), T.rotation().wxyz.copy()

    def step(self, k: Keyframe) -> np.ndarray:
        """One IK step toward ``k``; returns the 23 joint commands."""
        self.palm_task.set_target(mink.SE3(np.r_[k.palm_quat, k.palm_pos]))
        for f, p in k.tips.items():
            self.tip_tasks[f].set_target(mink.SE3(np.r_[1.0, 0.0, 0.0, 0.0, p]))
        target = self._q.copy()
        target[self.qpos_adr] = np.r_[self.arm_home, k.hand]
        self.posture.set_target(target)
        tasks = [self.palm_task, *(t for f, t in enumerate(self.tip_tasks) if f in k.tips), self.posture]
        v = mink.solve_ik(self.config, tasks, self.dt, "daqp", 1e-3, limits=self.limits)
        q = self.config.integrate(v, self.dt)
        self.config.update(np.clip(q, self._lo, self._hi))
        return self.q

    # ── forward kinematics in the palm frame (for planning keyframes) ──
    def _fk(self, hand: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        d = self.data
        d.qpos[:] = 0.0
        d.qpos[self.qpos_adr] = np.r_[self.arm_home, hand]
        mujoco.mj_kinematics(self.model, d)
        return d.xmat[self._palm_id].reshape(3, 3).copy(), d.xpos[self._palm_id].copy()

    def tip_in_palm(self, hand: np.ndarray) -> np.ndarray:
        """Fingertip site positions (4, 3) in the palm body frame for hand joints ``hand`` (16,)."""
        R, p = self._fk(hand)
        sites = [self.scene.fingertip_sites[f] for f in schema.FINGERS]
        return (self.data.site_xpos[sites] - p) @ R

    def tip_reach(self, hand: np.ndarray, palm_quat: np.ndarray) -> np.ndarray:
        """How far below its tip site each fingertip's lowest surface point lies (4,) [m], for the palm at
        ``palm_quat`` and hand joints ``hand``."""
        R_fk, _ = self._fk(hand)
        rot = _rot(palm_quat) @ R_fk.T  # world rotation taking the FK palm to the commanded one
        d, out = self.data, np.zeros(schema.NUM_FINGERS)
        for f, finger in enumerate(schema.FINGERS):
            g = int(self.scene.fingertip_geoms[finger][0])
            r, half = self.model.geom_size[g, 0], self.model.geom_size[g, 1]
            axis = d.geom_xmat[g].reshape(3, 3)[:, 2]
            ends = np.stack([d.geom_xpos[g] + half * axis, d.geom_xpos[g] - half * axis]) @ rot.T
            site = rot @ d.site_xpos[self.scene.fingertip_sites[finger]]
            out[f] = site[2] - (ends[:, 2].min() - r)
        return out


def palm_quat(yaw: float, pitch: float = 0.0, roll: float = 0.0) -> np.ndarray:
    """Palm orientation: the home orientation (palm down, fingers along +x) pitched by ``pitch`` (fingertips
    down for positive values), rolled by ``roll`` about the fingers, then turned by ``yaw`` about world z."""
    qp = np.array([np.cos(pitch / 2), 0.0, np.sin(pitch / 2), 0.0])
    qr = np.array([np.cos(roll / 2), np.sin(roll / 2), 0.0, 0.0])
    return quat_mul(quat_yaw(yaw), quat_mul(qp, qr))


def _rot(q: np.ndarray) -> np.ndarray:
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, np.asarray(q, dtype=np.float64))
    return R.reshape(3, 3)


def _yaw_of(q: np.ndarray, axis: int = 0) -> float:
    R = _rot(q)
    return float(np.arctan2(R[1, axis], R[0, axis]))


def _wrap(a: float) -> float:
    return float((a + np.pi) % (2 * np.pi) - np.pi)


# ── the operator ───────────────────────────────────────────────────────────────────────────────────


@dataclass
class EpisodeLog:
    """What an episode did (for synth.json and the summary)."""

    behaviour: str
    task: str = ""
    start: float = 0.0
    end: float = 0.0
    events: dict[str, int] = field(default_factory=dict)
    info: dict = field(default_factory=dict)

    def count(self, name: str, n: int = 1) -> None:
        self.events[name] = self.events.get(name, 0) + n

    def to_json(self) -> dict:
        return {"behaviour": self.behaviour, "task": self.task, "start": self.start, "end": self.end,
                "events": dict(sorted(self.events.items())), **self.info}


Episode = Generator[Move, None, None]


class Operator:
    """Drives the world: turns the current move of the current episode into joint commands.

    ``current`` is the keyframe commanded last; episodes plan their next move from it. With no episode
    (or after one ends) the operator holds the last keyframe until it is given a move or an episode.
    """

    #: Press-depth regulation: metres per second per newton of force error, and the depth range [m].
    FORCE_GAIN = 2e-3
    DEPTH_RANGE = (-0.004, 0.006)
    #: Control steps on one unchanging keyframe after which the IK is taken as converged (no more solves).
    IK_SETTLE = 20

    def __init__(self, world: World, ik: HandIK, rng: np.random.Generator, start: Keyframe) -> None:
        self.world, self.ik, self.rng = world, ik, rng
        #: control steps per IK solve (the IK's time step); commands in between are interpolated
        self.ik_every = max(1, round(ik.dt / schema.CONTROL_DT))
        self.current = start
        self.episode: Episode | None = None
        self.move: Move | None = None
        self.move_start = 0.0
        self.t = 0.0
        self.dz = 0.0  # press-depth adjustment (world z) of the force regulation
        self._force = 0.0
        self._touching = False
        self.trace: list[tuple[float, str]] = []  # (start time, label) of every move, for inspection
        self._static = 0
        self._command: np.ndarray | None = None
        self._phase = 0
        self._from = self._to = None

    def start(self, episode: Episode | None, t: float) -> None:
        """Run ``episode`` from time ``t`` (None: hold)."""
        self.episode, self.move, self.move_start = episode, None, t

    def play(self, move: Move, t: float) -> None:
        """Run a single move from time ``t`` (outside episodes: the hand going to rest)."""
        def one() -> Episode:
            yield move
        self.start(one(), t)

    @property
    def done(self) -> bool:
        return self.episode is None

    def _next(self, t: float) -> None:
        while self.move is None or t >= self.move_start + self.move.duration - 1e-9:
            if self.move is not None:
                self.move_start += self.move.duration
            nxt = next(self.episode, None) if self.episode is not None else None
            if nxt is None:
                self.episode = None
                self.move = Move(self.current, self.current, 1e9, "linear", "hold")
                self.move_start = t
                return
            if nxt.reset:
                self.dz = 0.0
            self.move = nxt
            self._static = 0
            self._phase = 0
            self.trace.append((round(self.move_start, 3), nxt.label))

    def command(self, t: float) -> np.ndarray:
        """The 23 joint commands for control time ``t``."""
        self.t = t
        self._next(t)
        mv = self.move
        if mv.force is not None:
            err = self._force - mv.force if self._touching else -mv.force
            lo, hi = self.DEPTH_RANGE
            self.dz = float(np.clip(self.dz + self.FORCE_GAIN * err * schema.CONTROL_DT, -hi, -lo))
        static = mv.a is mv.b and mv.force is None  # a hold: the same keyframe every step
        self._static = self._static + 1 if static else 0
        if self._static > self.IK_SETTLE and self._command is not None:
            return self._command  # the IK has converged on this keyframe: the command stays
        k = mv.at((t - self.move_start) / mv.duration)
        if self.dz:
            k = k.shifted(np.array([0.0, 0.0, self.dz]))
        self.current = k
        n = self.ik_every
        if self._phase == 0:  # solve for the keyframe of the last step of this IK period
            ahead = mv.at((t + (n - 1) * schema.CONTROL_DT - self.move_start) / mv.duration) if n > 1 else k
            if self.dz and n > 1:
                ahead = ahead.shifted(np.array([0.0, 0.0, self.dz]))
            self._to = self.ik.step(ahead)
            self._from = self._command if self._command is not None else self._to
        self._phase = (self._phase + 1) % n
        w = self._phase / n if self._phase else 1.0
        self._command = self._from + w * (self._to - self._from)
        return self._command

    def observe(self, truth: StepTruth, rows: slice) -> None:
        """What the operator sees of the last control period: the force on the active fingertips."""
        fingers = list(self.current.tips)
        if fingers:
            self._force = float(truth.normal_force[rows][:, fingers].sum(axis=1).mean())
            self._touching = bool(truth.contact[rows][:, fingers].any())
        else:
            self._force, self._touching = 0.0, False

    def to(self, b: Keyframe, speed: float, label: str = "transit", minimum: float = 0.4) -> Move:
        """A smooth move from the current keyframe to ``b`` at about ``speed`` m/s (palm travel)."""
        a = self.current.copy(tips={f: p for f, p in self.current.tips.items() if f in b.tips})
        dist = float(np.linalg.norm(b.palm_pos - a.palm_pos))
        return Move(a, b, max(minimum, 1.9 * dist / speed), "smooth", label, reset=True)


def _duration(distance: float, speed: float, minimum: float = 0.05) -> float:
    return max(minimum, abs(distance) / max(speed, 1e-6))


def rest_keyframe(rng: np.random.Generator, centre: np.ndarray) -> Keyframe:
    """The hand lifted over the work area, palm down, open."""
    quat = palm_quat(rng.uniform(-0.2, 0.2), rng.uniform(0.0, 0.2))
    p = centre + np.array([rng.uniform(-0.12, -0.06), rng.uniform(-0.05, 0.05), rng.uniform(0.2, 0.26)])
    return Keyframe(p, quat, {}, hand_posture(spread=rng.uniform(-0.1, 0.1)))


def rest_move(op: Operator, centre: np.ndarray) -> Move:
    """From wherever the hand is to a rest pose above the work area (lifting first if it is low)."""
    return op.to(rest_keyframe(op.rng, centre), op.rng.uniform(0.2, 0.35), "rest", minimum=0.8)


# ── fixed object: touch, press, slide and release on the surface rig ───────────────────────────────


@dataclass(frozen=True)
class SurfaceGeometry:
    """Where the rig's surfaces are (the true world, as the operator sees it)."""

    centre: np.ndarray  # (3 surfaces, 3) centre of each surface's top face
    axes: np.ndarray  # (2, 3) the surfaces' in-plane x and y directions
    half: np.ndarray  # (2,) half extents of a surface along those axes [m]

    @classmethod
    def of(cls, world: World) -> SurfaceGeometry:
        m, d = world.model, world.data
        centres = []
        for s in SURFACES:
            g = m.geom(f"{RIG_NAME}/{s}").id
            centres.append(d.geom_xpos[g] + d.geom_xmat[g].reshape(3, 3)[:, 2] * m.geom_size[g, 2])
        g = m.geom(f"{RIG_NAME}/{SURFACES[0]}").id
        return cls(np.array(centres), d.geom_xmat[g].reshape(3, 3)[:, :2].T.copy(), m.geom_size[g, :2].copy())

    def point(self, surface: int, u: np.ndarray) -> np.ndarray:
        return self.centre[surface] + u[0] * self.axes[0] + u[1] * self.axes[1]


FINGER_SETS = ((F_INDEX,), (F_MIDDLE,), (F_RING,), (F_THUMB,), (F_INDEX, F_MIDDLE), (F_MIDDLE, F_RING),
               (F_INDEX, F_MIDDLE, F_RING))
FINGER_SET_P = np.array([0.26, 0.16, 0.12, 0.16, 0.14, 0.08, 0.08])
STROKES = ("tap", "press", "slide", "back_and_forth", "circle")
STROKE_P = np.array([0.12, 0.1, 0.38, 0.25, 0.15])


def _touch_posture(rng: np.random.Generator, fingers: tuple[int, ...]) -> np.ndarray:
    """Active fingers flexed toward the surface (pad first), the others lifted; or the thumb down."""
    flex = {}
    if F_THUMB in fingers:
        for f in range(3):
            flex[f] = (rng.uniform(-0.25, -0.05), rng.uniform(0.0, 0.15), rng.uniform(0.0, 0.15))
        thumb = (rng.uniform(1.0, 1.25), rng.uniform(0.4, 0.8), rng.uniform(0.2, 0.5), rng.uniform(0.2, 0.5))
        return hand_posture(flex, thumb=thumb)
    mcp, pip, dip = rng.uniform(0.45, 0.85), rng.uniform(0.35, 0.7), rng.uniform(0.2, 0.5)
    for f in range(3):
        if f in fingers:
            flex[f] = (mcp + rng.uniform(-0.03, 0.03), pip, dip)
        else:
            flex[f] = (rng.uniform(-0.25, -0.05), rng.uniform(0.0, 0.15), rng.uniform(0.0, 0.15))
    return hand_posture(flex, thumb=(0.0, rng.uniform(0.0, 0.4), rng.uniform(-0.3, 0.0), 0.0))


def _touch_keyframe(ik: HandIK, fingers: tuple[int, ...], hand: np.ndarray, quat: np.ndarray,
                    lead_point: np.ndarray) -> Keyframe:
    """Palm and tip targets with the lowest point of ``fingers[0]``'s tip on ``lead_point`` (a surface point)
    and the other active tips at their own offsets, each just touching the surface plane."""
    reach = ik.tip_reach(hand, quat)
    offs = ik.tip_in_palm(hand)
    R = _rot(quat)
    lead = fingers[0]
    site = lead_point + np.array([0.0, 0.0, reach[lead]])
    palm = site - R @ offs[lead]
    tips = {lead: site}
    for f in fingers[1:]:
        p = palm + R @ offs[f]
        p[2] = lead_point[2] + reach[f]
        tips[f] = p
    return Keyframe(palm, quat.copy(), tips, hand.copy())


def _surfaces_under(geo: SurfaceGeometry, k: Keyframe, margin: float = 0.008) -> tuple[int, ...] | None:
    """The surface under each tip target of ``k`` (``margin`` inside its edges), or None if one is over none."""
    out = []
    for p in k.tips.values():
        for s, c in enumerate(geo.centre):
            rel = p - c
            if (np.abs([rel @ geo.axes[0], rel @ geo.axes[1]]) <= geo.half - margin).all():
                out.append(s)
                break
        else:
            return None
    return tuple(out)


def surface_episode(op: Operator, log: EpisodeLog, duration: float) -> Episode:
    """Strokes on the surface rig for about ``duration`` seconds."""
    rng, ik = op.rng, op.ik
    geo = SurfaceGeometry.of(op.world)
    start = op.t
    log.info.update(strokes=[])
    misses = 0
    while op.t - start < duration - 2.0 and misses < 50:
        fingers = FINGER_SETS[rng.choice(len(FINGER_SETS), p=FINGER_SET_P)]
        surface = int(rng.integers(0, len(SURFACES)))
        hand = _touch_posture(rng, fingers)
        thumb = F_THUMB in fingers
        quat = palm_quat(rng.uniform(-0.3, 0.3), rng.uniform(-0.1, 0.1) if thumb else rng.uniform(0.1, 0.45))
        for _ in range(20):  # a touch point from which every tip of the group is over a surface
            u = rng.uniform(-1, 1, 2) * (geo.half - 0.012)
            touch = _touch_keyframe(ik, fingers, hand, quat, geo.point(surface, u))
            under = _surfaces_under(geo, touch)
            if under is not None:
                break
        else:
            misses += 1
            continue
        misses = 0

        def stays(k: Keyframe, margin: float = 0.004, under=under) -> bool:
            return _surfaces_under(geo, k, margin) == under
        stroke = STROKES[rng.choice(len(STROKES), p=STROKE_P)]
        force = float(np.exp(rng.uniform(np.log(0.8 if thumb else 0.3), np.log(6.0))))
        entry = {"t": round(op.t, 3), "fingers": [schema.FINGERS[f] for f in fingers],
                 "surfaces": [SURFACES[i] for i in under], "stroke": stroke, "force_n": round(force, 3)}
        log.info["strokes"].append(entry)
        log.count(f"stroke.{stroke}")
        clearance = rng.uniform(0.015, 0.04)
        above = touch.shifted(clearance * _UP)
        yield op.to(above.free(), rng.uniform(0.15, 0.3))
        yield Move(above.free(), above, 0.15, "smooth", "transit")
        v_app = rng.uniform(0.01, 0.1)
        entry["approach_mm_s"] = round(v_app * 1000, 1)
        contact = touch.shifted(-0.0005 * _UP)
        yield Move(above, contact, _duration(clearance, v_app), "linear", "touch")
        settle = rng.uniform(0.1, 0.4)
        yield Move(contact, contact, settle, "linear", "press", force=force)
        end = contact
        if stroke == "tap":
            pass
        elif stroke == "press":
            harder = min(8.0, force * rng.uniform(1.5, 3.0))
            tp = rng.uniform(0.3, 1.0)
            yield Move(contact, contact, tp, "linear", "press", force=harder)
            yield Move(contact, contact, tp, "linear", "press", force=force)
            entry["force_peak_n"] = round(harder, 3)
        else:
            speed = float(np.exp(rng.uniform(np.log(0.001), np.log(0.06))))
            entry["speed_mm_s"] = round(speed * 1000, 2)
            if stroke == "circle":
                radius = rng.uniform(0.004, 0.015)
                n = 16
                a0 = rng.uniform(0, 2 * np.pi)
                turns = 1 if speed < 0.01 else int(rng.integers(1, 4))
                c0 = np.cos(a0) * geo.axes[0] + np.sin(a0) * geo.axes[1]
                prev = contact
                for i in range(1, n * turns + 1):
                    a = a0 + 2 * np.pi * i / n
                    d = radius * (np.cos(a) * geo.axes[0] + np.sin(a) * geo.axes[1] - c0)
                    nxt = contact.shifted(d)
                    if not stays(nxt):
                        break
                    seg = 2 * np.pi * radius / n / speed
                    yield Move(prev, nxt, seg, "linear", "slide", force=force)
                    prev = nxt
                end = prev
            else:
                direction = rng.normal(size=2)
                direction /= np.linalg.norm(direction)
                dvec = direction[0] * geo.axes[0] + direction[1] * geo.axes[1]
                length = min(rng.uniform(0.01, 0.08), speed * rng.uniform(2.0, 6.0))
                while length > 0.003 and not stays(contact.shifted(dvec * length)):
                    length *= 0.8
                length = max(length, 0.002)
                far = contact.shifted(dvec * length)
                force2 = force * rng.uniform(0.5, 2.0) if rng.random() < 0.3 else force
                yield Move(contact, far, length / speed, "linear", "slide", force=force2)
                end = far
                if stroke == "back_and_forth":
                    for _ in range(int(rng.integers(1, 4))):
                        back = speed * rng.uniform(0.5, 2.0)
                        yield Move(end, contact if end is far else far, length / back, "linear", "slide",
                                   force=force)
                        end = contact if end is far else far
            log.count("slide")
        v_up = rng.uniform(0.02, 0.1)
        yield Move(end, end.shifted(clearance * _UP), _duration(clearance, v_up), "linear", "release")
        entry["release_mm_s"] = round(v_up * 1000, 1)


# ── moving objects: grasp, lift, hold, rotate, gait, slip, regrasp, release ────────────────────────

#: Radius of the fingertip capsules [m]: a tip site sits this far inside the pad's surface.
_TIP_RADIUS = 0.011


@dataclass
class Grasp:
    """A planned grasp: keyframes open above, open at grasp height, and closed."""

    above: Keyframe
    open: Keyframe
    closed: Keyframe
    axis: np.ndarray  # grasp axis (palm x, horizontal): fingers on +axis, thumb on -axis
    side: np.ndarray  # horizontal, across the axis (palm y)
    fingers: tuple[int, ...]
    squeeze: float
    height: float  # grasp height above the object's centre [m]


def _grasp_yaw(name: str, quat: np.ndarray, preferred: float) -> float:
    """Palm yaw for grasping ``name`` (orientation ``quat``) nearest to ``preferred``."""
    if name == "can":
        return preferred
    if name == "cube":
        base = _yaw_of(quat, 0)
        options = [base + k * np.pi / 2 for k in range(4)]
    else:  # cracker box: across its 6 cm thickness (body y)
        base = _yaw_of(quat, 1)
        options = [base, base + np.pi]
    return min(options, key=lambda a: abs(_wrap(a - preferred)))


def plan_grasp(op: Operator, name: str, rng: np.random.Generator) -> Grasp:
    """A grasp of object ``name`` from where it is now: thumb against two or three fingers across it."""
    pose = op.world.object_pose(name)
    centre = pose[:3]
    preferred = float(np.arctan2(centre[1], centre[0])) + rng.uniform(-0.25, 0.25)
    yaw = _grasp_yaw(name, pose[3:], preferred)
    quat = palm_quat(yaw, rng.uniform(-0.05, 0.1))
    R = _rot(quat)
    axis = np.array([np.cos(yaw), np.sin(yaw), 0.0])
    side = np.array([-np.sin(yaw), np.cos(yaw), 0.0])
    if name == "cube":
        fingers = (F_INDEX, F_MIDDLE) if rng.random() < 0.8 else (F_INDEX,)
        height = rng.uniform(-0.006, 0.01)
        lateral = {F_INDEX: rng.uniform(0.012, 0.02), F_MIDDLE: -rng.uniform(0.012, 0.02)} if len(fingers) == 2 \
            else {F_INDEX: rng.uniform(-0.005, 0.005)}  # a pinch: index opposite the thumb
    elif name == "can":
        fingers = (F_INDEX, F_MIDDLE, F_RING) if rng.random() < 0.35 else (F_INDEX, F_MIDDLE)
        height = rng.uniform(0.0, 0.045)
        w = rng.uniform(0.018, 0.024)
        lateral = {F_INDEX: 1.6 * w, F_MIDDLE: 0.0, F_RING: -1.6 * w} if len(fingers) == 3 else \
            {F_INDEX: w, F_MIDDLE: -w}
    else:
        fingers = (F_INDEX, F_MIDDLE, F_RING) if rng.random() < 0.4 else (F_INDEX, F_MIDDLE)
        height = OBJECT_HALF_HEIGHT[name] - rng.uniform(0.03, 0.07)
        w = rng.uniform(0.018, 0.026)
        lateral = {F_INDEX: 1.8 * w, F_MIDDLE: 0.0, F_RING: -1.8 * w} if len(fingers) == 3 else \
            {F_INDEX: w, F_MIDDLE: -w}
    squeeze = rng.uniform(0.004, 0.012)
    flex = {f: (rng.uniform(0.5, 0.7), rng.uniform(0.4, 0.6), rng.uniform(0.2, 0.4)) for f in fingers}
    for f in range(3):
        flex.setdefault(f, (rng.uniform(0.2, 0.4), rng.uniform(0.1, 0.3), rng.uniform(0.1, 0.3)))
    hand = hand_posture(flex, thumb=(rng.uniform(1.2, 1.4), rng.uniform(0.8, 1.0), rng.uniform(0.2, 0.4),
                                     rng.uniform(0.2, 0.4)))
    offs = op.ik.tip_in_palm(hand)
    zg = centre[2] + height
    thumb_lateral = rng.uniform(-0.008, 0.008) + (np.mean([lateral[f] for f in fingers]) if name != "cube" else 0)

    def keyframe(open_: float, sq: float) -> Keyframe:
        tips = {}
        for f in fingers:
            y = lateral[f]
            x = _face(name, y) + _TIP_RADIUS + open_ - sq
            tips[f] = np.r_[centre[:2], zg] + axis * x + side * y
        x = _face(name, thumb_lateral) + _TIP_RADIUS + open_ - sq
        tips[F_THUMB] = np.r_[centre[:2], zg] - axis * x + side * thumb_lateral
        mt = np.mean(list(tips.values()), axis=0)
        mo = np.mean([offs[f] for f in tips], axis=0)
        return Keyframe(mt - R @ mo, quat.copy(), tips, hand.copy())

    opened = keyframe(rng.uniform(0.015, 0.03), 0.0)
    above = opened.shifted(rng.uniform(0.05, 0.09) * _UP)
    return Grasp(above, opened, keyframe(0.0, squeeze), axis, side, (*fingers, F_THUMB), squeeze, height)


def _face(name: str, lateral: float) -> float:
    """Distance from the object's axis to its surface along the grasp axis, at ``lateral`` across it."""
    if name == "can":
        r = 0.051
        return float(np.sqrt(max(r * r - lateral * lateral, 1e-6)))
    return 0.025 if name == "cube" else 0.03


def _lifted(op: Operator, name: str, z0: float, threshold: float = 0.02) -> bool:
    return bool(op.world.object_pose(name)[2] > z0 + threshold)


def _spread(k: Keyframe, fingers: tuple[int, ...], axis: np.ndarray, amount: float) -> Keyframe:
    """``k`` with the fingers opened (``amount`` > 0) or closed along the grasp axis; the thumb opposite."""
    k = k.copy()
    for f in fingers:
        if f in k.tips:
            k.tips[f] = k.tips[f] + (axis * amount if f != F_THUMB else -axis * amount)
    return k


def object_episode(op: Operator, log: EpisodeLog, duration: float, name: str | None = None) -> Episode:
    """Grasp attempts on one free object for about ``duration`` seconds."""
    rng = op.rng
    name = name or FREE_OBJECTS[int(rng.integers(0, len(FREE_OBJECTS)))]
    log.info.update(object=name, grasps=[])
    start = op.t
    while op.t - start < duration - 4.0:
        g = plan_grasp(op, name, rng)
        entry = {"t": round(op.t, 3), "fingers": [schema.FINGERS[f] for f in g.fingers],
                 "squeeze_mm": round(g.squeeze * 1000, 2),
                 "height_mm": round(g.height * 1000, 1), "actions": []}
        log.info["grasps"].append(entry)
        log.count("grasp")
        yield op.to(g.above.free(), rng.uniform(0.15, 0.3))
        yield Move(g.above.free(), g.above, 0.2, "smooth", "transit")
        yield Move(g.above, g.open, _duration(float(np.linalg.norm(g.above.palm_pos - g.open.palm_pos)),
                                               rng.uniform(0.05, 0.15), 0.3), "smooth", "descend")
        t_close = rng.uniform(0.3, 0.9)
        yield Move(g.open, g.closed, t_close, "smooth", "close")
        yield Move(g.closed, g.closed, rng.uniform(0.1, 0.4), "linear", "hold")
        z0 = op.world.object_pose(name)[2]
        lift = rng.uniform(0.04, 0.14)
        held = g.closed.shifted(lift * _UP)
        yield Move(g.closed, held, _duration(lift, rng.uniform(0.05, 0.2), 0.3), "smooth", "lift")
        yield Move(held, held, rng.uniform(0.2, 0.8), "linear", "hold")
        lifted = _lifted(op, name, z0, 0.5 * lift)
        entry["lifted"] = lifted
        log.count("lifted" if lifted else "missed")
        current = held
        dropped = False
        while lifted and not dropped and op.t - start < duration - 3.0:
            action = str(rng.choice(["hold", "rotate", "gait", "loosen", "shake", "regrasp"],
                                    p=[0.15, 0.25, 0.2, 0.15, 0.1, 0.15]))
            entry["actions"].append(action)
            log.count(f"action.{action}")
            if action == "hold":
                d = rng.uniform(0.5, 2.0)
                yield Move(current, current, d, "linear", "hold")
            elif action == "rotate":  # thumb and fingers move tangentially in opposite directions
                direction = g.side if rng.random() < 0.6 else _UP
                a = rng.uniform(0.005, 0.02) * rng.choice([-1.0, 1.0])
                fingers = tuple(f for f in g.fingers if f != F_THUMB)
                turned = current.shifted(direction * a, fingers).shifted(-direction * a, (F_THUMB,))
                d = rng.uniform(0.4, 1.5)
                yield Move(current, turned, d, "smooth", "rotate")
                if rng.random() < 0.5:
                    yield Move(turned, current, d, "smooth", "rotate")
                else:
                    current = turned
            elif action == "gait":
                movable = [f for f in g.fingers if f != F_THUMB]
                f = int(rng.choice(movable))
                out = _spread(current, (f,), g.axis, rng.uniform(0.01, 0.02)).shifted(0.004 * _UP, (f,))
                step = g.side * rng.uniform(-0.012, 0.012) + _UP * rng.uniform(-0.012, 0.008)
                moved = out.shifted(step, (f,))
                placed = current.shifted(step, (f,))
                for a, b, label in ((current, out, "gait.lift"), (out, moved, "gait.move"),
                                    (moved, placed, "gait.place")):
                    d = rng.uniform(0.2, 0.5)
                    yield Move(a, b, d, "smooth", label)
                current = placed
            elif action == "loosen":  # open slowly until the object slips; maybe catch it
                open_by = g.squeeze + rng.uniform(0.0, 0.01)
                loose = _spread(current, g.fingers, g.axis, open_by)
                d = rng.uniform(0.5, 2.0)
                s = rng.uniform(0.4, 1.0)
                partial = Move(current, loose, d, "linear").at(s)
                yield Move(current, partial, d * s, "linear", "loosen")
                if rng.random() < 0.5:
                    yield Move(partial, current, rng.uniform(0.1, 0.3), "smooth", "catch")
                else:
                    current = partial
            elif action == "shake":
                direction = rng.normal(size=3)
                direction /= np.linalg.norm(direction)
                amp = rng.uniform(0.005, 0.02)
                half = 0.5 / rng.uniform(2.0, 4.0)
                prev = current
                for i in range(int(rng.integers(2, 6)) * 2):
                    nxt = current.shifted(direction * amp * (1 if i % 2 == 0 else -1))
                    yield Move(prev, nxt, half, "smooth", "shake")
                    prev = nxt
                yield Move(prev, current, half, "smooth", "shake")
            else:  # regrasp: put it down, open, go again
                break
            if not _lifted(op, name, z0, 0.3 * lift):
                dropped = True
                log.count("dropped")
                entry["dropped"] = True
        # put down and let go (or drop it from where it is)
        drop = lifted and not dropped and rng.random() < 0.15
        end = current
        if lifted and not dropped and not drop:
            down = max(0.0, op.world.object_pose(name)[2] - z0 - 0.002)
            end = current.shifted(-down * _UP)
            yield Move(current, end, _duration(down, rng.uniform(0.05, 0.12), 0.3), "smooth", "put_down")
        if drop:
            log.count("released_in_air")
        opened = _spread(end, g.fingers, g.axis, g.squeeze + rng.uniform(0.01, 0.025))
        yield Move(end, opened, rng.uniform(0.2, 0.5), "smooth", "open")
        yield Move(opened, opened.shifted(rng.uniform(0.04, 0.08) * _UP), 0.5, "smooth", "retreat")
        if not _upright(op, name):
            log.count("knocked_over")
            break


def _upright(op: Operator, name: str) -> bool:
    q = op.world.object_pose(name)[3:]
    return bool(abs(_rot(q)[2, 2]) > 0.9) and op.world.object_pose(name)[2] > TABLE_TOP_Z


def make_episode(kind: str, op: Operator, log: EpisodeLog, duration: float, target: str | None = None) -> Episode:
    """The episode generator of a session kind (``target``: the object of a moving-object episode)."""
    if kind == "fixed-object":
        return surface_episode(op, log, duration)
    return object_episode(op, log, duration, target)
