"""The deployment control loop at 1000/15 Hz: audio → estimator → tactile → policy → safety → drivers.

One :meth:`ControlLoop.step`:

1. read the audio that arrived since the last step (``MicrophoneSource.read``) and push it into the
   :class:`~vibeact.estimator.streaming.StreamingEstimator`'s ring buffer;
2. read the arm and hand joint states;
3. the 12-D tactile vector z from the chosen source: ``"estimated"`` (``estimator.step()``, optionally with the
   estimator's slip smoother; legacy ``[b, m, e]`` variants only, see :class:`EstimatedTactile`), ``"simulated"``
   (the sim env's own contact tactile, ``env.z``) or ``"none"`` (zeros);
4. the policy observation with the one builder training uses (:class:`vibeact.envs.observation.ObservationSpec`,
   re-exported here): proprio from joint positions and the current targets, the point cloud from
   :meth:`RigEnv.point_cloud` in sim (the camera's frame held at the camera rate, exactly as in training) or a
   :class:`~vibeact.deploy.interfaces.DepthCameraSource` on the real rig, z scaled and masked by the variant;
5. the policy's action (an SB3 model's ``predict(obs, deterministic=True)`` or any callable ``obs -> action``)
   → the env's ``_targets(action)`` (23 joint targets) → :class:`~vibeact.deploy.safety.SafetyLayer` → drivers;
6. record / log the step; in sim run the physics of the period (:meth:`SimRig.step`), on the real rig sleep to
   the next ``time.perf_counter`` deadline.

Latency is measured from the moment the step's audio is in hand to the moment the last command is sent; a step
whose latency (sim) or whose end (real) passes its 15 ms deadline is a missed deadline.

Audio dropouts: a step without audio warns once per dropout (:meth:`Watchdog.warn`), keeps the last tactile
value for at most :data:`AUDIO_HOLD_S` (100 ms) and then trips the watchdog (the robot holds, the run ends). The
hold is timed on control time in sim (deterministic: 6 steps) and on ``time.perf_counter`` on the real rig (a
real dropout step blocks for ``read_timeout_s`` waiting for audio, longer than its 15 ms of control time). The
watchdog also trips on a stalled loop (its monitor thread) and on any exception in a step or an episode reset.

Threads: the watchdog's safe stop (``hold`` of arm and hand) may run on the monitor thread while the main thread
is sending commands. One device lock covers the main thread's (tripped check + arm and hand commands) and the
whole safe stop, so no command is sent after a hold.

Real backend: ``env`` is a shadow of the robot. Each episode reset gives it the measured joints (qpos and
targets), resets its step counter ``env.t`` to 0 and calls its ``_task_reset()`` (palm-xyz tasks re-seed their
:class:`~vibeact.envs.ik.PalmIK` there, from the measured palm); every step advances ``env.t`` (task ramps such as
``peg_in_hole``'s slow start follow it as in training).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import mujoco
import numpy as np

from vibeact import schema
from vibeact import tactile as tactile_rep
from vibeact.deploy.interfaces import ArmDriver, DepthCameraSource, HandDriver, MicrophoneSource
from vibeact.deploy.safety import SafetyEvent, SafetyLayer, Watchdog
from vibeact.envs.observation import ObservationSpec

TACTILE_SOURCES = ("estimated", "simulated", "none")
#: Longest time the last tactile value is held while no audio arrives [s]; then the watchdog stops the robot.
AUDIO_HOLD_S = 0.1
#: The control period and its compute deadline [s].
DEADLINE_S = schema.CONTROL_DT
#: How long the safe stop waits for a command in flight on the main thread before it holds anyway [s].
SAFE_STOP_LOCK_TIMEOUT_S = 0.5


def estimated_variant_error(variant: str) -> str | None:
    """Why ``tactile_source="estimated"`` cannot feed the policy variant ``variant`` (None when it can)."""
    known = tactile_rep.TACTILE_VARIANT_REGISTRY.get(variant)
    if known is None or known.estimable:
        return None
    return (f"tactile source 'estimated' cannot feed a {variant!r} policy: the dense variants observe EMAs of a "
            "contact flag that stays on through a static grasp, and the estimator has no contact output (its "
            "onset pulse e and slip presence b both fall to 0 within ~45 ms of a steady grasp, so the policy "
            "would see the object let go). The paper's estimator feeds the legacy [b, m, e] variants "
            f"{tactile_rep.estimable_variants()}; deploy a policy trained on one of those, or use "
            "--tactile_source=simulated / none")


def as_policy(policy) -> Callable[[dict], np.ndarray] | None:
    """An SB3 model (``predict(obs, deterministic=True)``), a callable ``obs -> action``, or None (zero action)."""
    if policy is None:
        return None
    if hasattr(policy, "predict"):
        return lambda obs: policy.predict(obs, deterministic=True)[0]
    if callable(policy):
        return policy
    raise TypeError(f"policy {type(policy).__name__}: expected an SB3 model, a callable or None")


class EstimatedTactile:
    """z from a :class:`~vibeact.estimator.streaming.StreamingEstimator` in the policy's tactile form.

    The estimator gives the legacy ``[b, m, e]`` vector, which the legacy variants observe as it is. The dense
    variants are refused (:func:`estimated_variant_error`): they observe an EMA of the contact flag, and the
    estimator has no contact output — ``b or e`` (the former approximation) drops to 0 about 45 ms into a static
    grasp while the simulator's contact flag stays 1, so a dense policy would not transfer.
    """

    def __init__(self, estimator, variant: str) -> None:
        why = estimated_variant_error(variant)
        if why is not None:
            raise ValueError(why)
        self.estimator = estimator
        self.variant = variant

    def reset(self) -> None:
        self.estimator.reset()

    def push(self, block: np.ndarray) -> None:
        self.estimator.push(block)

    def step(self) -> np.ndarray:
        return np.asarray(self.estimator.step(), dtype=np.float64)


@dataclass
class StepInfo:
    """One control step."""

    t: float
    latency_s: float
    z: np.ndarray
    action: np.ndarray
    command: np.ndarray
    audio: bool
    rejected: bool


@dataclass
class EpisodeResult:
    """One episode of a deployment."""

    steps: int
    success: bool | None
    dropped: bool | None
    stopped: str | None  # the watchdog's reason when it stopped the episode
    reward: float = 0.0


@dataclass
class LoopStats:
    latencies: list[float] = field(default_factory=list)
    missed: int = 0
    dropout_steps: int = 0
    held_steps: int = 0

    def summary(self) -> dict:
        lat = np.asarray(self.latencies) * 1e3
        n = len(lat)
        return {
            "steps": n,
            "latency_ms_median": float(np.median(lat)) if n else float("nan"),
            "latency_ms_p99": float(np.percentile(lat, 99)) if n else float("nan"),
            "latency_ms_max": float(lat.max()) if n else float("nan"),
            "missed_deadlines": int(self.missed),
            "missed_fraction": self.missed / n if n else 0.0,
            "audio_dropout_steps": int(self.dropout_steps),
            "tactile_held_steps": int(self.held_steps),
        }


class ControlLoop:
    """The deployment loop (see the module docstring).

    Parameters
    ----------
    env
        The task env: in sim it is the robot (``sim`` is its :class:`~vibeact.deploy.sim.SimRig`); on the real
        rig it is a shadow whose ``_targets`` maps actions to joint targets (it is given the measured joint
        positions and the last command before each call) and whose ranges and tactile variant shape the
        observation.
    arm, hand, mic
        The drivers.
    policy
        SB3 model, callable ``obs -> action`` or None (zero action).
    estimator
        A :class:`~vibeact.estimator.streaming.StreamingEstimator` (needed for ``tactile_source="estimated"``).
    tactile_source
        ``"estimated"``, ``"simulated"`` (sim only) or ``"none"``.
    safety, watchdog
        The safety layer and watchdog (defaults are built; the watchdog's trip makes arm and hand hold).
    sim
        The :class:`~vibeact.deploy.sim.SimRig` owning ``env`` (sim backend), or None (real backend: paced).
    point_cloud
        A :class:`~vibeact.deploy.interfaces.DepthCameraSource` (callable returning the (N, 3) task-frame points):
        required on the real backend; in sim the env's camera (:meth:`RigEnv.point_cloud`) is used.
    recorder
        A :class:`~vibeact.deploy.record.RunRecorder` (or None).
    logger
        An object with ``log_step(t, state, tactile, action, audio_block=None)`` (live viewer), or None; it gets
        the control time, the 23 joint positions, z (12,) and the 23 commanded targets.
    audio_hold_s
        How long the last tactile value is held without audio before the watchdog trips (control time in sim,
        ``time.perf_counter`` on the real rig).
    read_timeout_s
        How long a step waits for audio (0 in sim, two control periods on the real rig by default).
    stall_timeout_s
        The watchdog's loop timeout (wall clock, checked by its monitor thread).
    """

    def __init__(self, env, arm: ArmDriver, hand: HandDriver, mic: MicrophoneSource, policy=None, *,
                 estimator=None, tactile_source: str = "estimated", safety: SafetyLayer | None = None,
                 watchdog: Watchdog | None = None, sim=None,
                 point_cloud: DepthCameraSource | Callable[[], np.ndarray] | None = None,
                 recorder=None, logger=None, audio_hold_s: float = AUDIO_HOLD_S, read_timeout_s: float | None = None,
                 stall_timeout_s: float = 1.0, deadline_s: float = DEADLINE_S) -> None:
        if tactile_source not in TACTILE_SOURCES:
            raise ValueError(f"tactile source {tactile_source!r}: expected one of {TACTILE_SOURCES}")
        if tactile_source == "simulated" and sim is None:
            raise ValueError("tactile source 'simulated' needs the sim backend (the env's contacts)")
        if tactile_source == "estimated" and estimator is None:
            raise ValueError("tactile source 'estimated' needs an estimator (StreamingEstimator)")
        if sim is None and point_cloud is None:
            raise ValueError("the real backend needs a depth-camera source (point_cloud=, a DepthCameraSource: a "
                             "callable returning the (N, 3) task-frame points): the policy observes a point cloud")
        self.env = env.unwrapped if hasattr(env, "unwrapped") else env
        self.arm, self.hand, self.mic = arm, hand, mic
        self.policy = as_policy(policy)
        self.tactile_source = tactile_source
        self.spec = ObservationSpec.from_env(self.env)
        self.estimated = None
        if tactile_source == "estimated":
            self.estimated = EstimatedTactile(estimator, self.spec.variant)
        self.safety = safety or SafetyLayer(q_lo=self.env.q_lo, q_hi=self.env.q_hi)
        self.watchdog = watchdog or Watchdog(loop_timeout_s=stall_timeout_s, audio_timeout_s=audio_hold_s)
        if self.watchdog.on_trip is None:
            self.watchdog.on_trip = self._safe_stop
        self.watchdog.audio_timeout_s = float(audio_hold_s)
        self.audio_hold_s = float(audio_hold_s)
        self.sim = sim
        self.point_cloud = point_cloud
        self.recorder, self.logger = recorder, logger
        self.read_timeout_s = (0.0 if sim is not None else 2 * deadline_s) if read_timeout_s is None else read_timeout_s
        self.deadline_s = float(deadline_s)
        self.stats = LoopStats()
        self.t = 0.0  # control time [s], continuous over the episodes of a run
        self.z = np.zeros(schema.TACTILE_DIM)
        self._last_audio_t = 0.0
        self._in_dropout = False
        self._deadline: float | None = None
        self.last_action = np.zeros(self.env.action_dim)
        self.steps = 0
        #: Held by the main thread around (tripped check + commands) and by the safe stop (any thread).
        self.device_lock = threading.RLock()
        self._cloud_t: int | None = None  # sim: the env step whose camera frame the env holds

    # ── stop ──
    def _safe_stop(self, reason: str) -> None:
        locked = self.device_lock.acquire(timeout=SAFE_STOP_LOCK_TIMEOUT_S)
        if not locked:  # a command is stuck in a driver: hold anyway (the tripped flag stops further commands)
            self.watchdog.events.append(SafetyEvent(self.t, "exception", "safe stop: a device command did not "
                                                    f"return within {SAFE_STOP_LOCK_TIMEOUT_S} s; holding anyway"))
        try:
            for dev in (self.arm, self.hand):
                try:
                    dev.hold()
                except Exception as e:  # keep stopping the other device
                    detail = f"hold of {type(dev).__name__} failed: {e!r}"
                    self.watchdog.events.append(SafetyEvent(self.t, "exception", detail))
        finally:
            if locked:
                self.device_lock.release()

    def _audio_clock(self) -> float:
        """The clock of the audio hold: control time in sim (deterministic), wall time on the real rig."""
        return self.t if self.sim is not None else time.perf_counter()

    # ── pieces of a step ──
    def _read_audio(self) -> np.ndarray | None:
        block = self.mic.read(self.read_timeout_s)
        if block is None or self.sim is not None:
            return block
        parts = [block]  # the real source: take everything that has arrived (bounded: a second of audio)
        while sum(len(p) for p in parts) < schema.AUDIO_SAMPLE_RATE and (more := self.mic.read(0.0)) is not None:
            parts.append(more)
        return parts[0] if len(parts) == 1 else np.concatenate(parts)

    def _joint_state(self) -> tuple[np.ndarray, np.ndarray]:
        a, h = self.arm.read(), self.hand.read()
        return np.concatenate([a.position, h.position]), np.concatenate([a.velocity, h.velocity])

    def _points(self) -> np.ndarray:
        env = self.env
        if self.sim is not None:
            # the env's held camera frame, as training sees it: one frame per env step at most (the env's reset
            # already took the frame of step 0; asking again at the same step would draw a second one)
            if self._cloud_t == env.t and (held := env.held_point_cloud()) is not None:
                return held
            self._cloud_t = env.t
            return env.point_cloud()
        return np.asarray(self.point_cloud(), dtype=np.float32)

    def _targets(self, action: np.ndarray, q: np.ndarray) -> np.ndarray:
        env = self.env
        if self.sim is None:  # the shadow env: measured joints, last command
            env.data.qpos[env.scene.qpos_adr] = q
            mujoco.mj_kinematics(env.model, env.data)
        return env.action_targets(action)

    # ── episodes ──
    def reset(self, seed: int | None = None) -> None:
        """Start an episode: reset the sim env (sim), the estimator and the safety layer."""
        self.watchdog.disarm()  # a reset (model recompile, scripted pre-grasp) is not a stalled loop
        env = self.env
        if self.sim is not None:
            self.sim.reset(seed)
            self._cloud_t = env.t  # the reset observed the camera frame of step 0
        if self.estimated is not None:
            self.estimated.reset()
        q, _ = self._joint_state()
        if self.sim is None:  # the shadow env starts where the robot is (see the module docstring)
            env.start_episode_at(q)
        self.safety.reset(q)
        self.z = np.zeros(schema.TACTILE_DIM)
        self._last_audio_t = self._audio_clock()
        self._in_dropout = False
        self.last_action = np.zeros(self.env.action_dim)
        self.watchdog.arm()
        self.watchdog.audio(self._last_audio_t)
        self._deadline = None

    def step(self) -> StepInfo | None:
        """One control step; None once the watchdog has tripped (nothing was sent)."""
        wd = self.watchdog
        if wd.tripped:
            return None
        t = self.t
        block = self._read_audio()
        t_in = time.perf_counter()
        now = self._audio_clock()
        if block is not None:
            if self._in_dropout:
                wd.events.append(SafetyEvent(t, "warning", f"audio resumed at t = {t:.3f} s"))
            self._in_dropout = False
            self._last_audio_t = now
            wd.audio(now)
            if self.estimated is not None:
                self.estimated.push(block)
            if self.recorder is not None:
                self.recorder.audio(block, t)
        else:
            self.stats.dropout_steps += 1
            if self.recorder is not None:
                self.recorder.audio_gap(t)
            if not self._in_dropout:
                wd.warn(f"audio dropout at t = {t:.3f} s: no microphone block within {self.read_timeout_s:.3f} s; "
                        f"holding the last tactile value for at most {self.audio_hold_s * 1e3:.0f} ms", t)
            self._in_dropout = True
            if wd.check(now, loop=False):
                return None
        q, qd = self._joint_state()
        if self.tactile_source == "estimated":
            if block is not None:
                self.z = self.estimated.step()
            else:
                self.stats.held_steps += 1
        elif self.tactile_source == "simulated":
            self.z = np.asarray(self.env.z, dtype=np.float64).copy()
        else:
            self.z = np.zeros(schema.TACTILE_DIM)
        obs = self.spec.build(q, self.env.targets, self.z, self._points())
        if self.policy is None:
            action = np.zeros(self.env.action_dim)
        else:
            action = np.asarray(self.policy(obs), dtype=np.float64).reshape(self.env.action_dim)
        action = np.clip(action, -1.0, 1.0)
        targets = self._targets(action, q)
        cmd = self.safety.filter(targets, t)
        na = schema.NUM_ARM_JOINTS
        with self.device_lock:  # no command after the safe stop's hold (it takes this lock)
            if wd.tripped:
                return None
            self.arm.command(cmd.targets[:na])
            self.hand.command(cmd.targets[na:])
        t_out = time.perf_counter()
        latency = t_out - t_in
        self.stats.latencies.append(latency)
        if self.sim is None:
            self.env.targets = cmd.targets.copy()
        elif latency > self.deadline_s:
            self.stats.missed += 1
        if self.recorder is not None:
            poses = self.sim.object_poses() if self.sim is not None else None
            truth = (self.env.contact, self.env.normal_force, self.env.slip_speed) if self.sim is not None else None
            self.recorder.row(t, q, qd, cmd.targets, poses, truth)
        if self.logger is not None:
            self.logger.log_step(t, q, self.z.copy(), cmd.targets.copy(), audio_block=block)
        wd.tick()
        self.last_action = action
        if self.sim is not None:
            self.sim.step(action)
        else:
            self.env.t += 1  # the shadow's episode clock (task ramps)
            self._pace()
        self.t = round(t + schema.CONTROL_DT, 9)
        self.steps += 1
        return StepInfo(t, latency, self.z.copy(), action, cmd.targets, block is not None, cmd.rejected)

    def _pace(self) -> None:
        now = time.perf_counter()
        if self._deadline is None:
            self._deadline = now
        self._deadline += self.deadline_s
        if now > self._deadline:
            self.stats.missed += 1
            self._deadline = now  # do not try to catch up with a burst of steps
            return
        remaining = self._deadline - now
        if remaining > 0.002:
            time.sleep(remaining - 0.001)
        while time.perf_counter() < self._deadline:
            pass

    def run_episode(self, steps: int | None = None, seed: int | None = None, task: str | None = None
                    ) -> EpisodeResult:
        """Reset, then step until ``steps`` (default: the env's episode length) or the watchdog trips."""
        steps = self.env.episode_steps if steps is None else int(steps)
        n = 0
        reward = 0.0
        began = False
        try:
            self.reset(seed)  # a failing reset (driver read, model recompile) also stops the robot
            if self.recorder is not None:
                self.recorder.begin_episode(self.t, task)
                began = True
            for _ in range(steps):
                if self.step() is None:
                    break
                n += 1
                if self.sim is not None:
                    reward += self.sim.reward
        except Exception as e:  # any exception: stop the robot, record it, end the run
            self.watchdog.exception(e)
        finally:
            if began:
                self.recorder.end_episode()
        info = self.sim.info if self.sim is not None else {}
        return EpisodeResult(n, info.get("success"), info.get("dropped"), self.watchdog.reason, reward)

    def run(self, episodes: int = 1, steps: int | None = None, seed: int = 0, task: str | None = None,
            progress: bool = False) -> list[EpisodeResult]:
        """Run episodes (seeds ``seed``, ``seed + 1``, ...) until done or the watchdog trips."""
        from tqdm import tqdm

        self.mic.start()
        self.watchdog.arm()
        self.watchdog.start_monitor(audio=False)
        results = []
        try:
            for k in tqdm(range(episodes), desc="deploy", unit="episode", disable=not progress):
                results.append(self.run_episode(steps, seed + k, task))
                if self.watchdog.tripped:
                    break
        finally:
            self.watchdog.stop_monitor()
            self.mic.stop()
        return results


__all__ = ["AUDIO_HOLD_S", "TACTILE_SOURCES", "ControlLoop", "EpisodeResult", "EstimatedTactile", "LoopStats",
           "ObservationSpec", "StepInfo", "as_policy"]
