"""The control loop: the env's observation, audio dropouts, watchdog stops; the hardware adapters over fake SDKs."""

from __future__ import annotations

import math
import sys
import time
import types

import numpy as np
import pytest

from vibeact import schema
from vibeact.deploy.interfaces import AudioStats, JointState
from vibeact.deploy.loop import AUDIO_HOLD_S, ControlLoop, ObservationSpec
from vibeact.deploy.safety import SafetyConfig, SafetyLayer
from vibeact.deploy.sim import BLOCK_SAMPLES, SimMicrophones, SimRig
from vibeact.envs.base import TACTILE_VARIANTS
from vibeact.envs.touch import TableTouchEnv

NA = schema.NUM_ARM_JOINTS


class CountingEstimator:
    """The StreamingEstimator API (push, step, reset); step n returns a vector of n's, so holding is visible."""

    def __init__(self) -> None:
        self.samples = 0
        self.n = 0

    def reset(self) -> None:
        self.samples = self.n = 0

    def push(self, block) -> None:
        assert block.shape == (BLOCK_SAMPLES, schema.NUM_MICROPHONES) and block.dtype == np.float32
        self.samples += len(block)

    def step(self) -> np.ndarray:
        self.n += 1
        return np.full(schema.TACTILE_DIM, float(self.n))


@pytest.fixture(scope="module")
def env():
    return TableTouchEnv(tactile="full", episode_steps=40)


def random_policy(seed=0, dim=schema.NUM_HAND_JOINTS):
    rng = np.random.default_rng(seed)
    return lambda obs: rng.uniform(-1, 1, dim)


def make_loop(env, dropouts=(), estimator=None, policy=None, source="estimated", **kw):
    rig = SimRig(env)
    mic = SimMicrophones(rig, dropouts=dropouts)
    loop = ControlLoop(env, rig.arm, rig.hand, mic, policy or random_policy(),
                       estimator=estimator or CountingEstimator(), tactile_source=source, sim=rig, **kw)
    return loop, rig, mic


def test_loop_drives_the_sim_env(env):
    loop, rig, mic = make_loop(env, source="simulated")
    mic.start()
    loop.reset(seed=1)
    for _ in range(30):
        assert loop.step() is not None
    spec = ObservationSpec.from_env(env)
    assert spec.variant == "full" and spec.mask.all()
    # the sim rig stepped the env's physics: targets reached the actuators, the episode clock advanced
    assert env.t == 30 and rig.steps == 30
    np.testing.assert_allclose(env.data.ctrl[env._act][NA:], env.targets[NA:], atol=0.1)
    s = loop.stats.summary()
    assert s["steps"] == 30 and s["latency_ms_median"] > 0 and s["audio_dropout_steps"] == 0


#: A safety layer that changes nothing the env would not (no margin, no caps, no workspace): the loop's commands
#: are then exactly the env's own targets and the two runs below stay identical.
PERMISSIVE = SafetyConfig(limit_margin=0.0, max_step_arm=1e3, max_velocity_arm=1e6, max_step_hand=1e3,
                          max_velocity_hand=1e6, workspace_lo=(-9, -9, -9), workspace_hi=(9, 9, 9), tip_floor_z=-9)


@pytest.mark.parametrize("variant", TACTILE_VARIANTS)
def test_loop_observation_equals_the_training_observation(variant):
    """Sim-to-sim: the loop's observations (simulated tactile) are the ones env.reset/env.step give in training —
    proprio, tactile and the point cloud values (the camera frame held at the camera rate) — at every step."""
    steps = 7
    actions = np.random.default_rng(3).uniform(-1, 1, (steps, schema.NUM_HAND_JOINTS))
    train = TableTouchEnv(tactile=variant, episode_steps=steps)
    obs, _ = train.reset(seed=5)
    expected = [obs]
    for a in actions[:-1]:
        expected.append(train.step(a)[0])
    deployed = TableTouchEnv(tactile=variant, episode_steps=steps)
    seen = []

    def policy(o):
        seen.append({k: v.copy() for k, v in o.items()})
        return actions[len(seen) - 1]

    rig = SimRig(deployed)
    mic = SimMicrophones(rig)
    loop = ControlLoop(deployed, rig.arm, rig.hand, mic, policy, tactile_source="simulated", sim=rig,
                       safety=SafetyLayer(PERMISSIVE, q_lo=deployed.q_lo, q_hi=deployed.q_hi))
    mic.start()
    loop.reset(seed=5)
    for _ in range(steps):
        assert loop.step() is not None
    assert len(seen) == steps
    keys = {schema.OBS_PROPRIO_KEY, schema.OBS_POINT_CLOUD_KEY} | ({schema.OBS_TACTILE_KEY} if variant != "none"
                                                                     else set())
    for k, (got, ref) in enumerate(zip(seen, expected, strict=True)):
        assert set(got) == set(ref) == keys
        for key in keys:
            np.testing.assert_array_equal(got[key], ref[key], err_msg=f"step {k}, {key}")
    clouds = [o[schema.OBS_POINT_CLOUD_KEY] for o in seen]
    np.testing.assert_array_equal(clouds[0], clouds[1])  # held between camera frames (every 2nd step)
    assert not np.array_equal(clouds[1], clouds[2])  # a new frame (the fingers moved, fresh depth noise)


def test_audio_reaches_the_estimator_one_block_per_step(env):
    loop, _, mic = make_loop(env)
    results = loop.run(episodes=1, steps=12)
    assert results[0].steps == 12 and results[0].stopped is None
    assert loop.estimated.estimator.samples == 12 * BLOCK_SAMPLES
    assert mic.stats.blocks == 12 and mic.stats.dropouts == 0


def test_audio_dropout_warns_holds_the_last_tactile_then_stops(env):
    first = 10
    loop, rig, mic = make_loop(env, dropouts=range(first, first + 40))
    mic.start()
    loop.reset(seed=0)
    infos = []
    with pytest.warns(RuntimeWarning) as record:
        for _ in range(40):
            info = loop.step()
            if info is None:
                break
            infos.append(info)
    messages = [str(w.message) for w in record]
    assert any("audio dropout" in m and "holding the last tactile" in m for m in messages)
    assert any("watchdog tripped (audio)" in m for m in messages)
    held = int(math.floor(AUDIO_HOLD_S / schema.CONTROL_DT + 1e-9))  # 6 steps = 90 ms
    assert len(infos) == first + held
    last = infos[first - 1].z
    assert last[0] == first
    for info in infos[first:]:
        assert not info.audio
        np.testing.assert_array_equal(info.z, last)  # held
    assert loop.watchdog.reason == "audio" and loop.stats.held_steps == held
    assert rig.arm.held and rig.hand.held  # stopped
    assert loop.step() is None  # and stays stopped


def test_exception_in_the_loop_stops_the_robot(env):
    calls = []

    def policy(obs):
        calls.append(1)
        if len(calls) == 4:
            raise ValueError("policy blew up")
        return np.zeros(16)

    loop, rig, _ = make_loop(env, policy=policy)
    with pytest.warns(RuntimeWarning, match="exception"):
        res = loop.run(episodes=3, steps=10)
    assert len(res) == 1 and res[0].steps == 3 and res[0].stopped == "exception"
    assert rig.arm.held and rig.hand.held
    assert "policy blew up" in loop.watchdog.events[-1].detail


def test_stalled_loop_is_stopped_by_the_watchdog(env):
    calls = []

    def policy(obs):
        calls.append(1)
        if len(calls) == 3:
            time.sleep(0.6)  # stuck in the policy
        return np.zeros(16)

    loop, rig, _ = make_loop(env, policy=policy, stall_timeout_s=0.2)
    with pytest.warns(RuntimeWarning, match="stalled"):
        res = loop.run(episodes=1, steps=10)
    assert res[0].stopped == "stall" and res[0].steps == 2  # the stuck step sent nothing
    assert rig.arm.held and rig.hand.held


class Dev:
    """A fake arm / hand driver: commands are reached at once; every call is logged (with its thread)."""

    def __init__(self, q, name="dev", log=None, slow=None):
        self.q = np.asarray(q, dtype=float)
        self.sent = []
        self.held = False
        self.name = name
        self.log = log if log is not None else []
        self.slow = slow or {}  # command number -> seconds it blocks

    def read(self):
        return JointState(self.q.copy(), np.zeros_like(self.q))

    def command(self, t):
        k = len(self.sent)
        self.sent.append(np.asarray(t).copy())
        self.log.append(("command", self.name))
        if k in self.slow:
            time.sleep(self.slow[k])
        self.q = np.asarray(t, dtype=float).copy()

    def hold(self):
        self.held = True
        self.log.append(("hold", self.name))

    def close(self):
        self.log.append(("close", self.name))


class Mic:
    """One block per step (the second read of a step finds none); ``silent_after`` reads: dropouts, each blocking
    for the read timeout as a real source does."""

    def __init__(self, silent_after=None):
        self.stats = AudioStats()
        self.fresh = True
        self.reads = 0
        self.silent_after = silent_after

    def start(self):
        pass

    def stop(self):
        pass

    def read(self, timeout):
        if timeout > 0:
            self.reads += 1
            if self.silent_after is not None and self.reads > self.silent_after:
                time.sleep(timeout)
                return None
        self.fresh = not self.fresh
        return np.zeros((BLOCK_SAMPLES, 8), np.float32) if not self.fresh else None


def real_loop(env, policy, log=None, slow=None, mic=None, **kw):
    q = env.q()
    arm, hand = Dev(q[:NA], "arm", log, slow), Dev(q[NA:], "hand", log)
    cloud = np.zeros((env.cam.config.n_points, 3), np.float32)
    loop = ControlLoop(env, arm, hand, mic or Mic(), policy, tactile_source="none", point_cloud=lambda: cloud, **kw)
    return loop, arm, hand


def test_shadow_env_on_fake_drivers(env):
    """The real-backend path (paced, drivers instead of the sim): commands go through the safety layer."""
    env.reset(seed=0)
    q = env.q()
    cloud = np.zeros((env.cam.config.n_points, 3), np.float32)
    arm, hand = Dev(q[:NA]), Dev(q[NA:])
    loop = ControlLoop(env, arm, hand, Mic(), lambda obs: np.ones(16), estimator=CountingEstimator(),
                       point_cloud=lambda: cloud)
    res = loop.run(episodes=1, steps=5)
    assert res[0].steps == 5 and len(hand.sent) == 5
    steps = np.diff(np.stack([q[NA:], *hand.sent]), axis=0)
    assert (steps <= loop.safety.max_step[NA:] + 1e-12).all() and (steps > 0).any()
    assert env.t == 5  # the shadow's episode clock advanced with the steps


def test_real_backend_needs_a_depth_camera(env):
    q = env.q()
    with pytest.raises(ValueError, match="depth-camera source"):
        ControlLoop(env, Dev(q[:NA]), Dev(q[NA:]), Mic(), None, tactile_source="none")


def test_no_command_after_the_safe_stops_hold(env):
    """The monitor thread trips (stall) while the main thread is inside arm.command: the hold waits for the
    device lock, and the hand command of that step (already under the lock) goes out before it, none after."""
    env.reset(seed=0)
    log = []
    loop, arm, hand = real_loop(env, lambda obs: np.zeros(16), log=log, slow={3: 0.4}, stall_timeout_s=0.1)
    with pytest.warns(RuntimeWarning, match="stalled"):
        res = loop.run(episodes=1, steps=10)
    assert res[0].stopped == "stall"
    first_hold = next(i for i, (what, _) in enumerate(log) if what == "hold")
    assert not any(what == "command" for what, _ in log[first_hold:]), log
    assert log[first_hold - 2:first_hold] == [("command", "arm"), ("command", "hand")]
    assert arm.held and hand.held and len(arm.sent) == len(hand.sent) == 4


def test_reset_failure_stops_the_robot(env):
    loop, rig, _ = make_loop(env, source="none")

    def broken(seed=None):
        raise RuntimeError("driver read failed during the reset")

    rig.reset = broken
    with pytest.warns(RuntimeWarning, match="exception"):
        res = loop.run(episodes=2, steps=5)
    assert len(res) == 1 and res[0].steps == 0 and res[0].stopped == "exception"
    assert rig.arm.held and rig.hand.held
    assert "driver read failed" in loop.watchdog.events[-1].detail


def test_audio_hold_is_timed_on_the_wall_clock_on_the_real_backend(env):
    """A real dropout step blocks for read_timeout_s (50 ms here): 100 ms of silence is 2-3 steps, not the 6
    steps of 15 ms control time the sim backend (deterministic) allows."""
    env.reset(seed=0)
    loop, arm, _ = real_loop(env, lambda obs: np.zeros(16), mic=Mic(silent_after=3), read_timeout_s=0.05)
    with pytest.warns(RuntimeWarning, match="audio"):
        res = loop.run(episodes=1, steps=20)
    assert res[0].stopped == "audio"
    assert 1 <= loop.stats.dropout_steps <= 3 < int(AUDIO_HOLD_S / schema.CONTROL_DT)
    assert res[0].steps == 3 + loop.stats.dropout_steps - 1 and arm.held


def test_estimated_tactile_is_refused_for_the_dense_variants():
    dense = TableTouchEnv(tactile="dense", episode_steps=5)
    with pytest.raises(ValueError, match="no contact output"):
        make_loop(dense)
    for variant in ("onset", "full"):  # the legacy variants are the estimator's own form
        make_loop(TableTouchEnv(tactile=variant, episode_steps=5))


def test_peg_in_hole_shadow_starts_from_the_measured_palm_and_ramps():
    """Real backend, a palm-xyz task: the shadow env is re-seeded from the measured robot (PalmIK from the
    measured palm, not the sim pre-grasp), and its step counter drives the slow-start ramp."""
    from vibeact.envs.peg_in_hole import PegInHoleEnv

    peg = PegInHoleEnv(tactile="none", episode_steps=10)
    peg.reset(seed=0)
    sim_palm = peg.ik.reset(peg.targets).copy()
    measured = peg.q()
    measured[0] += 0.05  # the real arm is elsewhere than the sim pre-grasp (base yaw: the palm moves ~2 cm)
    peg.data.qpos[peg.scene.qpos_adr] = measured
    import mujoco

    mujoco.mj_kinematics(peg.model, peg.data)
    measured_palm = peg.data.site_xpos[peg.palm_site].copy()
    assert np.linalg.norm(measured_palm - sim_palm) > 0.01
    action = np.zeros(peg.action_dim)
    action[0] = 1.0  # +x at full scale
    cmds = []

    class Arm(Dev):
        def command(self, t):
            super().command(t)
            cmds.append((peg.t, peg.palm_command))

    cloud = np.zeros((peg.cam.config.n_points, 3), np.float32)
    loop = ControlLoop(peg, Arm(measured[:NA]), Dev(measured[NA:]), Mic(), lambda obs: action,
                       tactile_source="none", point_cloud=lambda: cloud)
    loop.run(episodes=1, steps=3)
    np.testing.assert_allclose(peg._palm_start, measured_palm, atol=2e-3)  # from the MEASURED palm
    for k, (t, palm_cmd) in enumerate(cmds):
        assert t == k  # the env clock at the action k
        # the paper's slow start: the cap ramps 3 → 5 mm per action over 1.2 s (80 actions of 15 ms)
        moved = sum(0.003 + 0.002 * min(1.0, i / 80) for i in range(k + 1))
        np.testing.assert_allclose(palm_cmd - peg._palm_start, [moved, 0.0, 0.0], atol=1e-12)
    assert peg.t == 3


# ── hardware adapters over fake SDK modules ─────────────────────────────────────────────────────────


class FakeXArm:
    instances: list = []

    def __init__(self, ip, is_radian=False, **kw):
        self.ip, self.is_radian = ip, is_radian
        self.calls = []
        FakeXArm.instances.append(self)

    def __getattr__(self, name):
        def call(*args, **kwargs):
            self.calls.append((name, args, kwargs))
            if name == "get_joint_states":
                return 0, [[0.1 * i for i in range(7)], [0.01] * 7, [0.0] * 7]
            return 0

        return call


def test_xarm_driver_servo_mode_in_radians(monkeypatch):
    wrapper = types.ModuleType("xarm.wrapper")
    wrapper.XArmAPI = FakeXArm
    monkeypatch.setitem(sys.modules, "xarm", types.ModuleType("xarm"))
    monkeypatch.setitem(sys.modules, "xarm.wrapper", wrapper)
    from vibeact.deploy.hardware import XArmDriver

    arm = XArmDriver("10.0.0.2")
    api = FakeXArm.instances[-1]
    assert api.ip == "10.0.0.2" and api.is_radian
    names = [c[0] for c in api.calls]
    assert names.index("set_mode") < names.index("set_state")
    assert ("set_mode", (1,), {}) in api.calls and ("set_state", (0,), {}) in api.calls
    arm.command(np.arange(7) * 0.1)
    name, args, kwargs = api.calls[-1]
    assert name == "set_servo_angle_j" and kwargs["is_radian"] is True
    np.testing.assert_allclose(args[0], np.arange(7) * 0.1)
    st = arm.read()
    np.testing.assert_allclose(st.position, np.arange(7) * 0.1)
    assert api.calls[-1][2]["is_radian"] is True
    arm.hold()
    np.testing.assert_allclose(api.calls[-1][1][0], np.arange(7) * 0.1)


def test_missing_sdk_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "xarm.wrapper", None)
    monkeypatch.setitem(sys.modules, "dynamixel_sdk", None)
    monkeypatch.setitem(sys.modules, "sounddevice", None)
    from vibeact.deploy import hardware

    for make in (lambda: hardware.XArmDriver("x"), hardware.LeapHandDriver, hardware.SoundDeviceMicrophones):
        with pytest.raises(ImportError, match=r"vibeact\[real\]"):
            make()


def fake_dynamixel():
    mod = types.ModuleType("dynamixel_sdk")
    mod.COMM_SUCCESS = 0
    log = {"writes": [], "sync": [], "order": []}
    present = {m: (int(round((math.pi + 0.01 * m) * 4096 / (2 * math.pi))), 10 * m) for m in range(16)}

    class Port:
        def __init__(self, name):
            self.name = name

        def openPort(self):  # noqa: N802 - the SDK's names
            return True

        def setBaudRate(self, b):  # noqa: N802
            log["baud"] = b
            return True

        def closePort(self):  # noqa: N802
            log["closed"] = True

    class Packet:
        def __init__(self, protocol):
            log["protocol"] = protocol

        def _w(self, size):
            def w(port, dxl_id, address, data):
                log["writes"].append((size, dxl_id, address, data))
                log["order"].append(("write", address, data))
                return 0, 0

            return w

        def __getattr__(self, name):
            sizes = {"write1ByteTxRx": 1, "write2ByteTxRx": 2, "write4ByteTxRx": 4}
            if name in sizes:
                return self._w(sizes[name])
            return lambda *a: ""

    class SyncWrite:
        def __init__(self, port, ph, address, length):
            self.address, self.length, self.data = address, length, {}

        def addParam(self, dxl_id, data):  # noqa: N802
            if dxl_id in self.data:
                return False
            self.data[dxl_id] = data
            return True

        def changeParam(self, dxl_id, data):  # noqa: N802
            self.data[dxl_id] = data
            return True

        def txPacket(self):  # noqa: N802
            log["sync"].append((self.address, dict(self.data)))
            log["order"].append(("sync", self.address, None))
            return 0

    class SyncRead:
        def __init__(self, port, ph, address, length):
            self.address, self.length, self.ids = address, length, []

        def addParam(self, dxl_id):  # noqa: N802
            self.ids.append(dxl_id)
            return True

        def txRxPacket(self):  # noqa: N802
            return 0

        def isAvailable(self, dxl_id, address, length):  # noqa: N802
            return True

        def getData(self, dxl_id, address, length):  # noqa: N802
            pos, vel = present[dxl_id]
            return pos if address == 132 else (vel if address == 128 else 0)

    mod.PortHandler, mod.PacketHandler, mod.GroupSyncWrite, mod.GroupSyncRead = Port, Packet, SyncWrite, SyncRead
    log["present"] = present
    return mod, log


def test_leap_driver_current_position_mode_and_motor_order(monkeypatch):
    mod, log = fake_dynamixel()
    monkeypatch.setitem(sys.modules, "dynamixel_sdk", mod)
    from vibeact.deploy.hardware import LEAP_MOTOR_OF_JOINT, LeapHandDriver

    assert LeapHandDriver.__init__.__kwdefaults__["current_limit_ma"] == 350
    hand = LeapHandDriver("/dev/ttyFAKE", current_limit_ma=300)
    assert log["protocol"] == 2.0 and log["baud"] == 4_000_000
    by_addr = {}
    for _size, dxl_id, address, data in log["writes"]:
        by_addr.setdefault(address, {})[dxl_id] = data
    assert by_addr[11] == {m: 5 for m in range(16)}  # current-based position control
    assert by_addr[102] == {m: 300 for m in range(16)}  # current limit
    assert by_addr[64] == {m: 1 for m in range(16)}  # torque on at the end
    mode_i = next(i for i, w in enumerate(log["writes"]) if w[2] == 11)
    off_i = next(i for i, w in enumerate(log["writes"]) if w[2] == 64 and w[3] == 0)
    assert off_i < mode_i  # the mode changes with torque off
    # LEAP's gains: P 600 / I 0 / D 200, the side motors 0, 4, 8 at 0.75 x P and D
    assert by_addr[84] == {m: 450 if m in (0, 4, 8) else 600 for m in range(16)}
    assert by_addr[82] == {m: 0 for m in range(16)}
    assert by_addr[80] == {m: 150 if m in (0, 4, 8) else 200 for m in range(16)}
    # the present positions are written as goals (one sync write) before the torque goes on
    order = log["order"]
    goal_i = next(i for i, o in enumerate(order) if o[:2] == ("sync", 116))
    on_i = next(i for i, o in enumerate(order) if o == ("write", 64, 1))
    assert goal_i < on_i and all(o[1] != 64 or o[2] == 0 for o in order[:goal_i])
    first_goal = {m: int.from_bytes(bytes(d), "little", signed=True) for m, d in log["sync"][0][1].items()}
    assert first_goal == {m: log["present"][m][0] for m in range(16)}

    # schema order -> LEAP ids: if_mcp is motor 1, if_rot motor 0; LEAP zero = clone zero + pi
    q = np.arange(16) * 0.01
    hand.command(q)
    address, data = log["sync"][-1]
    assert address == 116
    ticks = {m: int.from_bytes(bytes(d), "little", signed=True) for m, d in data.items()}
    for i, m in enumerate(LEAP_MOTOR_OF_JOINT):
        assert ticks[m] == round((q[i] + math.pi) * 4096 / (2 * math.pi))
    assert schema.HAND_JOINTS[0] == "if_mcp" and LEAP_MOTOR_OF_JOINT[0] == 1 and LEAP_MOTOR_OF_JOINT[1] == 0
    st = hand.read()  # motor m reads 0.01 m rad (LEAP zero removed), velocity 10 m units
    for i, m in enumerate(LEAP_MOTOR_OF_JOINT):
        assert st.position[i] == pytest.approx(0.01 * m, abs=2e-3)
        assert st.velocity[i] == pytest.approx(10 * m * 0.229 * 2 * math.pi / 60)
    hand.set_current_limit(200)
    assert log["writes"][-1][2:] == (102, 200)
    hand.torque_off()
    assert log["writes"][-1][2:] == (64, 0)


def test_sounddevice_source_blocks_overruns_and_dropouts(monkeypatch):
    mod = types.ModuleType("sounddevice")
    made = {}

    class Stream:
        def __init__(self, **kw):
            made.update(kw)

        def start(self):
            made["started"] = True

        def stop(self):
            pass

        def close(self):
            pass

    mod.InputStream = Stream
    mod.query_devices = lambda device, kind: {"name": "fake8", "max_input_channels": 8}
    monkeypatch.setitem(sys.modules, "sounddevice", mod)
    from vibeact.deploy.hardware import SoundDeviceMicrophones

    mic = SoundDeviceMicrophones("fake8")
    mic.start()
    assert made["channels"] == 8 and made["samplerate"] == 48_000 and made["dtype"] == "float32"
    assert made["blocksize"] == 720 and made["device"] == "fake8"
    block = np.ones((720, 8), np.float32)
    made["callback"](block, 720, None, types.SimpleNamespace(input_overflow=True))
    got = mic.read(0.01)
    assert got.shape == (720, 8) and mic.stats.overruns == 1
    assert mic.read(0.001) is None and mic.stats.dropouts == 1
