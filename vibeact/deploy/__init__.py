"""Deployment: the 1000/15 Hz control loop with the tactile estimator in it, on the simulated or the real rig.

* :mod:`~vibeact.deploy.interfaces` — ``ArmDriver``, ``HandDriver``, ``MicrophoneSource``, ``DepthCameraSource``;
* :mod:`~vibeact.deploy.hardware` — xArm7 (xarm-python-sdk), LEAP hand (dynamixel-sdk), sounddevice microphones;
* :mod:`~vibeact.deploy.sim` — the same interfaces over a gymnasium task env, audio synthesised live;
* :mod:`~vibeact.deploy.safety` — joint limits, step / velocity caps, workspace box, watchdog;
* :mod:`~vibeact.deploy.loop` — :class:`ControlLoop`;
* :mod:`~vibeact.deploy.record` — ``--record``: the run as a raw recording folder, then ingested;
* :mod:`~vibeact.deploy.runtime` — :func:`deploy`.

Nothing here imports an SDK, the viewer or a task module at import time (the observation builder
:mod:`vibeact.envs.observation` brings in the envs package and its base only).
"""

from vibeact.deploy.interfaces import ArmDriver, AudioStats, DepthCameraSource, HandDriver, JointState, MicrophoneSource
from vibeact.deploy.loop import ControlLoop, ObservationSpec
from vibeact.deploy.runtime import DeployConfig, DeploySummary, RealConfig, RecordConfig, deploy
from vibeact.deploy.safety import SafetyConfig, SafetyLayer, Watchdog

__all__ = ["ArmDriver", "AudioStats", "ControlLoop", "DepthCameraSource", "DeployConfig", "DeploySummary", "HandDriver",
           "JointState", "MicrophoneSource", "ObservationSpec", "RealConfig", "RecordConfig", "SafetyConfig",
           "SafetyLayer", "Watchdog", "deploy"]
