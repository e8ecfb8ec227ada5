"""``deploy()``'s checks and the real backend's device handling (fake drivers, no SDK)."""

from __future__ import annotations

import json
import zipfile

import numpy as np
import pytest

from vibeact import schema
from vibeact.deploy import hardware, runtime
from vibeact.deploy.interfaces import AudioStats, JointState
from vibeact.deploy.runtime import DeployConfig, deploy, release_devices
from vibeact.envs.touch import TableTouchEnv
from vibeact.policy.ppo import META_NAME

NA = schema.NUM_ARM_JOINTS
REAL = DeployConfig(backend="real", tactile_source="none", progress=False)
REAL_ESTIMATED = DeployConfig(backend="real", tactile_source="estimated", progress=False)


def cloud():
    return np.zeros((256, 3), np.float32)


def policy_zip(path, **ppo_config):
    with zipfile.ZipFile(path, "w") as zf:
        zf.writestr(META_NAME, json.dumps({"ppo_config": ppo_config}))
    return path


def test_the_policy_zip_gives_the_variant_and_refuses_contradictions(tmp_path, monkeypatch):
    path = policy_zip(tmp_path / "peg.zip", task="peg_in_hole", tactile="onset")
    with pytest.raises(ValueError, match=r"peg\.zip.*ppo_config\.task.*'cube_rotation'"):
        deploy(DeployConfig(str(path), task="cube_rotation", tactile_source="none", progress=False))
    with pytest.raises(ValueError, match=r"peg\.zip.*ppo_config\.tactile.*'full'"):
        deploy(DeployConfig(str(path), variant="full", tactile_source="none", progress=False))
    # no task / variant given: taken from the zip (the model itself is stubbed: the zip holds metadata only)
    monkeypatch.setattr(runtime, "_load_policy", lambda p: (lambda obs: np.zeros(16)))
    only_variant = policy_zip(tmp_path / "touch.zip", tactile="onset")
    s = deploy(DeployConfig(str(only_variant), tactile_source="none", progress=False),
               env=TableTouchEnv(tactile="onset", episode_steps=3))
    assert s.variant == "onset"
    with pytest.raises(ValueError, match="the env observes tactile variant 'full', the policy 'onset'"):
        deploy(DeployConfig(str(only_variant), tactile_source="none", progress=False),
               env=TableTouchEnv(episode_steps=3))


def test_estimated_tactile_refuses_dense_variants_and_double_smoothing():
    with pytest.raises(ValueError, match="no contact output"):
        deploy(DeployConfig(tactile_source="estimated", variant="dense", progress=False),
               env=TableTouchEnv(tactile="dense"))
    with pytest.raises(ValueError, match="smooth the slip speed twice"):
        deploy(DeployConfig(tactile_source="estimated", variant="dense+smoother", smoother=True, progress=False),
               env=TableTouchEnv(tactile="dense+smoother"))


def test_real_backend_refuses_a_random_estimator_and_a_missing_depth_camera():
    env = TableTouchEnv(episode_steps=3)
    with pytest.raises(ValueError, match="trained estimator checkpoint"):
        deploy(REAL_ESTIMATED, env=env, point_cloud=cloud)
    with pytest.raises(ValueError, match="depth camera.*DepthCameraSource"):
        deploy(REAL, env=env)


class FakeDevice:
    log: list = []

    def __init__(self, name, n, fail=()):
        self.name, self.n, self.fail = name, n, set(fail)
        self.address = name
        self.q = None

    def _do(self, what):
        FakeDevice.log.append((what, self.name))
        if what in self.fail:
            raise RuntimeError(f"{self.name} {what} failed")

    def read(self):
        if self.q is None:
            self.q = FAKE_Q[:NA].copy() if self.n == NA else FAKE_Q[NA:].copy()
        return JointState(self.q.copy(), np.zeros(self.n))

    def command(self, t):
        self.q = np.asarray(t, dtype=float).copy()

    def hold(self):
        self._do("hold")

    def close(self):
        self._do("close")


class FakeMic:
    def __init__(self, device=None):
        self.stats = AudioStats()
        self.k = 0

    def start(self):
        pass

    def stop(self):
        pass

    def read(self, timeout):
        self.k += 1
        return np.zeros((720, 8), np.float32) if self.k % 2 else None


FAKE_Q = np.zeros(schema.NUM_JOINTS)


@pytest.fixture()
def touch_env():
    env = TableTouchEnv(tactile="none", episode_steps=2)
    env.reset(seed=0)
    FAKE_Q[:] = env.q()
    FakeDevice.log = []
    return env


def patch_devices(monkeypatch, arm_fail=(), hand_fail=(), hand_ctor_fails=False):
    monkeypatch.setattr(hardware, "XArmDriver", lambda ip: FakeDevice("arm", NA, arm_fail))

    def hand(port, current_limit_ma=350.0):
        if hand_ctor_fails:
            raise RuntimeError("LEAP hand: cannot open the serial port '/dev/ttyNONE'")
        return FakeDevice("hand", schema.NUM_HAND_JOINTS, hand_fail)

    monkeypatch.setattr(hardware, "LeapHandDriver", hand)
    monkeypatch.setattr(hardware, "SoundDeviceMicrophones", FakeMic)


def test_a_failing_arm_hold_still_holds_and_closes_the_hand(monkeypatch, touch_env):
    patch_devices(monkeypatch, arm_fail=("hold",))
    with pytest.raises(RuntimeError, match=r"hold\(\) of FakeDevice\(arm\) failed"):
        deploy(REAL, env=touch_env, point_cloud=cloud)
    assert FakeDevice.log == [("hold", "arm"), ("close", "arm"), ("hold", "hand"), ("close", "hand")]


def test_a_failing_hand_constructor_releases_the_arm(monkeypatch, touch_env):
    patch_devices(monkeypatch, hand_ctor_fails=True)
    with pytest.raises(RuntimeError, match="ttyNONE"):
        deploy(REAL, env=touch_env, point_cloud=cloud)
    assert FakeDevice.log == [("hold", "arm"), ("close", "arm")]


def test_release_collects_every_failure():
    FakeDevice.log = []
    devs = [FakeDevice("arm", NA, ("hold", "close")), FakeDevice("hand", 16, ("close",))]
    with pytest.raises(RuntimeError) as info:
        release_devices(devs)
    msg = str(info.value)
    assert "hold() of FakeDevice(arm)" in msg and "close() of FakeDevice(arm)" in msg
    assert "close() of FakeDevice(hand)" in msg
    assert FakeDevice.log == [("hold", "arm"), ("close", "arm"), ("hold", "hand"), ("close", "hand")]
    with pytest.warns(RuntimeWarning, match="releasing the real rig"):
        assert len(release_devices(devs, raise_errors=False)) == 3


# ── the RealSense depth camera, against a fake pyrealsense2 ──────────────────────────────────────────────

W, H, F, PP = 64, 48, 120.0, (31.5, 23.5)
CAM_HEIGHT, CUBE, SCALE = 0.6, 0.05, 0.001  # camera 0.6 m above the task origin, a 5 cm cube under it, z16 in mm


def looking_down(origin):
    """Camera above the task origin, optical axis down: its x is the world's x, its y the world's -y."""
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])
    T[:3, 3] = np.asarray(origin) + [0.0, 0.0, CAM_HEIGHT]
    return T


def depth_image_and_cube_points():
    """The z16 image of a table with a cube on it, and the task-frame points of the cube's top face (scan order),
    by ray geometry: the pixel ray (du, dv, 1) meets the top face at depth CAM_HEIGHT - CUBE."""
    depth = np.full((H, W), round(CAM_HEIGHT / SCALE), np.uint16)
    top = CAM_HEIGHT - CUBE
    points = []
    for v in range(H):
        for u in range(W):
            x, y = (u - PP[0]) / F * top, -(v - PP[1]) / F * top
            if abs(x) <= CUBE / 2 and abs(y) <= CUBE / 2:
                depth[v, u] = round(top / SCALE)
                points.append((x, y, CUBE))
    return depth, np.array(points)


def fake_realsense(depth, coeffs=(0.0,) * 5):
    import types

    rs = types.ModuleType("pyrealsense2")
    rs.stream = types.SimpleNamespace(depth="depth")
    rs.format = types.SimpleNamespace(z16="z16")
    log = {"enabled": [], "device": None, "frames": 0, "stopped": False}
    ns = types.SimpleNamespace

    class Config:
        def enable_device(self, serial):
            log["device"] = serial

        def enable_stream(self, *args):
            log["enabled"].append(args)

    class Pipeline:
        def start(self, config):
            intr = ns(width=W, height=H, fx=F, fy=F, ppx=PP[0], ppy=PP[1], coeffs=list(coeffs))
            stream = ns(as_video_stream_profile=lambda: ns(get_intrinsics=lambda: intr))
            sensor = ns(get_depth_scale=lambda: SCALE)
            return ns(get_device=lambda: ns(first_depth_sensor=lambda: sensor), get_stream=lambda s: stream)

        def wait_for_frames(self, timeout_ms):
            import time

            time.sleep(0.002)
            log["frames"] += 1
            return ns(get_depth_frame=lambda: ns(get_data=lambda: depth))

        def stop(self):
            log["stopped"] = True

    rs.config, rs.pipeline = Config, Pipeline
    return rs, log


@pytest.fixture()
def calibration(tmp_path):
    from vibeact.clone.scene import TABLE_TOP_Z

    origin = (0.45, 0.0, TABLE_TOP_Z)
    path = tmp_path / "calib.json"
    path.write_text(json.dumps({"T_world_camera": looking_down(origin).tolist()}))
    return path, origin


def test_realsense_cloud_is_the_cube_in_the_task_frame(monkeypatch, calibration, touch_env):
    import sys

    from vibeact.deploy.hardware import RealSenseConfig, RealSenseDepthCamera

    depth, cube = depth_image_and_cube_points()
    rs, log = fake_realsense(depth)
    monkeypatch.setitem(sys.modules, "pyrealsense2", rs)
    path, origin = calibration
    touch_env.task_origin = origin
    cfg = RealSenseConfig(extrinsics=path, serial="f123", width=W, height=H, stride=1)
    cam = RealSenseDepthCamera.for_env(cfg, touch_env)
    cam.start()
    try:
        cloud = cam()
    finally:
        cam.close()
    assert log["device"] == "f123" and log["enabled"] == [("depth", W, H, "z16", 30)] and log["stopped"]
    n = touch_env.cam.config.n_points
    assert cloud.shape == (n, 3) and cloud.dtype == np.float32
    assert 0 < len(cube) < n  # the table is dropped: only the cube's top face, in scan order, then repeats of it
    np.testing.assert_allclose(cloud[: len(cube)], cube, atol=1e-6)
    np.testing.assert_allclose(cloud[len(cube):], cube[np.arange(n - len(cube)) % len(cube)], atol=1e-6)


def test_realsense_refuses_distortion_bad_calibration_and_a_missing_sdk(monkeypatch, calibration, tmp_path):
    import sys

    from vibeact.deploy.hardware import RealSenseConfig, RealSenseDepthCamera, load_extrinsics
    from vibeact.errors import VibeactDataError

    path, origin = calibration
    rs, _ = fake_realsense(depth_image_and_cube_points()[0], coeffs=(0.1, 0, 0, 0, 0))
    monkeypatch.setitem(sys.modules, "pyrealsense2", rs)
    cam = RealSenseDepthCamera(RealSenseConfig(), load_extrinsics(path), origin, (-1, -1, -1), (1, 1, 1), 16)
    with pytest.raises(RuntimeError, match="distortion"):
        cam.start()
    skewed = tmp_path / "skewed.json"
    skewed.write_text(json.dumps({"T_world_camera": (np.eye(4) * [2, 1, 1, 1]).tolist()}))
    with pytest.raises(VibeactDataError, match=r"skewed\.json.*not a rotation"):
        load_extrinsics(skewed)
    monkeypatch.setitem(sys.modules, "pyrealsense2", None)
    with pytest.raises(ImportError, match=r"vibeact\[real\]"):
        RealSenseDepthCamera(RealSenseConfig(), np.eye(4), origin, (-1, -1, -1), (1, 1, 1), 16)


def test_real_deploy_opens_and_releases_the_configured_camera(monkeypatch, calibration, touch_env):
    import sys

    from vibeact.deploy.hardware import RealSenseConfig
    from vibeact.deploy.runtime import RealConfig

    rs, log = fake_realsense(depth_image_and_cube_points()[0])
    monkeypatch.setitem(sys.modules, "pyrealsense2", rs)
    patch_devices(monkeypatch)
    path, _ = calibration
    cfg = DeployConfig(backend="real", tactile_source="none", progress=False,
                       robot=RealConfig(camera=RealSenseConfig(extrinsics=path, width=W, height=H)))
    summary = deploy(cfg, env=touch_env)
    assert summary.loop["steps"] >= 1 and log["frames"] >= 1 and log["stopped"]


def test_a_pause_of_the_machine_is_no_stall_in_sim_but_is_on_a_short_timeout(tmp_path, monkeypatch):
    """In sim the robot does not move while the loop waits: a 0.3 s pause of one step (a busy machine) must not
    stop the run under the sim default; the real rig's 0.1 s timeout, asked for explicitly, stops it."""
    import time

    calls = {"n": 0}

    def slow_policy(obs):
        calls["n"] += 1
        if calls["n"] == 2:
            time.sleep(0.3)
        return np.zeros(16)

    monkeypatch.setattr(runtime, "_load_policy", lambda p: slow_policy)
    path = policy_zip(tmp_path / "touch.zip", tactile="full")
    s = deploy(DeployConfig(str(path), tactile_source="none", episodes=2, progress=False),
               env=TableTouchEnv(episode_steps=4))
    assert [e.steps for e in s.episodes] == [4, 4] and not s.watchdog_events
    calls["n"] = 0
    with pytest.warns(RuntimeWarning, match="stalled"):
        s = deploy(DeployConfig(str(path), tactile_source="none", episodes=2, progress=False,
                                stall_timeout_s=runtime.REAL_STALL_TIMEOUT_S), env=TableTouchEnv(episode_steps=4))
    assert len(s.episodes) == 1 and s.episodes[0].stopped == "stall"


def test_a_stall_timeout_must_be_positive():
    with pytest.raises(ValueError, match="stall_timeout_s=0"):
        DeployConfig(stall_timeout_s=0)
