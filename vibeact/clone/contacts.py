"""Fingertip contacts of a MuJoCo state: the one reader of the contact rule.

The clone's labels, the synthetic world's truth, the envs' tactile observations and the viewer all read
fingertip contacts with this rule: a contact of a fingertip geom with anything outside its own hand, or
with another fingertip, whose ``dist <= 0`` (touching or penetrating). A tip–tip contact counts once for
each of the two fingers. Per contact the reader gives (:class:`ContactRecords`): the finger, the other geom,
the point, the contact frame, the penetration depth, the normal force (the normal row of ``efc_force``), the
tangential velocity of the fingertip relative to the other geom (with elliptic cones the contact's two
friction rows of ``efc_vel`` are ``J v`` along the contact tangents; MuJoCo's rows are geom2 relative to
geom1), its norm (the slip speed) and the closing speed along the normal (``-efc_vel`` of the normal row).
A contact the solver does not see (``efc_address < 0``) has no force and no velocity.

:meth:`ContactRecords.per_finger` reduces the records per finger as
:func:`vibeact.tactile.aggregate_contacts` says: in contact if any is, summed force, largest slip speed
(plus the deepest penetration, the largest closing speed and which contact slips fastest).

Reading many states (an episode's frames, a control period's physics steps) goes through
:meth:`FingertipContactReader.log` / :meth:`~FingertipContactReader.flush`: each state's contact arrays are
only copied, and the rule runs once, vectorised, over all of them.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import mujoco
import numpy as np

from vibeact import schema


@dataclass
class ContactRecords:
    """Fingertip contacts, one row per (contact, finger), in MuJoCo's contact order within a state."""

    step: np.ndarray  # (k,) int64: the state (frame, physics step) the contact was read in
    finger: np.ndarray  # (k,) int64: index into schema.FINGERS
    other: np.ndarray  # (k,) int64: the geom the fingertip touches
    point: np.ndarray  # (k, 3) world position of the contact [m]
    frame: np.ndarray  # (k, 3, 3) contact frame, rows: normal (geom1 -> geom2), first and second tangent
    depth: np.ndarray  # (k,) penetration [m], >= 0
    normal_force: np.ndarray  # (k,) [N]
    tangential_velocity: np.ndarray  # (k, 3) world frame, the fingertip relative to the other geom [m/s]
    slip_speed: np.ndarray  # (k,) norm of tangential_velocity [m/s]
    closing_speed: np.ndarray  # (k,) approach speed along the normal [m/s]; < 0 when separating

    def __len__(self) -> int:
        return len(self.step)

    @classmethod
    def empty(cls) -> ContactRecords:
        z = np.zeros(0)
        return cls(np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, 3)),
                   np.zeros((0, 3, 3)), z, z, np.zeros((0, 3)), z, z)

    def per_finger(self, steps: int) -> FingerContacts:
        """Per-state, per-finger reduction over ``steps`` states (records' ``step`` in ``0 .. steps-1``)."""
        f = schema.NUM_FINGERS
        out = FingerContacts(
            contact=np.zeros((steps, f), dtype=bool), normal_force=np.zeros((steps, f)),
            slip_speed=np.zeros((steps, f)), depth=np.zeros((steps, f)), closing_speed=np.zeros((steps, f)),
            count=np.zeros(steps, dtype=np.int64), fastest=np.full((steps, f), -1, dtype=np.int64))
        if not len(self):
            return out
        s, k = self.step, self.finger
        out.contact[s, k] = True
        np.add.at(out.normal_force, (s, k), self.normal_force)
        np.maximum.at(out.slip_speed, (s, k), self.slip_speed)
        np.maximum.at(out.depth, (s, k), self.depth)
        np.maximum.at(out.closing_speed, (s, k), self.closing_speed)
        out.count[:] = np.bincount(s, minlength=steps)[:steps]
        # the first record (in contact order) reaching its finger's largest slip speed; assigning in
        # reverse order lets the earliest one write last
        best = self.slip_speed >= out.slip_speed[s, k]
        idx = np.flatnonzero(best)[::-1]
        out.fastest[s[idx], k[idx]] = idx
        return out


@dataclass
class FingerContacts:
    """Per-state, per-finger reduction of :class:`ContactRecords` (steps, 4)."""

    contact: np.ndarray  # bool: any contact
    normal_force: np.ndarray  # summed [N]
    slip_speed: np.ndarray  # largest [m/s]
    depth: np.ndarray  # deepest penetration [m]
    closing_speed: np.ndarray  # largest approach speed, 0 without contact or when all separate [m/s]
    count: np.ndarray  # (steps,) records per state
    fastest: np.ndarray  # index of the record with the largest slip speed (the first of ties); -1: none


_RAW = ("geom", "dist", "efc_address", "dim", "pos", "frame")


class FingertipContactReader:
    """Reads the fingertip contacts of ``mj_forward`` / ``mj_step`` states of a model (elliptic cones)."""

    def __init__(self, model: mujoco.MjModel, fingertip_geoms: Mapping[str, Sequence[int]],
                 hand_geoms: Sequence[int]) -> None:
        if model.opt.cone != mujoco.mjtCone.mjCONE_ELLIPTIC:
            raise ValueError("the fingertip contact reader needs elliptic friction cones "
                             "(efc_vel's friction rows are then tangent velocities)")
        self.finger_of_geom = np.full(model.ngeom, -1, dtype=np.int64)
        for f, finger in enumerate(schema.FINGERS):
            self.finger_of_geom[np.asarray(fingertip_geoms[finger], dtype=np.int64)] = f
        is_hand = np.zeros(model.ngeom, dtype=bool)
        is_hand[np.asarray(hand_geoms, dtype=np.int64)] = True
        # a tip touches "the world" when the other geom is outside the hand, or another finger's tip
        self.is_hand_not_tip = is_hand & (self.finger_of_geom < 0)
        self._may_touch = self.finger_of_geom >= 0
        self._body_of_geom = np.asarray(model.geom_bodyid, dtype=np.int64)
        self._log: list[tuple] = []

    @classmethod
    def of_scene(cls, scene) -> FingertipContactReader:
        """The reader of a :class:`vibeact.clone.scene.Scene`'s model."""
        return cls(scene.model, scene.fingertip_geoms, scene.hand_geoms)

    def log(self, data: mujoco.MjData, step: int, surface: bool = False) -> None:
        """Keep state ``step``'s contacts for the next :meth:`flush` (a copy of MuJoCo's arrays, no decoding).

        ``surface``: a penetrating tip's tangential velocity is taken at the other geom's surface point, not at
        MuJoCo's contact point midway through the penetration (see :meth:`_decode`); needs the bodies' angular
        velocities (``cvel``, which ``mj_forward`` computes), kept here too."""
        n = data.ncon
        if n == 0:
            return
        con = data.contact
        geom = con.geom
        if not self._may_touch[geom].any():
            return
        nefc = data.nefc
        self._log.append((step, geom.copy(), con.dist.copy(), con.efc_address.copy(), con.dim.copy(),
                          con.pos.copy(), con.frame.copy(), data.efc_force[:nefc].copy(),
                          data.efc_vel[:nefc].copy(), data.cvel[:, :3].copy() if surface else None))

    def flush(self) -> ContactRecords:
        """The records of every state logged since the last flush (the log is emptied)."""
        log, self._log = self._log, []
        if not log:
            return ContactRecords.empty()
        counts = np.array([len(e[1]) for e in log])
        step = np.repeat(np.array([e[0] for e in log], dtype=np.int64), counts)
        geom, dist, adr, dim, pos, frame = (np.concatenate([e[i] for e in log]) for i in range(1, 7))
        efc_len = np.array([len(e[7]) for e in log])
        efc_force, efc_vel = np.concatenate([e[7] for e in log]), np.concatenate([e[8] for e in log])
        offset = np.repeat(np.cumsum(efc_len) - efc_len, counts)
        omega = None
        if any(e[9] is not None for e in log):
            if any(e[9] is None for e in log):
                raise ValueError("states logged with and without surface=True cannot be flushed together")
            spin = np.stack([e[9] for e in log])  # (states, nbody, 3) world-frame angular velocities
            omega = spin[np.repeat(np.arange(len(log)), counts)[:, None], self._body_of_geom[geom]]  # (n, 2, 3)
        return self._decode(step, geom, dist, adr, dim, pos, frame, offset, efc_force, efc_vel, omega)

    def read(self, data: mujoco.MjData, step: int = 0, surface: bool = False) -> ContactRecords:
        """The records of the current state of ``data`` (as state ``step``); anything logged is kept."""
        pending, self._log = self._log, []
        self.log(data, step, surface)
        try:
            return self.flush()
        finally:
            self._log = pending

    def _decode(self, step, geom, dist, adr, dim, pos, frame, offset, efc_force, efc_vel,
                omega=None) -> ContactRecords:
        fing = self.finger_of_geom[geom]  # (n, 2)
        # side 0: geom1 is the tip; side 1: geom2 is
        sel = (fing >= 0) & ~self.is_hand_not_tip[geom[:, ::-1]] & (dist <= 0.0)[:, None]
        i, side = np.nonzero(sel)  # row-major: contact order, then geom1's finger before geom2's
        seen = adr[i] >= 0
        row = np.where(seen, offset[i] + adr[i], 0)
        tangent = seen & (dim[i] >= 3)
        last = max(len(efc_vel) - 1, 0)
        fn = np.where(seen, efc_force[row] if len(efc_force) else 0.0, 0.0)
        vn = np.where(seen, efc_vel[row] if len(efc_vel) else 0.0, 0.0)
        t1 = np.where(tangent, efc_vel[np.minimum(row + 1, last)] if len(efc_vel) else 0.0, 0.0)
        t2 = np.where(tangent, efc_vel[np.minimum(row + 2, last)] if len(efc_vel) else 0.0, 0.0)
        fr = frame[i].reshape(-1, 3, 3)
        sign = np.where(side == 0, -1.0, 1.0)  # MuJoCo's velocity rows are geom2 relative to geom1
        tv = sign[:, None] * (fr[:, 1] * t1[:, None] + fr[:, 2] * t2[:, None])
        speed = np.hypot(t1, t2)
        depth = np.maximum(-dist[i], 0.0)
        other = geom[i, 1 - side]
        if omega is not None:
            # MuJoCo's contact point lies midway through the penetration; a rigid object's surface is where a
            # sunk (soft) fingertip really touches it, depth/2 from there towards the tip (-n from geom1 to
            # geom2 when the object is geom2). Moving the point by d changes the relative velocity by
            # (w_tip - w_other) x d, which is tangential: a rotating tip pressed straight in would otherwise
            # read depth/2 * |w| of slip. Tip-tip contacts (both pads soft) keep the midpoint.
            shift = (sign * 0.5 * depth * (self.finger_of_geom[other] < 0))[:, None] * fr[:, 0]
            spin = omega[i, side] - omega[i, 1 - side]
            tv = np.where(tangent[:, None], tv + np.cross(spin, shift), 0.0)
            speed = np.linalg.norm(tv, axis=1)
        return ContactRecords(
            step=step[i], finger=fing[i, side], other=other, point=pos[i], frame=fr, depth=depth,
            normal_force=fn, tangential_velocity=tv, slip_speed=speed, closing_speed=-vn)
