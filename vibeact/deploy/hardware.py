"""Adapters of the real rig: the xArm7 (xarm-python-sdk), the LEAP hand (dynamixel-sdk), the fingertip
microphones (sounddevice) and the Intel RealSense depth camera (pyrealsense2).

Each SDK is imported when an adapter is made, never at module import: install them with the ``vibeact[real]``
extra (``pip install 'vibeact[real]'``: xarm-python-sdk, dynamixel-sdk, sounddevice, pyrealsense2).

xArm7 (:class:`XArmDriver`)
    ``xarm.wrapper.XArmAPI(ip, is_radian=True)``; joint **servo mode**: ``clean_error``, ``motion_enable(True)``,
    ``set_mode(1)``, ``set_state(0)``; each command is ``set_servo_angle_j(angles, is_radian=True)`` (only the
    latest target is executed); state from ``get_joint_states(is_radian=True)`` (position, velocity, effort;
    firmware >= 1.9), else ``get_servo_angle(is_radian=True)`` with velocities from successive readings.
    ``hold`` re-sends the measured position; ``close`` disconnects.
LEAP hand (:class:`LeapHandDriver`)
    As the LEAP hand's own API (``leap_hand_utils`` / ``DynamixelClient``) does it: Dynamixel protocol 2.0 at
    4 Mbaud, motor ids 0–15, **current-based position control** (operating mode 5, address 11) with LEAP's
    position gains P 600 / I 0 / D 200 (addresses 84 / 82 / 80), the side (ab/adduction) motors 0, 4 and 8 at
    0.75 × P and 0.75 × D (450 / 150), and a goal current (address 102) as the current limit (350, in the units
    LEAP writes: ~1 mA on its XC330s; LEAP's value for its own power supply); goal positions by
    ``GroupSyncWrite`` (address 116, 4 bytes); present velocity and position by one ``GroupSyncRead``
    (addresses 128 and 132, 8 bytes). Start-up as LEAP's: torque off, mode and gains, current limit, then the
    **present positions are read and written as the goal positions** (one sync write) before the torque is
    enabled, so the servos hold where they are instead of jumping to a stale goal.
    Units: 4096 ticks per turn, velocity 0.229 rpm per unit. LEAP's zero convention is the clone's plus π
    (LEAP's flat hand is 180°): ``q_leap = q + π``. LEAP's motor order differs from ``schema.HAND_JOINTS``:
    ``<finger>_mcp`` is motor 1/5/9 and ``<finger>_rot`` motor 0/4/8 (:data:`LEAP_MOTOR_OF_JOINT`, the map of
    :mod:`vibeact.clone.scene`'s docstring).
Microphones (:class:`SoundDeviceMicrophones`)
    ``sounddevice.InputStream`` with 8 channels at 48 kHz, float32, 720-sample blocks (one control period),
    device by name or index; the callback copies each block into a bounded queue (a full queue drops its
    oldest block and counts it), the stream's ``input_overflow`` flags are counted as overruns.
Depth camera (:class:`RealSenseDepthCamera`)
    ``pyrealsense2.pipeline`` with one z16 depth stream; every ``stride``-th pixel is deprojected with the depth
    stream's pinhole intrinsics (D400 depth streams carry no distortion; one that does is refused), moved into
    the world by the calibrated extrinsics, shifted to the task frame, cleared of the table plane (the simulated
    camera does not see it) and cropped and resampled to the env camera's box and point count. Frames are
    grabbed on a thread of its own; a call returns the latest cloud.
"""

from __future__ import annotations

import contextlib
import importlib
import json
import math
import queue
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vibeact import schema
from vibeact.clone.scene import TABLE_TOP_Z
from vibeact.deploy.interfaces import AudioStats, JointState
from vibeact.envs.camera import fit_points
from vibeact.errors import VibeactDataError

REAL_EXTRA_HINT = "install the real-robot extra: pip install 'vibeact[real]'"

#: LEAP motor id of each ``schema.HAND_JOINTS`` entry (index, middle, ring: mcp, rot, pip, dip; thumb cmc..ipl).
LEAP_MOTOR_OF_JOINT: tuple[int, ...] = (1, 0, 2, 3, 5, 4, 6, 7, 9, 8, 10, 11, 12, 13, 14, 15)
#: Position of each LEAP motor id 0..15 in ``schema.HAND_JOINTS``.
JOINT_OF_LEAP_MOTOR: tuple[int, ...] = tuple(LEAP_MOTOR_OF_JOINT.index(m) for m in range(16))
LEAP_IDS: tuple[int, ...] = tuple(range(16))
#: LEAP's own position gains (leap_hand_utils / the LEAP API's defaults) and its current limit.
LEAP_KP, LEAP_KI, LEAP_KD = 600, 0, 200
#: The side (ab/adduction) motors of index, middle and ring get 0.75 × P and 0.75 × D, as in LEAP's API.
LEAP_SIDE_MOTORS: tuple[int, ...] = (0, 4, 8)
LEAP_SIDE_GAIN_SCALE = 0.75
LEAP_CURRENT_LIMIT = 350.0

# Dynamixel X-series control table (protocol 2.0)
ADDR_OPERATING_MODE = 11
ADDR_TORQUE_ENABLE = 64
ADDR_POSITION_D = 80
ADDR_POSITION_I = 82
ADDR_POSITION_P = 84
ADDR_GOAL_CURRENT = 102
ADDR_GOAL_POSITION = 116
ADDR_PRESENT_VELOCITY = 128
ADDR_PRESENT_POSITION = 132
CURRENT_BASED_POSITION_MODE = 5
TICKS_PER_RAD = 4096 / (2 * math.pi)
RAD_S_PER_VEL_UNIT = 0.229 * 2 * math.pi / 60.0


def _sdk(module: str, what: str):
    try:
        return importlib.import_module(module)
    except ImportError as e:
        raise ImportError(f"{what} needs the Python module {module!r}, which is not installed; {REAL_EXTRA_HINT}"
                          ) from e


def leap_from_joints(q: np.ndarray) -> np.ndarray:
    """Hand joint positions (16,) in ``schema.HAND_JOINTS`` order (clone zeros) → LEAP motor order and zeros."""
    q = np.asarray(q, dtype=np.float64).reshape(schema.NUM_HAND_JOINTS)
    out = np.empty(16)
    out[list(LEAP_MOTOR_OF_JOINT)] = q
    return out + math.pi


def joints_from_leap(q_leap: np.ndarray, *, offset: bool = True) -> np.ndarray:
    """LEAP motor positions (16,) by id → ``schema.HAND_JOINTS`` order (minus π with ``offset``)."""
    q_leap = np.asarray(q_leap, dtype=np.float64).reshape(16)
    q = q_leap[list(LEAP_MOTOR_OF_JOINT)]
    return q - math.pi if offset else q


# ── xArm7 ─────────────────────────────────────────────────────────────────────────────────────────────


class XArmDriver:
    """:class:`~vibeact.deploy.interfaces.ArmDriver` of a UFactory xArm7 in joint servo mode."""

    def __init__(self, ip: str, *, check_code: bool = True) -> None:
        wrapper = _sdk("xarm.wrapper", "the xArm7 driver")
        self.address = ip
        self.api = wrapper.XArmAPI(ip, is_radian=True)
        self.check_code = check_code
        self._prev: tuple[float, np.ndarray] | None = None
        self._call("clean_error")
        self._call("clean_warn")
        self._call("motion_enable", True)
        self._call("set_mode", 1)  # servo mode: set_servo_angle_j executes only the latest target
        self._call("set_state", 0)  # ready

    def _call(self, name: str, *args, **kwargs):
        ret = getattr(self.api, name)(*args, **kwargs)
        code = ret[0] if isinstance(ret, tuple) else ret
        if self.check_code and isinstance(code, int) and code != 0:
            raise RuntimeError(f"xArm at {self.address}: {name}{args}: SDK returned code {code} (see the xArm API "
                               "code documentation)")
        return ret

    def read(self) -> JointState:
        code, states = self.api.get_joint_states(is_radian=True)
        if code == 0 and states is not None:
            pos, vel = np.asarray(states[0][:7], dtype=np.float64), np.asarray(states[1][:7], dtype=np.float64)
            return JointState(pos, vel)
        code, angles = self.api.get_servo_angle(is_radian=True)
        if code != 0:
            raise RuntimeError(f"xArm at {self.address}: get_servo_angle: SDK returned code {code}")
        pos = np.asarray(angles[:7], dtype=np.float64)
        now = time.perf_counter()
        vel = np.zeros(7) if self._prev is None else (pos - self._prev[1]) / max(now - self._prev[0], 1e-6)
        self._prev = (now, pos)
        return JointState(pos, vel)

    def command(self, targets: np.ndarray) -> None:
        q = np.asarray(targets, dtype=np.float64).reshape(schema.NUM_ARM_JOINTS)
        self._call("set_servo_angle_j", [float(v) for v in q], is_radian=True)

    def hold(self) -> None:
        self.command(self.read().position)

    def close(self) -> None:
        self.api.disconnect()


# ── LEAP hand ─────────────────────────────────────────────────────────────────────────────────────────


class LeapHandDriver:
    """:class:`~vibeact.deploy.interfaces.HandDriver` of a LEAP hand (16 Dynamixels, current-based position)."""

    def __init__(self, port: str = "/dev/ttyUSB0", *, baudrate: int = 4_000_000,
                 current_limit_ma: float = LEAP_CURRENT_LIMIT, kp: int = LEAP_KP, ki: int = LEAP_KI, kd: int = LEAP_KD,
                 protocol: float = 2.0) -> None:
        sdk = _sdk("dynamixel_sdk", "the LEAP hand driver")
        self.sdk = sdk
        self.address = port
        self.port = sdk.PortHandler(port)
        self.packet = sdk.PacketHandler(protocol)
        if not self.port.openPort():
            raise RuntimeError(f"LEAP hand: cannot open the serial port {port!r}")
        if not self.port.setBaudRate(baudrate):
            raise RuntimeError(f"LEAP hand: cannot set the baud rate {baudrate} on {port!r}")
        self.writer = sdk.GroupSyncWrite(self.port, self.packet, ADDR_GOAL_POSITION, 4)
        self.reader = sdk.GroupSyncRead(self.port, self.packet, ADDR_PRESENT_VELOCITY, 8)
        for m in LEAP_IDS:
            self.reader.addParam(m)
        self._write_all(ADDR_TORQUE_ENABLE, 1, 0)  # the mode can only change with torque off
        self._write_all(ADDR_OPERATING_MODE, 1, CURRENT_BASED_POSITION_MODE)
        side = LEAP_SIDE_GAIN_SCALE
        self._write_each(ADDR_POSITION_P, 2, {m: kp * side if m in LEAP_SIDE_MOTORS else kp for m in LEAP_IDS})
        self._write_all(ADDR_POSITION_I, 2, ki)
        self._write_each(ADDR_POSITION_D, 2, {m: kd * side if m in LEAP_SIDE_MOTORS else kd for m in LEAP_IDS})
        self.set_current_limit(current_limit_ma)
        self.last_position: np.ndarray | None = None
        self.command(self.read().position)  # goal = present position, before the torque goes on
        self._write_all(ADDR_TORQUE_ENABLE, 1, 1)

    def _write_all(self, address: int, size: int, value: int) -> None:
        self._write_each(address, size, {m: value for m in LEAP_IDS})

    def _write_each(self, address: int, size: int, values: dict[int, float]) -> None:
        fn = {1: self.packet.write1ByteTxRx, 2: self.packet.write2ByteTxRx, 4: self.packet.write4ByteTxRx}[size]
        for m, value in values.items():
            v = int(round(value))
            result, error = fn(self.port, m, address, v)
            if result != getattr(self.sdk, "COMM_SUCCESS", 0) or error:
                raise RuntimeError(f"LEAP hand on {self.address}, motor {m}: write of {v} to address {address} "
                                   f"failed: {self.packet.getTxRxResult(result)} {self.packet.getRxPacketError(error)}")

    def set_current_limit(self, milliamps: float) -> None:
        # goal current unit of the XC330 / XM430: ~1 mA (2.69 mA on XM430, 1 mA XC330); LEAP writes mA directly
        self._write_all(ADDR_GOAL_CURRENT, 2, int(round(milliamps)))
        self.current_limit_ma = float(milliamps)

    @staticmethod
    def _signed(v: int) -> int:
        return v - (1 << 32) if v >= 1 << 31 else v

    def read(self) -> JointState:
        result = self.reader.txRxPacket()
        if result != getattr(self.sdk, "COMM_SUCCESS", 0):
            raise RuntimeError(f"LEAP hand on {self.address}: sync read failed: {self.packet.getTxRxResult(result)}")
        pos = np.empty(16)
        vel = np.empty(16)
        for m in LEAP_IDS:
            if not self.reader.isAvailable(m, ADDR_PRESENT_VELOCITY, 8):
                raise RuntimeError(f"LEAP hand on {self.address}, motor {m}: no present position / velocity in the "
                                   "sync read")
            vel[m] = self._signed(self.reader.getData(m, ADDR_PRESENT_VELOCITY, 4)) * RAD_S_PER_VEL_UNIT
            pos[m] = self._signed(self.reader.getData(m, ADDR_PRESENT_POSITION, 4)) / TICKS_PER_RAD
        q = joints_from_leap(pos)
        self.last_position = q
        return JointState(q, joints_from_leap(vel, offset=False))

    def command(self, targets: np.ndarray) -> None:
        leap = leap_from_joints(targets)
        for m in LEAP_IDS:
            ticks = int(round(leap[m] * TICKS_PER_RAD))
            data = list(int(ticks & 0xFFFFFFFF).to_bytes(4, "little"))
            if not self.writer.addParam(m, data):
                self.writer.changeParam(m, data)
        result = self.writer.txPacket()
        if result != getattr(self.sdk, "COMM_SUCCESS", 0):
            raise RuntimeError(f"LEAP hand on {self.address}: sync write of goal positions failed: "
                               f"{self.packet.getTxRxResult(result)}")

    def hold(self) -> None:
        self.command(self.read().position)

    def torque_off(self) -> None:
        self._write_all(ADDR_TORQUE_ENABLE, 1, 0)

    def close(self) -> None:
        self.port.closePort()


# ── microphones ───────────────────────────────────────────────────────────────────────────────────────


class SoundDeviceMicrophones:
    """:class:`~vibeact.deploy.interfaces.MicrophoneSource` over a ``sounddevice.InputStream`` (8 ch, 48 kHz)."""

    def __init__(self, device: int | str | None = None, *, blocksize: int = 720, latency: str | float = "low",
                 queue_blocks: int = 64) -> None:
        self.sd = _sdk("sounddevice", "the microphone source")
        self.device = device
        info = self.sd.query_devices(device, "input")
        if int(info["max_input_channels"]) < schema.NUM_MICROPHONES:
            raise RuntimeError(f"audio device {device!r} ({info['name']}) has {info['max_input_channels']} input "
                               f"channels: expected at least {schema.NUM_MICROPHONES}")
        self.blocksize = int(blocksize)
        self.latency = latency
        self.queue: queue.Queue[np.ndarray] = queue.Queue(maxsize=queue_blocks)
        self.stats = AudioStats()
        self.stream = None

    def _callback(self, indata, frames, time_info, status) -> None:
        if status and getattr(status, "input_overflow", False):
            self.stats.overruns += 1
        block = np.array(indata[:, : schema.NUM_MICROPHONES], dtype=np.float32, copy=True)
        try:
            self.queue.put_nowait(block)
        except queue.Full:  # the loop is not reading: drop the oldest block
            with contextlib.suppress(queue.Empty):
                self.queue.get_nowait()
            self.stats.overruns += 1
            self.queue.put_nowait(block)

    def start(self) -> None:
        if self.stream is None:
            self.stream = self.sd.InputStream(samplerate=schema.AUDIO_SAMPLE_RATE, blocksize=self.blocksize,
                                              device=self.device, channels=schema.NUM_MICROPHONES, dtype="float32",
                                              latency=self.latency, callback=self._callback)
        self.stream.start()

    def stop(self) -> None:
        if self.stream is not None:
            self.stream.stop()
            self.stream.close()
            self.stream = None

    def read(self, timeout: float) -> np.ndarray | None:
        try:
            block = self.queue.get(timeout=timeout) if timeout > 0 else self.queue.get_nowait()
        except queue.Empty:
            if timeout > 0:
                self.stats.dropouts += 1
            return None
        self.stats.blocks += 1
        self.stats.samples += len(block)
        return block


# ── depth camera ──────────────────────────────────────────────────────────────────────────────────────


@dataclass
class RealSenseConfig:
    """The RealSense depth camera (``--robot.camera.*``)."""

    #: Calibration JSON: ``{"T_world_camera": 4x4}``, the depth stream's optical frame (x right, y down, z forward,
    #: metres) in the clone's world frame. None: no camera (deploy refuses the real backend without one).
    extrinsics: Path | None = None
    #: Device serial number (None: the first camera found).
    serial: str | None = None
    width: int = 640
    height: int = 480
    fps: int = 30
    #: Keep every k-th pixel in each direction (640 x 480 at 4: 19,200 rays for the env's 256 points).
    stride: int = 4
    min_depth: float = 0.1
    #: The simulated camera's ray length (``CameraConfig.max_depth``).
    max_depth: float = 2.5
    #: Points less than this above the table top are the table [m]: the simulated camera does not see static
    #: geoms, so the real cloud drops the table plane; 5 mm is above a D400's ~2 mm depth noise at 1 m.
    table_margin: float = 0.005
    #: Longest wait for the first frame [s].
    first_frame_timeout: float = 5.0

    def __post_init__(self) -> None:
        for name in ("width", "height", "fps", "stride"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"robot.camera.{name} {getattr(self, name)}: expected >= 1")
        if not 0 <= self.min_depth < self.max_depth:
            raise ValueError(f"robot.camera depth range [{self.min_depth}, {self.max_depth}]: expected "
                             "0 <= min_depth < max_depth")
        if self.extrinsics is not None and not Path(self.extrinsics).is_file():
            raise FileNotFoundError(f"{self.extrinsics}: no calibration file here (robot.camera.extrinsics, a JSON "
                                    'file {"T_world_camera": 4x4})')


def load_extrinsics(path: str | Path) -> np.ndarray:
    """The 4 x 4 camera-to-world transform of a calibration file (a rigid transform, else refused)."""
    path = Path(path)
    try:
        T = np.asarray(json.loads(path.read_text())["T_world_camera"], dtype=np.float64)
    except (OSError, json.JSONDecodeError, KeyError, TypeError, ValueError) as exc:
        raise VibeactDataError(f"unreadable calibration ({exc!r})", file=path, field="T_world_camera",
                               expected="a 4x4 list of numbers") from exc
    if T.shape != (4, 4) or not np.allclose(T[3], [0, 0, 0, 1]):
        raise VibeactDataError("not a homogeneous transform", file=path, field="T_world_camera",
                               expected="4x4 with last row [0, 0, 0, 1]", found=str(T.shape))
    R = T[:3, :3]
    if not np.allclose(R.T @ R, np.eye(3), atol=1e-3) or np.linalg.det(R) < 0:
        raise VibeactDataError("rotation part is not a rotation", file=path, field="T_world_camera",
                               expected="orthonormal, det +1", found=f"det {np.linalg.det(R):.4f}")
    return T


class RealSenseDepthCamera:
    """:class:`~vibeact.deploy.interfaces.DepthCameraSource` of an Intel RealSense depth camera.

    Parameters
    ----------
    config
        Stream settings (the extrinsics file is read by :meth:`for_env`).
    T_world_camera
        Camera optical frame → world (4 x 4, metres).
    origin
        The task origin in the world (the env's ``task_origin``).
    crop_min, crop_max, n_points
        The env camera's crop box (task frame) and point count.
    """

    def __init__(self, config: RealSenseConfig, T_world_camera: np.ndarray, origin, crop_min, crop_max,
                 n_points: int, *, table_z: float = TABLE_TOP_Z) -> None:
        self.rs = _sdk("pyrealsense2", "the RealSense depth camera")
        self.config = config
        self.address = config.serial or "first RealSense"
        self.T = np.asarray(T_world_camera, dtype=np.float64)
        self.origin = np.asarray(origin, dtype=np.float64)
        self.lo, self.hi = np.asarray(crop_min, dtype=np.float64), np.asarray(crop_max, dtype=np.float64)
        self.n_points = int(n_points)
        self.floor = table_z + config.table_margin - self.origin[2]  # task-frame height of the table plane's top
        self.pipeline = None
        self.depth_scale = 0.0
        self._rays: np.ndarray | None = None
        self._latest: np.ndarray | None = None
        self._error: BaseException | None = None
        self._ready = threading.Event()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.frames = 0

    @classmethod
    def for_env(cls, config: RealSenseConfig, env) -> RealSenseDepthCamera:
        """The camera that stands in for ``env``'s simulated one (its box, point count and task origin)."""
        if config.extrinsics is None:
            raise ValueError("robot.camera.extrinsics is not set: the camera's calibrated pose is needed")
        cam = env.cam.config
        return cls(config, load_extrinsics(config.extrinsics), env.task_origin, cam.crop_min, cam.crop_max,
                   cam.n_points)

    def start(self) -> None:
        """Open the stream, read its intrinsics and depth scale, and start grabbing frames."""
        rs, c = self.rs, self.config
        rs_config = rs.config()
        if c.serial:
            rs_config.enable_device(c.serial)
        rs_config.enable_stream(rs.stream.depth, c.width, c.height, rs.format.z16, c.fps)
        self.pipeline = rs.pipeline()
        profile = self.pipeline.start(rs_config)
        self.depth_scale = float(profile.get_device().first_depth_sensor().get_depth_scale())
        intr = profile.get_stream(rs.stream.depth).as_video_stream_profile().get_intrinsics()
        if any(abs(float(k)) > 1e-9 for k in getattr(intr, "coeffs", ())):
            raise RuntimeError(f"RealSense {self.address}: the depth stream has distortion coefficients "
                               f"{list(intr.coeffs)}; only undistorted depth streams (D400) are supported")
        self.set_intrinsics(intr.width, intr.height, intr.fx, intr.fy, intr.ppx, intr.ppy)
        self._thread = threading.Thread(target=self._run, name="realsense", daemon=True)
        self._thread.start()

    def set_intrinsics(self, width: int, height: int, fx: float, fy: float, ppx: float, ppy: float) -> None:
        """Pixel rays (z = 1) of the kept pixels in scan order."""
        k = self.config.stride
        v, u = np.mgrid[0:height:k, 0:width:k]
        self._rays = np.stack([(u - ppx) / fx, (v - ppy) / fy, np.ones(u.shape)], axis=-1).reshape(-1, 3)

    def points_from_depth(self, depth: np.ndarray) -> np.ndarray:
        """A raw z16 depth image (height, width) → the (n_points, 3) float32 task-frame cloud."""
        c = self.config
        z = depth[:: c.stride, :: c.stride].reshape(-1).astype(np.float64) * self.depth_scale
        keep = (z > c.min_depth) & (z < c.max_depth)
        cam = self._rays[keep] * z[keep, None]
        pts = cam @ self.T[:3, :3].T + (self.T[:3, 3] - self.origin)
        pts = pts[(pts[:, 2] > self.floor) & ((pts >= self.lo) & (pts <= self.hi)).all(axis=1)]
        return fit_points(pts, self.n_points)

    def poll(self, timeout_ms: int = 1000) -> np.ndarray:
        """Wait for the next frame and make it the latest cloud."""
        frame = self.pipeline.wait_for_frames(timeout_ms).get_depth_frame()
        cloud = self.points_from_depth(np.asanyarray(frame.get_data()))
        self._latest = cloud  # one reference assignment: the loop's thread never sees a half-made cloud
        self.frames += 1
        self._ready.set()
        return cloud

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                self.poll()
            except Exception as e:  # handed to the control loop's thread at its next call
                self._error = e
                self._ready.set()
                return

    def __call__(self) -> np.ndarray:
        if self._error is not None:
            raise RuntimeError(f"RealSense {self.address}: frame grabbing failed: {self._error!r}") from self._error
        if self._latest is None and not self._ready.wait(self.config.first_frame_timeout):
            raise RuntimeError(f"RealSense {self.address}: no depth frame within {self.config.first_frame_timeout} s")
        if self._latest is None:
            raise RuntimeError(f"RealSense {self.address}: frame grabbing failed: {self._error!r}") from self._error
        return self._latest

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        if self.pipeline is not None:
            self.pipeline.stop()
            self.pipeline = None


__all__ = ["JOINT_OF_LEAP_MOTOR", "LEAP_MOTOR_OF_JOINT", "LeapHandDriver", "RealSenseConfig", "RealSenseDepthCamera",
           "SoundDeviceMicrophones", "XArmDriver", "joints_from_leap", "leap_from_joints", "load_extrinsics"]
