"""``deploy(cfg)``: a trained policy with the tactile estimator in the loop, on the simulated or the real rig.

:class:`DeployConfig` is the whole run (``vibeact deploy`` parses it with draccus: ``--backend=real
--robot.arm_ip=... --record.dir=...``); objects that are not configuration (a policy or estimator in memory, a
task env, a logger, a depth-camera callable) are keyword arguments of :func:`deploy`. Sim backend: the task's
gymnasium env is the robot (:class:`~vibeact.deploy.sim.SimRig`), its contacts heard through the synthetic rig's
synthesizer. Real backend: the xArm7, LEAP hand, microphones and RealSense camera of
:mod:`vibeact.deploy.hardware`, paced at 1000/15 Hz. Either way the run can be recorded as a raw recording and
ingested into a dataset (:mod:`vibeact.deploy.record`). What is refused, and why, is in ``docs/design.md``
(deployment).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from vibeact import schema, tactile
from vibeact.deploy.hardware import RealSenseConfig
from vibeact.deploy.interfaces import DepthCameraSource
from vibeact.deploy.loop import TACTILE_SOURCES, ControlLoop, EpisodeResult, estimated_variant_error
from vibeact.deploy.record import RunRecorder, ingest_run, partial_dir
from vibeact.deploy.safety import SafetyConfig, SafetyLayer, Watchdog
from vibeact.envs.observation import STREAM_FORM

BACKENDS = ("sim", "real")
#: Tactile observation variant of a policy from the size of its tactile input (dense variants are also 12-D:
#: name them with ``variant=``): the variants the estimator can feed, by width.
VARIANT_OF_DIM = {v.width: n for n, v in tactile.TACTILE_VARIANT_REGISTRY.items() if v.estimable}


@dataclass
class RealConfig:
    """Devices of the real rig (``--robot.*``)."""

    arm_ip: str = "192.168.1.208"
    hand_port: str = "/dev/ttyUSB0"
    mic_device: int | str | None = None
    current_limit_ma: float = 350.0
    #: The RealSense depth camera (``--robot.camera.extrinsics=calib.json`` turns it on).
    camera: RealSenseConfig = field(default_factory=RealSenseConfig)

    def __post_init__(self) -> None:
        if not self.arm_ip:
            raise ValueError("robot.arm_ip is empty: give the xArm's address")
        if not self.hand_port:
            raise ValueError("robot.hand_port is empty: give the LEAP hand's serial port")
        if not 0 < self.current_limit_ma <= 1000:
            raise ValueError(f"robot.current_limit_ma {self.current_limit_ma}: expected (0, 1000] mA "
                             "(LEAP's own value is 350)")


@dataclass
class RecordConfig:
    """``--record.*``: write the run as a raw recording folder and optionally ingest it into a dataset."""

    #: The run folder (must not exist, nor ``<dir>.partial``; written in chunks under ``<dir>.partial`` and renamed
    #: at the end: a crash leaves ``<dir>.partial``; a robot run is not resumable, the ingest is).
    dir: Path | None = None
    #: With ``dir``: ingest the recording as this dataset at ``root``.
    repo_id: str | None = None
    root: Path | None = None

    def __post_init__(self) -> None:
        if (self.repo_id is None) != (self.root is None):
            raise ValueError("record.repo_id and record.root go together (the dataset the recording is ingested "
                             "into)")
        if self.repo_id is not None and self.dir is None:
            raise ValueError("record.repo_id/record.root need record.dir (the run folder that is ingested)")


#: the watchdog's stall timeouts of :attr:`DeployConfig.stall_timeout_s` [s]
REAL_STALL_TIMEOUT_S, SIM_STALL_TIMEOUT_S = 0.1, 10.0


@dataclass
class DeployConfig:
    """One deployment run (``vibeact deploy --help`` lists every field)."""

    #: SB3 zip written by :func:`vibeact.policy.ppo.save_ppo` (None: zero action). Its training config
    #: (``ppo_config.task`` / ``ppo_config.tactile``) gives ``task`` and ``variant``; a contradiction is refused.
    policy: str | None = None
    #: TactileEstimator checkpoint folder or Hub id (None / "random": random weights, timing only; refused on
    #: the real backend).
    estimator: str | None = None
    backend: str = "sim"
    #: A task of ``vibeact.envs.TASKS`` (default: the policy's, else cube_rotation).
    task: str | None = None
    #: "estimated" (the legacy [b, m, e] variants only), "simulated" (sim only) or "none".
    tactile_source: str = "estimated"
    #: The policy's tactile observation variant (default: the policy zip's, else from its tactile input size).
    variant: str | None = None
    #: Smooth the estimated slip magnitude (refused with a dense+smoother policy: smoothed twice).
    smoother: bool = False
    episodes: int = 1
    #: Control steps per episode (default: the env's).
    episode_steps: int | None = None
    #: Episode k resets with seed + k; also the synthesizer's seed.
    seed: int = 0
    #: Log each step to rerun.
    viz: bool = False
    #: torch.set_num_threads for the run (1 keeps the estimator's latency low next to the simulation).
    torch_threads: int | None = 1
    #: Longest wall-clock time between two control steps before the watchdog stops the robot [s]. None: 0.1 s
    #: on the real rig, 10 s in sim (a simulated robot does not move while the loop waits, so a busy machine's
    #: scheduling pause is no stall; a policy or estimator stuck for seconds still is).
    stall_timeout_s: float | None = None
    progress: bool = True
    robot: RealConfig = field(default_factory=RealConfig)
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    record: RecordConfig = field(default_factory=RecordConfig)

    def __post_init__(self) -> None:
        from vibeact.envs import TASKS

        if self.stall_timeout_s is not None and not self.stall_timeout_s > 0:
            raise ValueError(f"--stall_timeout_s={self.stall_timeout_s}: expected a positive number of seconds")

        if self.backend not in BACKENDS:
            raise ValueError(f"backend {self.backend!r}: expected one of {BACKENDS}")
        if self.tactile_source not in TACTILE_SOURCES:
            raise ValueError(f"tactile_source {self.tactile_source!r}: expected one of {TACTILE_SOURCES}")
        if self.backend == "real" and self.tactile_source == "simulated":
            raise ValueError("tactile_source 'simulated' exists only with the sim backend")
        if self.task is not None and self.task not in TASKS:
            raise ValueError(f"task {self.task!r}: expected one of {tuple(TASKS)}")
        if self.variant is not None and self.variant not in STREAM_FORM:
            raise ValueError(f"variant {self.variant!r}: expected one of {tuple(STREAM_FORM)}")
        if self.episodes < 1:
            raise ValueError(f"episodes {self.episodes}: expected >= 1")
        if self.episode_steps is not None and self.episode_steps < 1:
            raise ValueError(f"episode_steps {self.episode_steps}: expected >= 1")


@dataclass
class DeploySummary:
    """What a deployment did."""

    backend: str
    task: str
    tactile_source: str
    variant: str
    episodes: list[EpisodeResult]
    loop: dict
    safety: dict
    watchdog_events: list[dict]
    audio: dict
    record_dir: str | None = None
    dataset_root: str | None = None
    notes: list[str] = field(default_factory=list)

    @property
    def success_rate(self) -> float:
        flags = [e.success for e in self.episodes if e.success is not None]
        return float(np.mean(flags)) if flags else math.nan

    @property
    def drop_rate(self) -> float:
        flags = [e.dropped for e in self.episodes if e.dropped is not None]
        return float(np.mean(flags)) if flags else math.nan

    @property
    def stopped(self) -> str | None:
        return next((e.stopped for e in self.episodes if e.stopped), None)

    def to_json(self) -> dict:
        out = asdict(self)
        out["success_rate"], out["drop_rate"], out["stopped"] = self.success_rate, self.drop_rate, self.stopped
        return out

    def table(self) -> str:
        lp = self.loop
        rejected = self.safety["reject_workspace"] + self.safety.get("reject_nonfinite", 0)
        rows = [
            ("backend / task", f"{self.backend} / {self.task}"),
            ("tactile source / variant", f"{self.tactile_source} / {self.variant}"),
            ("episodes", f"{len(self.episodes)}"),
            ("success rate", f"{self.success_rate:.2f}" if not math.isnan(self.success_rate) else "-"),
            ("drop rate", f"{self.drop_rate:.2f}" if not math.isnan(self.drop_rate) else "-"),
            ("steps", f"{lp['steps']}"),
            ("latency median / p99 [ms]", f"{lp['latency_ms_median']:.2f} / {lp['latency_ms_p99']:.2f}"),
            ("missed 15 ms deadlines", f"{lp['missed_deadlines']} ({100 * lp['missed_fraction']:.2f} %)"),
            ("audio dropout steps", f"{lp['audio_dropout_steps']}"),
            ("safety clamps / rejections", f"{self.safety['clamp_limit'] + self.safety['clamp_step']} / {rejected}"),
            ("watchdog", self.stopped or "not tripped"),
        ]
        if self.record_dir:
            rows.append(("recorded run", self.record_dir))
        if self.dataset_root:
            rows.append(("dataset", self.dataset_root))
        w = max(len(k) for k, _ in rows)
        return "\n".join(f"{k:<{w}}  {v}" for k, v in rows)


def _load_policy(policy_path):
    if policy_path is None or callable(policy_path) or hasattr(policy_path, "predict"):
        return policy_path
    from vibeact.policy.ppo import load_ppo

    return load_ppo(policy_path, device="cpu")


def _is_path(policy_path) -> bool:
    return isinstance(policy_path, (str, Path))


def _task_of_env(env) -> str:
    """The task name of an env instance (its TASKS entry), else its class name."""
    from vibeact.envs import TASKS

    cls = type(getattr(env, "unwrapped", env))
    for name, (_, entry) in TASKS.items():
        module, _, qual = entry.partition(":")
        if cls.__module__ == module and cls.__name__ == qual:
            return name
    return cls.__name__


def _trained_on(policy_path, task: str | None, variant: str | None) -> tuple[str | None, str | None]:
    """(task, variant) of a policy zip's training config (``ppo_config.task`` / ``ppo_config.tactile``), checked
    against the ones given: a contradiction is refused."""
    from vibeact.policy.ppo import policy_task_and_variant

    path = Path(policy_path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no policy checkpoint here (--policy expects an SB3 zip written by "
                                "vibeact.policy.ppo.save_ppo, e.g. by recipes/train_policy.py)")
    trained_task, trained_variant = policy_task_and_variant(path)
    if variant is not None and trained_variant is not None and variant != trained_variant:
        raise ValueError(f"{path}: the policy was trained on tactile variant {trained_variant!r} (field "
                         f"ppo_config.tactile), but variant {variant!r} was given; drop --variant or fix it")
    if task is not None and trained_task is not None and task != trained_task:
        raise ValueError(f"{path}: the policy was trained on task {trained_task!r} (field ppo_config.task), but "
                         f"task {task!r} was given; drop --task or fix it")
    return task or trained_task, variant or trained_variant


def _load_estimator(estimator_path, tactile_source: str, backend: str):
    from vibeact.estimator.model import TactileEstimator

    if isinstance(estimator_path, TactileEstimator):
        return estimator_path, None
    if estimator_path is None or str(estimator_path) == "random":
        if tactile_source != "estimated":
            return None, None
        if backend == "real":
            raise ValueError("--backend=real with --tactile_source=estimated needs a trained estimator checkpoint "
                             "(--estimator=DIR or Hub id): a randomly initialised estimator would feed the policy "
                             "noise on the robot")
        note = "no estimator checkpoint given: a randomly initialised estimator (for timing only)"
        warnings.warn(note, RuntimeWarning, stacklevel=3)
        return TactileEstimator(), note
    return TactileEstimator.from_pretrained(str(estimator_path)), None


def _policy_variant(policy) -> str | None:
    space = getattr(policy, "observation_space", None)
    if space is None or not hasattr(space, "spaces"):
        return None
    key = schema.OBS_TACTILE_KEY
    k = int(space.spaces[key].shape[0]) if key in space.spaces else 0
    return VARIANT_OF_DIM.get(k)


def _make_env(task: str, variant: str, episode_steps: int | None, randomize: bool):
    import gymnasium as gym

    import vibeact.envs  # noqa: F401  (registers the tasks)
    from vibeact.envs import env_id

    kwargs = {"tactile": variant, "randomize": randomize}
    if episode_steps is not None:
        kwargs["episode_steps"] = int(episode_steps)
    return gym.make(env_id(task), **kwargs).unwrapped


def _device_name(dev) -> str:
    where = getattr(dev, "address", None)
    return f"{type(dev).__name__}({where})" if where is not None else type(dev).__name__


def release_devices(devices, *, raise_errors: bool = True) -> list[str]:
    """Hold, then close, every device — each on its own: a failing ``hold`` or ``close`` of one device does not
    skip the others. The failures are collected; with ``raise_errors`` they are raised after all devices were
    released (a RuntimeError naming each device and call), else returned (and warned about)."""
    errors: list[tuple[str, BaseException]] = []
    for dev in devices:
        for what in ("hold", "close"):
            fn = getattr(dev, what, None)
            if fn is None:
                continue
            try:
                fn()
            except Exception as e:  # keep releasing the others
                errors.append((f"{what}() of {_device_name(dev)}", e))
    msgs = [f"{w} failed: {e!r}" for w, e in errors]
    if errors and raise_errors:
        raise RuntimeError("releasing the real rig: " + "; ".join(msgs)) from errors[0][1]
    if errors:
        warnings.warn("releasing the real rig: " + "; ".join(msgs), RuntimeWarning, stacklevel=2)
    return msgs


def _open_real_devices(real: RealConfig, env, point_cloud):
    """The xArm, LEAP hand, microphones and depth camera of ``real`` (``point_cloud``, when given, is the camera);
    a device that fails to open releases the ones opened before it (held and closed) and the error propagates."""
    from vibeact.deploy import hardware

    opened: list = []
    try:
        arm = hardware.XArmDriver(real.arm_ip)
        opened.append(arm)
        hand = hardware.LeapHandDriver(real.hand_port, current_limit_ma=real.current_limit_ma)
        opened.append(hand)
        mic = hardware.SoundDeviceMicrophones(real.mic_device)
        if point_cloud is None:
            point_cloud = hardware.RealSenseDepthCamera.for_env(real.camera, env)
            opened.append(point_cloud)
            point_cloud.start()
    except BaseException:
        release_devices(opened, raise_errors=False)
        raise
    return arm, hand, mic, point_cloud, tuple(opened)


def _check_outputs(rec: RecordConfig) -> None:
    if rec.dir is not None and Path(rec.dir).exists():
        raise FileExistsError(f"{rec.dir}: the run folder already exists; it is never overwritten")
    if rec.dir is not None and partial_dir(rec.dir).exists():
        raise FileExistsError(RunRecorder.leftover_message(Path(rec.dir)))
    if rec.root is not None and Path(rec.root).exists():
        raise FileExistsError(f"{rec.root}: dataset root already exists; choose a new record.root")


def deploy(
    cfg: DeployConfig,
    *,
    policy=None,
    estimator=None,
    env=None,
    logger=None,
    point_cloud: DepthCameraSource | Callable[[], np.ndarray] | None = None,
    dropouts=(),
) -> DeploySummary:
    """Run a policy with the tactile estimator in the loop and return a :class:`DeploySummary`.

    Parameters
    ----------
    cfg
        The run (:class:`DeployConfig`, checked when it is made).
    policy
        A policy in memory instead of ``cfg.policy``: an SB3 model or a callable ``obs -> action``.
    estimator
        A :class:`~vibeact.estimator.model.TactileEstimator` instead of ``cfg.estimator``.
    env
        A task env instance to use instead of ``cfg.task`` (tests, custom tasks).
    logger
        Object with ``log_step(t, state, tactile, action, audio_block=None)`` (default with ``cfg.viz``:
        :class:`vibeact.viz.live.LiveLogger`).
    point_cloud
        Real backend: the depth camera (a :class:`~vibeact.deploy.interfaces.DepthCameraSource`) instead of the
        RealSense camera of ``cfg.robot.camera``.
    dropouts
        Sim backend: control steps (counted over the run) whose audio block is dropped (tests, drills).
    """
    if not isinstance(cfg, DeployConfig):
        raise TypeError(f"deploy() takes a DeployConfig, got {type(cfg).__name__}")
    rec = cfg.record
    _check_outputs(rec)
    if cfg.backend == "real" and point_cloud is None and cfg.robot.camera.extrinsics is None:
        raise ValueError("backend real needs a depth camera: give --robot.camera.extrinsics=CALIB.json (the "
                         "RealSense camera's calibrated pose) or deploy(point_cloud=...), a DepthCameraSource "
                         "(vibeact.deploy.interfaces); every policy observes a point cloud, and a fixed simulated one "
                         "would hide the object from it")
    task, variant = cfg.task, cfg.variant
    policy_path = cfg.policy if policy is None else policy
    estimator_path = cfg.estimator if estimator is None else estimator
    if _is_path(policy_path):
        if env is not None:
            task = task or _task_of_env(env)
        task, variant = _trained_on(policy_path, task, variant)
    if cfg.torch_threads:
        import torch

        torch.set_num_threads(int(cfg.torch_threads))
    notes: list[str] = []
    policy = _load_policy(policy_path)
    variant = variant or _policy_variant(policy) or (getattr(env, "tactile_variant", None) if env else None) or "full"
    if cfg.tactile_source == "estimated":
        if cfg.smoother and STREAM_FORM[variant] == "dense+smoother":
            raise ValueError(f"smoother=True with a {variant!r} policy would smooth the slip speed twice (the "
                             "variant's own causal smoother is part of its z): drop --smoother")
        why = estimated_variant_error(variant)
        if why is not None:
            raise ValueError(why)
    model, note = _load_estimator(estimator_path, cfg.tactile_source, cfg.backend)
    if note:
        notes.append(note)
    streaming = None
    if model is not None and cfg.tactile_source == "estimated":
        from vibeact.estimator.streaming import StreamingEstimator

        streaming = StreamingEstimator(model, smoother=cfg.smoother)
    if env is None:
        task = task or "cube_rotation"
        env = _make_env(task, variant, cfg.episode_steps, randomize=cfg.backend == "sim")
    else:
        env = env.unwrapped if hasattr(env, "unwrapped") else env
        task = _task_of_env(env)
        if cfg.episode_steps is not None:
            env.episode_steps = int(cfg.episode_steps)
    if env.tactile_variant != variant:
        raise ValueError(f"the env observes tactile variant {env.tactile_variant!r}, the policy {variant!r}")
    space = getattr(policy, "observation_space", None)
    if space is not None and hasattr(space, "spaces"):
        for k, s in env.observation_space.spaces.items():
            if k not in space.spaces or space.spaces[k].shape != s.shape:
                raise ValueError(f"{policy_path}: policy observation {k!r}: expected shape {s.shape} (the env's), "
                                 f"the policy has {space.spaces[k].shape if k in space.spaces else 'none'}")
    if cfg.viz and logger is None:
        try:
            from vibeact.viz.live import LiveLogger

            logger = LiveLogger()
        except Exception as e:  # the viewer is optional
            warnings.warn(f"--viz: no live viewer ({e}); running without", RuntimeWarning, stacklevel=2)
            notes.append(f"viz unavailable: {e}")
    safety_layer = SafetyLayer(cfg.safety, q_lo=env.q_lo, q_hi=env.q_hi)

    sim_rig = None
    devices: tuple = ()
    if cfg.backend == "sim":
        from vibeact.deploy.sim import SimMicrophones, SimRig

        sim_rig = SimRig(env)
        arm, hand = sim_rig.arm, sim_rig.hand
        mic = SimMicrophones(sim_rig, seed=cfg.seed, dropouts=dropouts)
        point_cloud = None
    else:
        env.reset(seed=cfg.seed)  # the shadow env (its model, ranges and action mapping)
        arm, hand, mic, point_cloud, devices = _open_real_devices(cfg.robot, env, point_cloud)

    recorder = None
    run_dir = None
    stall = cfg.stall_timeout_s if cfg.stall_timeout_s is not None else (SIM_STALL_TIMEOUT_S if cfg.backend == "sim"
                                                                        else REAL_STALL_TIMEOUT_S)
    watchdog = Watchdog(loop_timeout_s=stall)
    try:
        if rec.dir is not None:
            recorder = RunRecorder(rec.dir, task=f"{task}: deployment, {cfg.tactile_source} tactile",
                                   objects=env.object_names if cfg.backend == "sim" else (),
                                   truth=cfg.backend == "sim",
                                   metadata={"backend": cfg.backend, "task": task, "tactile_source": cfg.tactile_source,
                                             "variant": variant, "policy": str(policy_path), "seed": cfg.seed,
                                             "estimator": str(estimator_path)})
        loop = ControlLoop(env, arm, hand, mic, policy, estimator=streaming, tactile_source=cfg.tactile_source,
                           safety=safety_layer, watchdog=watchdog, sim=sim_rig, point_cloud=point_cloud,
                           recorder=recorder, logger=logger)
        results = loop.run(cfg.episodes, seed=cfg.seed, progress=cfg.progress)
        if recorder is not None:
            run_dir = recorder.finish()
    except BaseException:
        if recorder is not None:
            recorder.close_partial()  # keeps <run>.partial (what was recorded), never the final name
        release_devices(devices, raise_errors=False)  # the run's error is the one that propagates
        raise
    release_devices(devices)
    dataset_root = None
    if run_dir is not None and rec.root is not None:
        ingest_run(run_dir, rec.repo_id, rec.root, progress=cfg.progress)
        dataset_root = str(rec.root)
    return DeploySummary(
        backend=cfg.backend, task=task, tactile_source=cfg.tactile_source, variant=variant, episodes=results,
        loop=loop.stats.summary(), safety=dict(safety_layer.counts),
        watchdog_events=[e.to_json() for e in watchdog.events], audio=asdict(mic.stats),
        record_dir=str(run_dir) if run_dir is not None else None, dataset_root=dataset_root, notes=notes)


__all__ = ["BACKENDS", "DeployConfig", "DeploySummary", "RealConfig", "RecordConfig", "deploy", "release_devices"]
