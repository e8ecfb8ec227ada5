"""The safety layer clamps and rejects out-of-range commands; the watchdog trips on stall, missing audio, exceptions."""

from __future__ import annotations

import time

import numpy as np
import pytest

from vibeact import schema
from vibeact.deploy.safety import SafetyConfig, SafetyLayer, Watchdog

NA = schema.NUM_ARM_JOINTS


@pytest.fixture(scope="module")
def layer_home():
    layer = SafetyLayer()
    return layer, layer.scene.home_q.copy()


def test_joint_limits_are_clamped_with_the_margin(layer_home):
    layer, home = layer_home
    free = SafetyLayer(SafetyConfig(max_step_arm=100, max_velocity_arm=1e4, max_step_hand=100,
                                    max_velocity_hand=1e4, workspace_lo=(-9, -9, -9), workspace_hi=(9, 9, 9)))
    free.reset(home)
    req = home.copy()
    req[NA + 2] = free.hi[NA + 2] + 1.0  # a hand joint far past its upper limit
    req[NA + 3] = free.lo[NA + 3] - 1.0
    cmd = free.filter(req)
    assert cmd.clamped_limit and not cmd.rejected
    assert cmd.targets[NA + 2] == pytest.approx(free.hi[NA + 2])
    assert cmd.targets[NA + 3] == pytest.approx(free.lo[NA + 3])
    # the margin: inside the model's range by limit_margin
    jid = free.model.actuator_trnid[free.scene.hand_actuators[2], 0]
    assert free.hi[NA + 2] == pytest.approx(free.model.jnt_range[jid, 1] - 0.02)
    assert free.counts["clamp_limit"] == 1 and free.events[-1].kind == "clamp_limit"


def test_step_and_velocity_caps(layer_home):
    layer, home = layer_home
    layer.reset(home)
    req = home.copy()
    req[1] += 0.5  # arm: capped by min(max_step_arm 0.02, 1 rad/s * 15 ms)
    req[NA] += 0.5  # hand: min(0.15, 6 rad/s * 15 ms = 0.09)
    cmd = layer.filter(req)
    assert cmd.clamped_step and not cmd.rejected
    cfg = layer.config
    assert cmd.targets[1] - home[1] == pytest.approx(min(cfg.max_step_arm, cfg.max_velocity_arm * cfg.dt))
    assert cmd.targets[NA] - home[NA] == pytest.approx(min(cfg.max_step_hand, cfg.max_velocity_hand * cfg.dt))
    # the next step is capped relative to the command just sent
    cmd2 = layer.filter(req)
    assert cmd2.targets[1] - cmd.targets[1] == pytest.approx(min(cfg.max_step_arm, cfg.max_velocity_arm * cfg.dt))
    small = cmd2.targets.copy()
    small[2] += 1e-3
    assert not layer.filter(small).clamped_step


def test_workspace_box_rejects_and_holds_the_last_safe_command(layer_home):
    _, home = layer_home
    uncapped = dict(max_step_arm=100, max_velocity_arm=1e4, max_step_hand=100, max_velocity_hand=1e4)
    layer = SafetyLayer(SafetyConfig(**uncapped))
    palm = layer.palm_position(home)
    assert layer.in_workspace(home), palm
    layer.reset(home)
    ok = home.copy()
    ok[0] += 0.05
    sent = layer.filter(ok)
    assert not sent.rejected
    # a shoulder/elbow motion that drives the palm into the table
    bad = ok.copy()
    bad[1] += 1.0  # shoulder forward: the palm goes below the table top
    assert layer.palm_position(bad)[2] < layer.box_lo[2]
    cmd = layer.filter(bad)
    assert cmd.rejected and cmd.palm[2] < layer.box_lo[2]
    np.testing.assert_array_equal(cmd.targets, sent.targets)  # held
    assert layer.counts["reject_workspace"] == 1 and layer.events[-1].kind == "reject_workspace"
    nan = ok.copy()
    nan[4] = np.nan
    c = layer.filter(nan)
    assert c.rejected and np.isfinite(c.targets).all()


class FakeClock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def test_watchdog_trips_on_a_stalled_loop_once():
    clock = FakeClock()
    trips = []
    wd = Watchdog(trips.append, loop_timeout_s=0.1, audio_timeout_s=10.0, clock=clock)
    wd.arm()
    for k in range(5):
        clock.t = 0.05 * (k + 1)
        wd.tick()
        wd.audio()
        assert not wd.check()
    clock.t += 0.2
    with pytest.warns(RuntimeWarning, match="stalled"):
        assert wd.check()
    assert trips == ["stall"] and wd.reason == "stall" and wd.events[-1].kind == "stall"
    wd.check()
    wd.exception(RuntimeError("later"))
    assert trips == ["stall"]  # trips once


def test_watchdog_monitor_thread_catches_a_stuck_loop():
    trips = []
    wd = Watchdog(trips.append, loop_timeout_s=0.05)
    wd.arm()
    with pytest.warns(RuntimeWarning, match="stalled"):
        wd.start_monitor(period_s=0.005)
        deadline = time.perf_counter() + 5.0
        while not wd.tripped and time.perf_counter() < deadline:
            time.sleep(0.01)  # the "loop" never ticks
        wd.stop_monitor()
    assert trips == ["stall"]


def test_watchdog_trips_on_missing_audio_and_on_exceptions():
    clock = FakeClock()
    trips = []
    wd = Watchdog(trips.append, loop_timeout_s=10.0, audio_timeout_s=0.1, clock=clock)
    wd.arm()
    clock.t = 0.09
    assert not wd.check()
    clock.t = 0.11
    with pytest.warns(RuntimeWarning, match="audio missing"):
        assert wd.check()
    assert trips == ["audio"]

    wd2 = Watchdog(trips.append)
    wd2.arm()
    with pytest.warns(RuntimeWarning, match="exception"):
        wd2.exception(ValueError("bad observation"))
    assert trips == ["audio", "exception"] and "bad observation" in wd2.events[-1].detail


def test_non_finite_targets_are_rejected_as_such(layer_home):
    layer, home = layer_home
    layer.reset(home)
    req = home.copy()
    req[NA + 1] = np.inf
    cmd = layer.filter(req)
    assert cmd.rejected and np.isfinite(cmd.targets).all()
    assert layer.events[-1].kind == "reject_nonfinite" and schema.JOINTS[NA + 1] in layer.events[-1].detail
    assert layer.counts["reject_nonfinite"] >= 1


def test_fingertip_floor_and_palm_floor_measured_on_the_table_touch_start():
    from vibeact.clone.scene import TABLE_TOP_Z
    from vibeact.envs.touch import TableTouchEnv

    env = TableTouchEnv(tactile="none")
    env.reset(seed=0)
    q = env.q()
    layer = SafetyLayer(q_lo=env.q_lo, q_hi=env.q_hi)
    palm, tips = layer.site_positions(q)
    # measured: the open palm rests on the table (palm site ~+1 mm), the fingertip sites hover ~1.2 cm above it
    assert -0.002 < palm[2] - TABLE_TOP_Z < 0.005 and np.all(tips[:, 2] - TABLE_TOP_Z > 0.008)
    assert layer.in_workspace(q)
    layer.reset(q)
    assert not layer.filter(q).rejected
    # a fingertip floor above the hovering tips rejects the same command, naming the fingertips
    high = SafetyLayer(SafetyConfig(tip_floor_z=TABLE_TOP_Z + 0.015), q_lo=env.q_lo, q_hi=env.q_hi)
    high.reset(q)
    cmd = high.filter(q)
    assert cmd.rejected and cmd.tips.shape == (4, 3)
    ev = high.events[-1]
    assert ev.kind == "reject_workspace" and "index fingertip" in ev.detail and "fingertip floor" in ev.detail
    # and a palm floor above the resting palm rejects it for the palm
    lo = list(SafetyConfig().workspace_lo)
    lo[2] = TABLE_TOP_Z + 0.02
    palm_high = SafetyLayer(SafetyConfig(workspace_lo=tuple(lo)), q_lo=env.q_lo, q_hi=env.q_hi)
    palm_high.reset(q)
    assert palm_high.filter(q).rejected and "palm at" in palm_high.events[-1].detail


def test_reset_caps_from_the_measured_joints_then_clips_to_the_limits(layer_home):
    _, home = layer_home
    layer = SafetyLayer()
    j = NA + 2
    measured = home.copy()
    measured[j] = layer.hi[j] + 0.01  # the robot sits just outside the shrunk range
    layer.reset(measured)
    np.testing.assert_array_equal(layer.last, measured)  # the reference is what was measured, not its clip
    cmd = layer.filter(measured)
    assert cmd.targets[j] == pytest.approx(layer.hi[j])  # clipped to the limits after the cap
    layer.reset(measured)
    down = measured.copy()
    down[j] = layer.lo[j]  # far away: capped relative to the measured position
    cmd = layer.filter(down)
    assert cmd.targets[j] == pytest.approx(measured[j] - layer.max_step[j])


def test_watchdog_survives_arm_disarm_racing_its_monitor():
    """disarm() (the loop's reset) on one thread while the monitor thread checks: no TypeError, no dead monitor."""
    import sys
    import threading

    trips = []
    wd = Watchdog(trips.append, loop_timeout_s=5.0, audio_timeout_s=5.0)
    wd.arm()
    wd.start_monitor(period_s=0.0)
    errors = []

    def hammer():
        try:
            for _ in range(20_000):
                wd.disarm()
                wd.arm()
                wd.tick()
                wd.audio()
        except Exception as e:  # pragma: no cover - the failure being tested
            errors.append(e)

    checker_errors = []

    def checker():
        try:
            for _ in range(20_000):
                wd.check()
        except Exception as e:  # pragma: no cover
            checker_errors.append(e)

    threads = [threading.Thread(target=hammer), threading.Thread(target=checker)]
    interval = sys.getswitchinterval()
    sys.setswitchinterval(1e-6)  # switch threads as often as possible: the race window is a few bytecodes
    try:
        for t in threads:
            t.start()
        for t in threads:
            t.join()
    finally:
        sys.setswitchinterval(interval)
    assert wd.monitor_alive and not wd.tripped and trips == []
    assert errors == [] and checker_errors == []
    wd.stop_monitor()
    assert not wd.monitor_alive


class RacyWatchdog(Watchdog):
    """A watchdog whose timers are cleared by a 'concurrent disarm()' right after every read of them."""

    racing = False

    @property
    def _last_tick(self):
        v = self._lt
        if self.racing:
            self._lt = None
        return v

    @_last_tick.setter
    def _last_tick(self, v):
        self._lt = v

    @property
    def _last_audio(self):
        v = self._la
        if self.racing:
            self._la = None
        return v

    @_last_audio.setter
    def _last_audio(self, v):
        self._la = v


def test_watchdog_check_reads_each_timer_once():
    clock = FakeClock()
    trips = []
    wd = RacyWatchdog(trips.append, loop_timeout_s=0.1, audio_timeout_s=0.1, clock=clock)
    wd.arm()
    wd.racing = True
    clock.t = 0.05
    assert not wd.check()  # the timers vanish between reads: a check that read them twice would raise TypeError
    wd.racing = False
    wd.arm()
    wd.racing = True
    clock.t = 1.0
    with pytest.warns(RuntimeWarning, match="stalled"):
        assert wd.check()  # and it still trips on the value it read
    assert trips == ["stall"]


SITES = ("palm", *schema.FINGERS)


def _named(detail: str) -> set[str]:
    return {s for s in SITES if f"{s} at" in detail or f"{s} fingertip at" in detail}


def _poses(layer: SafetyLayer) -> dict[str, np.ndarray]:
    """Home, and home with the hand spread (the four tips then differ in every coordinate)."""
    home = np.clip(layer.scene.home_q, layer.lo, layer.hi)
    spread = home.copy()
    rng = np.random.default_rng(0)
    spread[NA:] = rng.uniform(layer.lo[NA:], layer.hi[NA:]) * 0.5 + 0.5 * home[NA:]
    return {"home": home, "spread": spread}


@pytest.mark.parametrize("pose", ["home", "spread"])
@pytest.mark.parametrize("side", ["low", "high"])
@pytest.mark.parametrize("axis", [0, 1, 2])
def test_every_face_of_the_workspace_box_for_the_palm_and_each_fingertip(axis, side, pose):
    """A box 5 cm around all five sites passes; moving one face 1 mm past one site rejects the command and
    names exactly the sites beyond it (the palm: the box; a fingertip: the box's x, y and upper z faces and
    the fingertip floor below)."""
    import mujoco

    probe = SafetyLayer()
    q = _poses(probe)[pose]
    palm, tips = probe.site_positions(q)
    data = mujoco.MjData(probe.model)  # the same sites from a full mj_forward of the same joint positions
    data.qpos[probe.scene.qpos_adr] = q
    mujoco.mj_forward(probe.model, data)
    np.testing.assert_allclose(data.site_xpos[probe.palm_site], palm, atol=1e-12)
    pos = {"palm": palm, **dict(zip(schema.FINGERS, tips, strict=True))}
    every = np.stack(list(pos.values()))
    lo, hi, floor = every.min(0) - 0.05, every.max(0) + 0.05, every[1:, 2].min() - 0.05

    def outside(lo, hi, floor) -> set[str]:
        out = {"palm"} if (palm < lo).any() or (palm > hi).any() else set()
        for f, p in zip(schema.FINGERS, tips, strict=True):
            if p[0] < lo[0] or p[1] < lo[1] or (p > hi).any() or p[2] < floor:
                out.add(f)
        return out

    def layer_for(lo, hi, floor) -> SafetyLayer:
        layer = SafetyLayer(SafetyConfig(workspace_lo=tuple(lo), workspace_hi=tuple(hi), tip_floor_z=float(floor)))
        layer.reset(q)
        return layer

    base = layer_for(lo, hi, floor)
    assert not base.filter(q).rejected and base.in_workspace(q)
    for site in SITES:
        lo2, hi2, floor2 = lo.copy(), hi.copy(), floor
        c = pos[site][axis]
        if side == "high":
            hi2[axis] = c - 0.001
        elif axis == 2 and site != "palm":
            floor2 = c + 0.001
        else:
            lo2[axis] = c + 0.001
        expected = outside(lo2, hi2, floor2)
        assert site in expected
        layer = layer_for(lo2, hi2, floor2)
        cmd = layer.filter(q)
        assert cmd.rejected, (site, expected)
        np.testing.assert_array_equal(cmd.targets, q)  # held at the measured joints
        ev = layer.events[-1]
        assert ev.kind == "reject_workspace" and _named(ev.detail) == expected, (site, ev.detail)
        assert not layer.in_workspace(q)
