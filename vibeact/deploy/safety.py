"""The safety layer between the policy and the robot, and the watchdog that stops it.

:class:`SafetyLayer` filters every 23-D joint target vector (``schema.JOINTS`` order) before it reaches the
drivers, in this order:

1. **joint limits** — each target is clamped to the clone model's joint range shrunk by ``limit_margin``;
2. **step and velocity caps** — the change from the last sent command is clamped per joint to
   ``min(max_step, max_velocity * dt)`` (arm and hand have their own caps);
3. **final clip** — the capped command is clipped to the limits once more (the step cap is taken relative to
   the *measured* joints after :meth:`SafetyLayer.reset`, which may lie just outside the shrunk range);
4. **workspace** — forward kinematics of the command in the clone model (:func:`vibeact.clone.scene.build_scene`
   + ``mj_kinematics``) puts the palm site and the four fingertip sites somewhere; if the palm is outside
   ``workspace_lo .. workspace_hi`` (world frame, metres), a fingertip site outside that box's x, y or upper z
   faces, or a fingertip site below ``tip_floor_z``, the command is **rejected** and the last safe command is
   sent again (held).

Non-finite targets (NaN / inf from the policy) are rejected before anything else (kind ``reject_nonfinite``).
Clamps and rejections are counted and recorded as :class:`SafetyEvent` s.

:class:`Watchdog` trips — calls its ``on_trip`` callback once (the loop makes the arm and hand hold, torque-safe)
— on a stalled loop (no :meth:`Watchdog.tick` within ``loop_timeout_s``), on missing audio (no
:meth:`Watchdog.audio` within ``audio_timeout_s``) or on any exception the loop reports
(:meth:`Watchdog.exception`). A monitor thread (:meth:`Watchdog.start_monitor`) checks the timeouts while the
loop itself is stuck; the loop also checks at each step. Times are seconds of an injectable clock.
"""

from __future__ import annotations

import threading
import time
import traceback
import warnings
from collections.abc import Callable
from dataclasses import dataclass

import mujoco
import numpy as np

from vibeact import schema
from vibeact.clone.scene import TABLE_TOP_Z, RigConfig, build_scene

PALM_SITE_NAME = "palm_site"


@dataclass(frozen=True)
class SafetyConfig:
    """Limits of the safety layer (SI units)."""

    #: Joint targets stay this far inside the model's joint range [rad].
    limit_margin: float = 0.02
    #: Largest change of a target per control step [rad] (arm, hand).
    max_step_arm: float = 0.02
    max_step_hand: float = 0.15
    #: Largest commanded joint speed [rad/s] (arm, hand): the change per step is also capped at max_velocity * dt.
    max_velocity_arm: float = 1.0
    max_velocity_hand: float = 6.0
    #: Workspace box of the palm site in the world frame [m]: in front of the arm, within reach, and not below the
    #: table top by more than 5 mm. Measured: the palm site of a palm resting on the table (``TableTouchEnv``'s
    #: start, palm-table contact) is at +0.8 mm, so a floor above the table top (e.g. +2 cm) would reject that
    #: resting pose; 5 mm below it means the palm is pressed ~6 mm into the table.
    workspace_lo: tuple[float, float, float] = (0.15, -0.6, TABLE_TOP_Z - 0.005)
    workspace_hi: tuple[float, float, float] = (0.9, 0.6, TABLE_TOP_Z + 0.8)
    #: Lowest allowed height of each fingertip site [m]: fingertips may touch the table (their sites then sit at
    #: about +1 cm, ``TableTouchEnv`` hovers them at +1.2 cm), not dig 5 mm below its top.
    tip_floor_z: float = TABLE_TOP_Z - 0.005
    dt: float = schema.CONTROL_DT

    def __post_init__(self) -> None:
        if self.limit_margin < 0:
            raise ValueError(f"safety.limit_margin {self.limit_margin}: expected >= 0")
        for name in ("max_step_arm", "max_step_hand", "max_velocity_arm", "max_velocity_hand", "dt"):
            if not getattr(self, name) > 0:
                raise ValueError(f"safety.{name} {getattr(self, name)}: expected > 0")
        if len(self.workspace_lo) != 3 or len(self.workspace_hi) != 3 or not all(
                a < b for a, b in zip(self.workspace_lo, self.workspace_hi, strict=True)):
            raise ValueError(f"safety workspace box {self.workspace_lo}..{self.workspace_hi}: expected three "
                             "coordinates each, lower below upper")


@dataclass
class SafetyEvent:
    """Something the safety layer or the watchdog did."""

    time: float
    #: "clamp_limit", "clamp_step", "reject_workspace", "reject_nonfinite", "stall", "audio", "exception", "warning"
    kind: str
    detail: str

    def to_json(self) -> dict:
        return {"time": round(self.time, 6), "kind": self.kind, "detail": self.detail}


@dataclass
class SafeCommand:
    """The filtered command and what was done to it."""

    targets: np.ndarray  # (23,) what is sent
    clamped_limit: bool = False
    clamped_step: bool = False
    rejected: bool = False
    palm: np.ndarray | None = None  # palm position of the requested (clamped) command
    tips: np.ndarray | None = None  # (4, 3) fingertip site positions of the requested (clamped) command


class SafetyLayer:
    """Joint limits, step / velocity caps and a workspace box between the policy and the drivers.

    Parameters
    ----------
    config
        The limits.
    rig
        The clone rig whose model gives the joint ranges and the forward kinematics.
    q_lo, q_hi
        Joint ranges (23,) to use instead of the model's.
    """

    def __init__(self, config: SafetyConfig | None = None, rig: RigConfig | None = None,
                 q_lo: np.ndarray | None = None, q_hi: np.ndarray | None = None) -> None:
        self.config = cfg = config or SafetyConfig()
        rig = rig or RigConfig()
        scene = build_scene(rig, [])
        self.scene = scene
        self.model = scene.model
        self.data = mujoco.MjData(self.model)
        self._qpos_adr = scene.qpos_adr
        self.palm_site = int(self.model.site(rig.hand_prefix + PALM_SITE_NAME).id)
        self.tip_sites = [int(scene.fingertip_sites[f]) for f in schema.FINGERS]
        act = np.concatenate([scene.arm_actuators, scene.hand_actuators])
        jids = [int(self.model.actuator_trnid[a, 0]) for a in act]
        lo = self.model.jnt_range[jids, 0].copy()
        hi = self.model.jnt_range[jids, 1].copy()
        unlimited = ~self.model.jnt_limited[jids].astype(bool)
        lo[unlimited], hi[unlimited] = -np.pi, np.pi
        lo = lo if q_lo is None else np.asarray(q_lo, dtype=np.float64)
        hi = hi if q_hi is None else np.asarray(q_hi, dtype=np.float64)
        margin = np.minimum(cfg.limit_margin, 0.25 * (hi - lo))
        self.lo, self.hi = lo + margin, hi - margin
        na = schema.NUM_ARM_JOINTS
        step = np.empty(schema.NUM_JOINTS)
        step[:na] = min(cfg.max_step_arm, cfg.max_velocity_arm * cfg.dt)
        step[na:] = min(cfg.max_step_hand, cfg.max_velocity_hand * cfg.dt)
        self.max_step = step
        self.box_lo, self.box_hi = np.asarray(cfg.workspace_lo), np.asarray(cfg.workspace_hi)
        self.tip_floor = float(cfg.tip_floor_z)
        self.last: np.ndarray | None = None
        self.events: list[SafetyEvent] = []
        self.counts = {"commands": 0, "clamp_limit": 0, "clamp_step": 0, "reject_workspace": 0, "reject_nonfinite": 0}

    def site_positions(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World positions of the palm site (3,) and the fingertip sites (4, 3) for joint positions ``q`` (23,)."""
        self.data.qpos[self._qpos_adr] = q
        mujoco.mj_kinematics(self.model, self.data)
        return self.data.site_xpos[self.palm_site].copy(), self.data.site_xpos[self.tip_sites].copy()

    def palm_position(self, q: np.ndarray) -> np.ndarray:
        """World position of the palm site for joint positions ``q`` (23,)."""
        return self.site_positions(q)[0]

    def _outside(self, palm: np.ndarray, tips: np.ndarray) -> str | None:
        """Why the palm or a fingertip site lies outside the box (tips: its x, y and upper z faces, and the
        fingertip floor below), naming every site that does; None when all are inside."""
        why = []
        if not (np.all(palm >= self.box_lo) and np.all(palm <= self.box_hi)):
            why.append(f"palm at {np.round(palm, 3).tolist()} outside the workspace box {self.box_lo.tolist()} .. "
                       f"{self.box_hi.tolist()}")
        tip_lo = np.r_[self.box_lo[:2], -np.inf]
        for f in np.flatnonzero(np.any(tips < tip_lo, axis=1) | np.any(tips > self.box_hi, axis=1)):
            why.append(f"{schema.FINGERS[f]} fingertip at {np.round(tips[f], 3).tolist()} outside the workspace box")
        low = np.flatnonzero(tips[:, 2] < self.tip_floor)
        if low.size:
            why.append(", ".join(f"{schema.FINGERS[f]} fingertip at z = {tips[f, 2]:.3f}" for f in low)
                       + f" below the fingertip floor z = {self.tip_floor:.3f}")
        return "; ".join(why) or None

    def in_workspace(self, q: np.ndarray) -> bool:
        return self._outside(*self.site_positions(q)) is None

    def reset(self, q: np.ndarray) -> None:
        """Start from the measured joint positions ``q`` (23,): the first command is capped relative to them
        (the measured values themselves, not their clip to the limits: the step cap is about the real robot's
        motion; the command is clipped to the limits after the cap)."""
        q = np.asarray(q, dtype=np.float64).reshape(schema.NUM_JOINTS)
        if not np.isfinite(q).all():
            bad = [schema.JOINTS[i] for i in np.flatnonzero(~np.isfinite(q))]
            raise ValueError(f"safety reset: measured joint positions of {bad} are not finite")
        self.last = q.copy()

    def filter(self, targets: np.ndarray, t: float = 0.0) -> SafeCommand:
        """The command to send for the requested ``targets`` (23,) at time ``t``."""
        req = np.asarray(targets, dtype=np.float64).reshape(schema.NUM_JOINTS)
        self.counts["commands"] += 1
        if not np.isfinite(req).all():
            bad = [schema.JOINTS[i] for i in np.flatnonzero(~np.isfinite(req))]
            self._event(t, "reject_nonfinite", f"non-finite targets for {bad}: holding the last safe command")
            self.counts["reject_nonfinite"] += 1
            return SafeCommand(self._last_or(req), rejected=True)
        out = np.clip(req, self.lo, self.hi)
        cmd = SafeCommand(out)
        if not np.array_equal(out, req):
            cmd.clamped_limit = True
            self.counts["clamp_limit"] += 1
            over = np.flatnonzero(out != req)
            self._event(t, "clamp_limit", "clamped to joint limits: " + ", ".join(schema.JOINTS[i] for i in over))
        if self.last is not None:
            capped = np.clip(out, self.last - self.max_step, self.last + self.max_step)
            if not np.array_equal(capped, out):
                cmd.clamped_step = True
                self.counts["clamp_step"] += 1
                fast = np.flatnonzero(capped != out)
                self._event(t, "clamp_step", "step/velocity cap: " + ", ".join(schema.JOINTS[i] for i in fast))
            out = np.clip(capped, self.lo, self.hi)  # the reference (measured joints) may lie outside the range
        cmd.palm, cmd.tips = self.site_positions(out)
        why = self._outside(cmd.palm, cmd.tips)
        if why is not None:
            self.counts["reject_workspace"] += 1
            self._event(t, "reject_workspace", f"{why}: holding the last safe command")
            cmd.rejected = True
            cmd.targets = self._last_or(out)
            return cmd
        self.last = out.copy()
        cmd.targets = out
        return cmd

    def _last_or(self, fallback: np.ndarray) -> np.ndarray:
        if self.last is not None:
            return self.last.copy()  # the last safe command, or the measured joints (hold where it is)
        return np.clip(np.nan_to_num(fallback), self.lo, self.hi)

    def _event(self, t: float, kind: str, detail: str) -> None:
        # clamps happen every step while a policy pushes against a limit: keep the log bounded
        if len(self.events) < 1000:
            self.events.append(SafetyEvent(t, kind, detail))


class Watchdog:
    """Stops the robot on a stalled loop, missing audio or an exception.

    Parameters
    ----------
    on_trip
        Called once, with the reason, when the watchdog trips (make the robot hold / torque-safe there).
    loop_timeout_s
        Longest time between two :meth:`tick` calls.
    audio_timeout_s
        Longest time between two :meth:`audio` calls (blocks received).
    clock
        Time source of :meth:`check` when no time is given (``time.perf_counter``).
    """

    def __init__(self, on_trip: Callable[[str], None] | None = None, *, loop_timeout_s: float = 0.1,
                 audio_timeout_s: float = 0.1, clock: Callable[[], float] = time.perf_counter) -> None:
        self.on_trip = on_trip
        self.loop_timeout_s, self.audio_timeout_s = float(loop_timeout_s), float(audio_timeout_s)
        self.clock = clock
        self.events: list[SafetyEvent] = []
        self.tripped = False
        self.reason: str | None = None
        self._last_tick: float | None = None
        self._last_audio: float | None = None
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def arm(self, now: float | None = None) -> None:
        """Start watching from ``now`` (both timers start there)."""
        now = self.clock() if now is None else now
        with self._lock:
            self._last_tick = self._last_audio = now

    def disarm(self) -> None:
        """Stop watching until the next :meth:`arm` (e.g. while an episode is being reset)."""
        with self._lock:
            self._last_tick = self._last_audio = None

    def tick(self, now: float | None = None) -> None:
        """The loop completed a step."""
        now = self.clock() if now is None else now
        with self._lock:
            self._last_tick = now

    def audio(self, now: float | None = None) -> None:
        """Audio arrived."""
        now = self.clock() if now is None else now
        with self._lock:
            self._last_audio = now

    def audio_silence(self, now: float | None = None) -> float:
        """Seconds since the last audio (0 before :meth:`arm`)."""
        with self._lock:
            last = self._last_audio
        if last is None:
            return 0.0
        return (self.clock() if now is None else now) - last

    def check(self, now: float | None = None, *, loop: bool = True, audio: bool = True) -> bool:
        """Trip if a timeout has passed; True while tripped.

        Called from the loop and from the monitor thread while the loop may :meth:`disarm` / :meth:`arm`: the
        timers are read once, under the lock, into locals."""
        if self.tripped:
            return True
        now = self.clock() if now is None else now
        with self._lock:
            last_tick, last_audio = self._last_tick, self._last_audio
        if loop and last_tick is not None and now - last_tick > self.loop_timeout_s:
            self.trip("stall", f"loop stalled: no step for {now - last_tick:.3f} s "
                               f"(timeout {self.loop_timeout_s:.3f} s)", now)
        elif audio and last_audio is not None and now - last_audio > self.audio_timeout_s:
            self.trip("audio", f"audio missing for {now - last_audio:.3f} s "
                               f"(timeout {self.audio_timeout_s:.3f} s)", now)
        return self.tripped

    def exception(self, exc: BaseException, now: float | None = None) -> None:
        """The loop raised ``exc``: trip."""
        tb = "".join(traceback.format_exception_only(type(exc), exc)).strip()
        self.trip("exception", f"exception in the control loop: {tb}", now)

    def warn(self, detail: str, now: float | None = None) -> None:
        """Record (and emit) a warning that does not trip."""
        now = self.clock() if now is None else now
        self.events.append(SafetyEvent(now, "warning", detail))
        warnings.warn(detail, RuntimeWarning, stacklevel=2)

    def trip(self, kind: str, detail: str, now: float | None = None) -> None:
        """Trip now (once): record the event and call ``on_trip``."""
        with self._lock:
            if self.tripped:
                return
            self.tripped = True
            self.reason = kind
        now = self.clock() if now is None else now
        self.events.append(SafetyEvent(now, kind, detail))
        warnings.warn(f"watchdog tripped ({kind}): {detail}; stopping the robot", RuntimeWarning, stacklevel=2)
        if self.on_trip is not None:
            try:
                self.on_trip(kind)
            except Exception as e:  # the stop itself failed: record it, nothing else can be done here
                self.events.append(SafetyEvent(now, "exception", f"safe stop failed: {e!r}"))

    # ── monitor thread ──
    def start_monitor(self, period_s: float = 0.01, *, audio: bool = True) -> None:
        """Check the timeouts every ``period_s`` from a daemon thread (catches a loop that is stuck)."""
        if self._thread is not None:
            return
        self._stop.clear()

        def run() -> None:
            while not self._stop.wait(period_s):
                try:
                    if self.check(audio=audio):
                        return
                except Exception as e:  # a watchdog that cannot check any more must not die silently: stop
                    self.trip("exception", f"watchdog monitor failed: {e!r}")
                    return

        self._thread = threading.Thread(target=run, name="vibeact-watchdog", daemon=True)
        self._thread.start()

    @property
    def monitor_alive(self) -> bool:
        """Whether the monitor thread is running."""
        return self._thread is not None and self._thread.is_alive()

    def stop_monitor(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=1.0)
            self._thread = None


__all__ = ["SafeCommand", "SafetyConfig", "SafetyEvent", "SafetyLayer", "Watchdog"]
