"""A fixed depth camera made of MuJoCo rays: the policy's point cloud, on any CPU, without a display.

The camera casts one ray per pixel with ``mj_multiRay`` from its optical centre (``flg_static=0``: the table
and other world-fixed geoms are not seen, as a real system removes the table plane), keeps the hits inside
the task's crop box and returns a fixed number of points in the task frame. Offscreen rendering (EGL) also
works on this machine, but a 64 x 48 depth render costs ~3 ms against ~0.3 ms for 768 rays, so the env uses
rays (``benchmarks/envs.py`` prints both).

Noise of a depth sensor, drawn per episode (:meth:`DepthCamera.randomize`) or per frame:

* extrinsics jitter — the camera's position and orientation moved by a random offset each episode;
* depth noise — Gaussian noise along each ray (σ drawn per episode), per pixel and frame;
* pixel dropout — a random fraction (drawn per episode) of pixels returns nothing, per frame;
* lateral jitter — every kept point moved perpendicular to its ray (Gaussian, σ drawn per episode), per frame.

More hits than points: an even spread over the scan order (random phase); fewer: the hits, then repeats of
them (a PointNet max-pool is blind to duplicates); an empty view gives all zeros. The camera delivers a frame
every ``every`` control steps (2: 33 Hz, a depth camera's ~30 fps); the env holds the last cloud in between.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np


@dataclass(frozen=True)
class CameraConfig:
    """Where the camera stands and what it keeps (world frame, metres)."""

    pos: tuple[float, float, float] = (1.05, 0.0, 1.25)
    lookat: tuple[float, float, float] = (0.45, 0.0, 0.80)
    fovy_deg: float = 40.0
    width: int = 28
    height: int = 21
    #: Points returned per frame.
    n_points: int = 256
    #: Control steps per depth frame: 2 = 33 Hz, a depth camera's ~30 fps (the cloud is held in between).
    every: int = 2
    #: Axis-aligned crop box, relative to the task origin.
    crop_min: tuple[float, float, float] = (-0.2, -0.2, -0.02)
    crop_max: tuple[float, float, float] = (0.2, 0.2, 0.35)
    max_depth: float = 2.5


@dataclass(frozen=True)
class CameraNoise:
    """Depth-sensor randomisation (the paper's Table S.3): extrinsics jitter (uniform ±, per axis, per episode) and
    the per-episode ranges of the pixel noises, each drawn once per episode (uniform) and applied per frame."""

    pos_jitter: float = 0.05  # m
    rot_jitter: float = float(np.deg2rad(10.0))  # rad
    #: σ of the Gaussian depth noise per pixel [m].
    depth_noise: tuple[float, float] = (0.002, 0.012)
    #: Fraction of pixels masked before unprojection.
    dropout: tuple[float, float] = (0.05, 0.30)
    #: σ of the in-plane (perpendicular to the ray) Gaussian noise per kept pixel [m].
    lateral_jitter: tuple[float, float] = (0.001, 0.005)


NO_NOISE = CameraNoise(0.0, 0.0, (0.0, 0.0), (0.0, 0.0), (0.0, 0.0))


def _look_at(pos: np.ndarray, lookat: np.ndarray) -> np.ndarray:
    """Rotation (3, 3) whose columns are the camera's x (right), y (up) and z (backwards) axes in the world."""
    z = pos - lookat
    z = z / np.linalg.norm(z)
    up = np.array([0.0, 0.0, 1.0])
    x = np.cross(up, z)
    if np.linalg.norm(x) < 1e-9:
        x = np.array([0.0, 1.0, 0.0])
    x = x / np.linalg.norm(x)
    return np.stack([x, np.cross(z, x), z], axis=1)


def _small_rotation(v: np.ndarray) -> np.ndarray:
    quat = np.zeros(4)
    mujoco.mju_axisAngle2Quat(quat, v / max(np.linalg.norm(v), 1e-12), float(np.linalg.norm(v)))
    mat = np.zeros(9)
    mujoco.mju_quat2Mat(mat, quat)
    return mat.reshape(3, 3)


class DepthCamera:
    """Point clouds of a scene from a fixed (per-episode jittered) viewpoint."""

    def __init__(self, config: CameraConfig, origin: np.ndarray, noise: CameraNoise = NO_NOISE) -> None:
        self.config, self.noise = config, noise
        self.origin = np.asarray(origin, dtype=np.float64)
        c = config
        t = np.tan(np.deg2rad(c.fovy_deg) / 2.0)
        aspect = c.width / c.height
        u, v = np.meshgrid(np.linspace(-t * aspect, t * aspect, c.width), np.linspace(-t, t, c.height))
        rays = np.stack([u.ravel(), v.ravel(), -np.ones(u.size)], axis=1)
        self._rays_cam = rays / np.linalg.norm(rays, axis=1, keepdims=True)
        self.n_rays = len(self._rays_cam)
        self._geomid = np.zeros(self.n_rays, dtype=np.int32)
        self._dist = np.zeros(self.n_rays)
        # crop in the task frame (points are shifted to it before cropping)
        self._lo = np.asarray(c.crop_min, dtype=np.float64)
        self._hi = np.asarray(c.crop_max, dtype=np.float64)
        self.randomize(None)

    def randomize(self, rng: np.random.Generator | None) -> None:
        """New extrinsics for an episode (nominal ones when ``rng`` is None)."""
        pos = np.asarray(self.config.pos, dtype=np.float64)
        rot = _look_at(pos, np.asarray(self.config.lookat, dtype=np.float64))
        if rng is not None and (self.noise.pos_jitter > 0 or self.noise.rot_jitter > 0):
            pos = pos + rng.uniform(-self.noise.pos_jitter, self.noise.pos_jitter, 3)
            rot = _small_rotation(rng.uniform(-self.noise.rot_jitter, self.noise.rot_jitter, 3)) @ rot
        self.pos, self.rot = pos, rot
        nz = self.noise
        if rng is None:
            self.depth_sigma = self.dropout = self.lateral_sigma = 0.0
        else:
            self.depth_sigma = float(rng.uniform(*nz.depth_noise))
            self.dropout = float(rng.uniform(*nz.dropout))
            self.lateral_sigma = float(rng.uniform(*nz.lateral_jitter))
        self._rays_world = np.ascontiguousarray(self._rays_cam @ rot.T).reshape(-1)

    def points(self, model: mujoco.MjModel, data: mujoco.MjData, rng: np.random.Generator | None = None,
               out: np.ndarray | None = None) -> np.ndarray:
        """(n_points, 3) float32 points in the task frame (world axes, origin at the task origin)."""
        c = self.config
        mujoco.mj_multiRay(model, data, self.pos, self._rays_world, None, 0, -1, self._geomid, self._dist, None,
                           self.n_rays, c.max_depth)
        hit = self._geomid >= 0
        noisy = rng is not None
        if noisy and self.dropout > 0:
            hit &= rng.random(self.n_rays) >= self.dropout
        idx = np.flatnonzero(hit)
        n = len(idx)
        depth = self._dist[idx]
        if noisy and self.depth_sigma > 0:
            depth += rng.standard_normal(n) * self.depth_sigma
        pts = self._rays_world.reshape(-1, 3)[idx]
        pts *= depth[:, None]
        pts += self.pos - self.origin
        if noisy and self.lateral_sigma > 0:
            pts += rng.standard_normal((n, 2)) @ (self.lateral_sigma * self.rot[:, :2].T)
        pts = pts[((pts >= self._lo) & (pts <= self._hi)).all(axis=1)]
        return fit_points(pts, c.n_points, out, rng)


def fit_points(pts: np.ndarray, n_points: int, out: np.ndarray | None = None,
               rng: np.random.Generator | None = None) -> np.ndarray:
    """Cropped hits in scan order → exactly ``n_points`` float32 points (the real camera uses it too)."""
    if out is None:
        out = np.zeros((n_points, 3), dtype=np.float32)
    n = len(pts)
    if n == 0:
        out[:] = 0.0
    elif n >= n_points:
        # an even spread over the image (rays are in scan order), with a random phase when noisy
        start = int(rng.integers(0, n)) if rng is not None else 0
        out[:] = pts[(start + (np.arange(n_points) * n) // n_points) % n]
    else:
        out[:n] = pts
        out[n:] = pts[np.arange(n_points - n) % n]
    return out
