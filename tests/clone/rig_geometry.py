"""Geometry helpers for the clone's truth tests: place a plate against a fingertip from a given side."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np

from vibeact.clone.scene import ObjectPlacement, RigConfig, build_scene

PLATE_XML = """<mujoco><worldbody><body name="{name}">
  <geom name="{name}" type="box" size="0.006 0.006 0.003" mass="0.05" friction="0.8 0.005 0.0001"/>
</body></worldbody></mujoco>
"""
FAR = np.array([2.0, 2.0, 0.2])  # parking place of unused objects, away from robot and table


def plate_asset(tmp: Path, name: str) -> Path:
    path = tmp / f"{name}.xml"
    path.write_text(PLATE_XML.format(name=name))
    return path


def unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v)


def quat_z_to(d: np.ndarray) -> np.ndarray:
    q = np.zeros(4)
    mujoco.mju_quatZ2Vec(q, np.asarray(d, dtype=np.float64))
    return q


class Rig:
    """A scene with two plates and the robot held at its home pose."""

    def __init__(self, tmp: Path):
        self.scene = build_scene(RigConfig(), [ObjectPlacement("plate", asset=plate_asset(tmp, "plate")),
                                               ObjectPlacement("plate2", asset=plate_asset(tmp, "plate2"))])
        self.model = self.scene.model
        self.data = mujoco.MjData(self.model)
        self.q = self.scene.home_q.copy()
        self.zero = np.zeros_like(self.q)
        self.poses = {"plate": np.r_[FAR, 1, 0, 0, 0], "plate2": np.r_[FAR + 0.5, 1, 0, 0, 0]}
        self.forward()
        g = self.scene.fingertip_geoms["index"][0]
        self.tip_geom = g
        self.tip_center = self.data.geom_xpos[g].copy()
        body = self.model.geom_bodyid[g]
        self.distal = unit(self.data.geom_xpos[g] - self.data.xpos[self.model.body_parentid[body]])

    def forward(self, poses=None):
        self.scene.set_frame(self.data, self.q, self.zero, {**self.poses, **(poses or {})})
        mujoco.mj_forward(self.model, self.data)

    def touching(self, name):
        """Hand geoms touching object ``name`` (dist <= 0)."""
        obj = set(self.scene.objects[name].geom_ids.tolist())
        hand = set(self.scene.hand_geoms.tolist())
        out = set()
        for i in range(self.data.ncon):
            c = self.data.contact[i]
            a, b = int(c.geom[0]), int(c.geom[1])
            if c.dist <= 0 and (a in obj and b in hand or b in obj and a in hand):
                out.add(b if a in obj else a)
        return out

    def plate_pose(self, d, s):
        return np.r_[self.tip_center + d * s, quat_z_to(d)]

    def contact_distance(self, name, d):
        """Largest offset along ``d`` at which plate ``name`` touches the index tip, found by bisection."""
        lo, hi = 0.0, 0.08  # touching at lo (inside the tip), free at hi
        self.forward({name: self.plate_pose(d, hi)})
        assert not self.touching(name)
        for _ in range(40):
            mid = (lo + hi) / 2
            self.forward({name: self.plate_pose(d, mid)})
            if self.touching(name):
                lo = mid
            else:
                hi = mid
        return lo

    def side_only_index(self, name, candidates):
        """The first direction from which the plate, pressed 1 mm in, touches the index tip and nothing else."""
        for d in candidates:
            d = unit(d)
            s = self.contact_distance(name, d)
            self.forward({name: self.plate_pose(d, s - 0.001)})
            if self.touching(name) == {self.tip_geom}:
                return d, s
        raise AssertionError("no side of the index tip is free")
