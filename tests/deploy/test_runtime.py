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
