"""The device interfaces of a deployment: the arm, the hand, the fingertip microphones and the depth camera.

Every backend (the real rig in :mod:`vibeact.deploy.hardware`, the simulated one in :mod:`vibeact.deploy.sim`,
fakes in tests) implements these small protocols; :class:`vibeact.deploy.loop.ControlLoop` only talks to them.

Conventions: joint vectors are in ``schema.ARM_JOINTS`` (7) / ``schema.HAND_JOINTS`` (16) order, radians and
rad/s in the clone's zero convention (the MJCF joint zeros); adapters convert to their SDK's units and order.
Audio blocks are ``(n, 8)`` float32 at 48 kHz in ``schema.MICROPHONES`` channel order. Point clouds are
``(N, 3)`` float32 in the task frame (world axes, origin at the task env's ``task_origin``, metres), N the task
env's ``camera.n_points`` (256), as :class:`vibeact.envs.camera.DepthCamera` gives them in simulation.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np


@dataclass
class JointState:
    """Measured joint positions [rad] and velocities [rad/s] of one device, in schema order."""

    position: np.ndarray
    velocity: np.ndarray


@runtime_checkable
class ArmDriver(Protocol):
    """The xArm7 in joint servo mode: 7 joint position targets per control step."""

    def read(self) -> JointState:
        """Joint positions and velocities (7,) each."""

    def command(self, targets: np.ndarray) -> None:
        """Send 7 joint position targets [rad] (servo mode: only the latest target is executed)."""

    def hold(self) -> None:
        """Stop following commands and hold the current position (the watchdog's safe stop)."""

    def close(self) -> None:
        """Release the device (disconnect)."""


@runtime_checkable
class HandDriver(Protocol):
    """The LEAP hand: 16 current-limited position servos."""

    def read(self) -> JointState:
        """Joint positions and velocities (16,) each, ``schema.HAND_JOINTS`` order."""

    def command(self, targets: np.ndarray) -> None:
        """Send 16 joint position targets [rad]."""

    def set_current_limit(self, milliamps: float) -> None:
        """Limit every servo's current (the grip force) [mA]."""

    def hold(self) -> None:
        """Hold the current position (still current-limited)."""

    def torque_off(self) -> None:
        """Disable the servos' torque (the hand goes limp)."""

    def close(self) -> None:
        """Release the device."""


@dataclass
class AudioStats:
    """What a microphone source lost: driver overruns (samples dropped by the device) and reads that
    timed out (no block within the timeout)."""

    overruns: int = 0
    dropouts: int = 0
    blocks: int = 0
    samples: int = 0
    events: list[str] = field(default_factory=list)


@runtime_checkable
class MicrophoneSource(Protocol):
    """The 8 fingertip microphones at 48 kHz."""

    stats: AudioStats

    def start(self) -> None:
        """Start capturing."""

    def stop(self) -> None:
        """Stop capturing."""

    def read(self, timeout: float) -> np.ndarray | None:
        """The next block ``(n, 8)`` float32, or None when none arrived within ``timeout`` seconds (a dropout,
        counted in ``stats.dropouts``)."""


@runtime_checkable
class DepthCameraSource(Protocol):
    """The real rig's depth camera as the policy sees it: a callable returning the latest point cloud.

    ``source()`` → ``(N, 3)`` float32 task-frame points [m] (see the module docstring), the same number of points
    and the same frame as the task env's simulated camera, from the camera's latest frame (it may repeat a frame
    between two camera frames, as the env holds one for ``camera.every`` steps). It is called once per control
    step on the loop's thread and must return within a few milliseconds (grab frames on a thread of its own).
    ``deploy`` refuses the real backend without one (``--robot.camera.extrinsics`` or ``deploy(point_cloud=...)``):
    the policies observe a point cloud and a fixed simulated one would hide the object's motion from them.
    """

    def __call__(self) -> np.ndarray:
        """The latest (N, 3) task-frame points."""


__all__ = ["ArmDriver", "AudioStats", "DepthCameraSource", "HandDriver", "JointState", "MicrophoneSource"]
