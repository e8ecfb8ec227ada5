"""PPO for the rig's tasks: the policy kwargs that plug our extractor into Stable-Baselines3, the paper's
PPO settings, pickle-free save/load, and the parameter count.

The policy is SB3's ``MultiInputActorCriticPolicy`` configured, not forked:

* features: :class:`~vibeact.policy.extractor.VibeActExtractor` (PointNet + proprioception MLP + tactile MLP,
  concatenated), shared by actor and critic;
* symmetric actor and critic heads (``net_arch=dict(pi=h, vf=h)``);
* diagonal Gaussian actions with a state-independent log σ initialised to 0;
* actions clipped to the Box(-1, 1) action space by SB3 (rollout collection and ``predict``).

``python -m vibeact.policy.ppo`` prints the parameter breakdown for the 23-D action space.
"""

from __future__ import annotations

import io
import json
import os
import zipfile
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.policies import MultiInputActorCriticPolicy
from stable_baselines3.common.utils import FloatSchedule

from vibeact.policy.extractor import (
    ACTIVATIONS,
    POINT_CLOUD_KEY,
    PROPRIO_KEY,
    TACTILE_KEY,
    VibeActExtractor,
    activation_class,
)
from vibeact.policy.precision import resolve_device, resolve_precision
from vibeact.tactile import TACTILE_VARIANT_REGISTRY

# ── tasks and tactile variants (task ids: vibeact.envs.TASKS) ───────────────────────────────────
#: Action dimension per task (Table S.3).
TASK_ACTION_DIMS: dict[str, int] = {
    "cracker_climb": 23, "peg_climb": 23, "peg_in_hole": 19, "cube_rotation": 16, "hex_nut_fingers": 19,
}
#: Tactile observation variants in the column order of the paper's table, with the tactile vector width.
TACTILE_VARIANTS: dict[str, int] = {n: v.width for n, v in TACTILE_VARIANT_REGISTRY.items()}
#: Observation sizes of the real envs (23 joint positions + 23 joint targets; 256 points).
PROPRIO_DIM = 46
NUM_POINTS = 256


# ── configuration ──────────────────────────────────────────────────────────────────────────────────
@dataclass
class PolicyArch:
    """Widths of the policy network: 377,199 parameters for the 23-D action space, 11.2 % of them in the shared
    encoder and 88.8 % in the two heads (the paper: ~378K, ~11 % / ~89 %; the widths are our choice, the paper
    gives only these totals; docs/results.md, "PPO throughput")."""

    #: per-point widths: kept narrow, the per-point layers dominate the update cost on a CPU; the pooled
    #: 64-D feature is projected to 256
    pointnet_dims: list[int] = field(default_factory=lambda: [32, 64, 64])
    pointnet_out: int = 256
    proprio_dims: list[int] = field(default_factory=lambda: [128, 64])
    tactile_dims: list[int] = field(default_factory=lambda: [64, 64])
    #: hidden widths of the actor head and, identically, of the critic head
    head_dims: list[int] = field(default_factory=lambda: [256, 256])
    activation: str = "elu"
    log_std_init: float = 0.0


@dataclass
class PPOConfig:
    """The paper's PPO settings (24 envs × 128 steps, minibatch 768, 10 epochs, …, 5M steps)."""

    n_envs: int = 24
    n_steps: int = 128
    #: minibatch size (capped at n_envs * n_steps when fewer envs run)
    batch_size: int = 768
    n_epochs: int = 10
    learning_rate: float = 3e-4
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip_range: float = 0.2
    vf_coef: float = 0.5
    ent_coef: float = 0.01
    target_kl: float | None = 0.02
    max_grad_norm: float = 0.5
    total_steps: int = 5_000_000
    policy: PolicyArch = field(default_factory=PolicyArch)


def policy_kwargs(arch: PolicyArch | None = None, precision: str = "fp32") -> dict[str, Any]:
    """SB3 ``policy_kwargs`` for :class:`MultiInputActorCriticPolicy` with our extractor and heads; one
    extractor serves actor and critic (``share_features_extractor``), so it runs once per minibatch.

    ``precision``: ``"fp32"`` or ``"bf16"`` (the extractor under bfloat16 autocast; see
    :mod:`vibeact.policy.precision` for ``"auto"``)."""
    arch = arch or PolicyArch()
    act = activation_class(arch.activation)
    return dict(
        features_extractor_class=VibeActExtractor,
        features_extractor_kwargs=dict(
            pointnet_dims=list(arch.pointnet_dims), pointnet_out=arch.pointnet_out,
            proprio_dims=list(arch.proprio_dims), tactile_dims=list(arch.tactile_dims), activation=act,
            precision=precision,
        ),
        net_arch=dict(pi=list(arch.head_dims), vf=list(arch.head_dims)),
        activation_fn=act,
        log_std_init=arch.log_std_init,
        share_features_extractor=True,
    )


def make_ppo(env, config: PPOConfig | None = None, seed: int | None = 0, device: str = "auto",
             verbose: int = 0, tensorboard_log: str | None = None, precision: str = "auto") -> PPO:
    """SB3 ``PPO`` on ``env`` (a VecEnv or a single env) with our policy and ``config``'s settings.

    The minibatch is capped at ``env.num_envs * n_steps`` (one rollout) when fewer envs run. ``device``
    ``"auto"`` is CUDA where a GPU is visible; ``precision`` ``"auto"`` is bfloat16 where that device computes it
    natively, float32 elsewhere.
    """
    config = config or PPOConfig()
    device = resolve_device(device)
    precision = resolve_precision(precision, device)
    num_envs = getattr(env, "num_envs", 1)
    batch_size = min(config.batch_size, num_envs * config.n_steps)
    return PPO(
        MultiInputActorCriticPolicy, env,
        learning_rate=config.learning_rate, n_steps=config.n_steps, batch_size=batch_size,
        n_epochs=config.n_epochs, gamma=config.gamma, gae_lambda=config.gae_lambda, clip_range=config.clip_range,
        ent_coef=config.ent_coef, vf_coef=config.vf_coef, max_grad_norm=config.max_grad_norm,
        target_kl=config.target_kl, policy_kwargs=policy_kwargs(config.policy, precision), seed=seed, device=device,
        verbose=verbose, tensorboard_log=tensorboard_log,
    )


# ── save / load without unpickling ─────────────────────────────────────────────────────────────────
#: Our own JSON inside SB3's zip: the architecture, PPO settings and spaces, so loading needs no pickle.
META_NAME = "vibeact_policy.json"


def _space_to_json(space: gym.Space) -> dict[str, Any]:
    if isinstance(space, gym.spaces.Dict):
        return {"type": "Dict", "spaces": {k: _space_to_json(s) for k, s in space.spaces.items()}}
    if isinstance(space, gym.spaces.Box):
        def bound(a: np.ndarray):
            flat = np.unique(a)
            return float(flat[0]) if flat.size == 1 else a.tolist()
        return {"type": "Box", "shape": list(space.shape), "dtype": str(space.dtype),
                "low": bound(space.low), "high": bound(space.high)}
    raise TypeError(f"cannot describe a {type(space).__name__} space (only Dict and Box are used)")


def _space_from_json(d: dict[str, Any]) -> gym.Space:
    if d["type"] == "Dict":
        return gym.spaces.Dict({k: _space_from_json(s) for k, s in d["spaces"].items()})
    shape = tuple(d["shape"])
    dtype = np.dtype(d["dtype"])
    low = np.broadcast_to(np.asarray(d["low"], dtype=dtype), shape).copy()
    high = np.broadcast_to(np.asarray(d["high"], dtype=dtype), shape).copy()
    return gym.spaces.Box(low, high, shape=shape, dtype=dtype)


def save_ppo(model: PPO, path: str | Path, config: PPOConfig | None = None) -> Path:
    """``model.save(path)`` plus our JSON (architecture, settings, spaces) inside the same zip."""
    path = Path(path)
    if path.suffix != ".zip":
        path = path.with_suffix(".zip")
    path.parent.mkdir(parents=True, exist_ok=True)
    # written beside the target and renamed over it: a run killed while saving keeps its previous checkpoint
    tmp = path.with_name(f".{path.stem}.tmp-{os.getpid()}.zip")
    model.save(tmp)
    arch = _arch_of(model)
    meta = {
        "policy": asdict(arch),
        "learning_rate": float(model.learning_rate) if not callable(model.learning_rate) else None,
        "clip_range": float(model.clip_range(1.0)) if callable(model.clip_range) else float(model.clip_range),
        "observation_space": _space_to_json(model.observation_space),
        "action_space": _space_to_json(model.action_space),
        "ppo_config": asdict(config) if config is not None else None,
        "precision": model.policy.features_extractor.precision,
    }
    try:
        with zipfile.ZipFile(tmp, "a") as zf:
            zf.writestr(META_NAME, json.dumps(meta, indent=2))
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def policy_metadata(path: str | Path) -> dict:
    """Our JSON inside a policy zip (architecture, spaces, settings; ``ppo_config`` holds the training recipe's
    config, with ``task`` and ``tactile`` for policies trained by ``recipes/train_policy.py``)."""
    with zipfile.ZipFile(path) as zf:
        if META_NAME not in zf.namelist():
            raise ValueError(f"{path}: no {META_NAME}: not a policy saved by vibeact.policy.ppo.save_ppo")
        return json.loads(zf.read(META_NAME))


def policy_task_and_variant(path: str | Path) -> tuple[str | None, str | None]:
    """(task, tactile variant) a policy zip was trained on, None where its metadata does not say."""
    cfg = policy_metadata(path).get("ppo_config") or {}
    return cfg.get("task"), cfg.get("tactile")


def _arch_of(model: PPO) -> PolicyArch:
    kw = model.policy_kwargs
    fe = kw["features_extractor_kwargs"]
    act = next(name for name, cls in ACTIVATIONS.items() if cls is kw["activation_fn"])
    return PolicyArch(pointnet_dims=list(fe["pointnet_dims"]), pointnet_out=fe["pointnet_out"],
                      proprio_dims=list(fe["proprio_dims"]), tactile_dims=list(fe["tactile_dims"]),
                      head_dims=list(kw["net_arch"]["pi"]), activation=act, log_std_init=kw["log_std_init"])


def load_ppo(path: str | Path, env=None, device: str = "auto", precision: str = "auto", **kwargs) -> PPO:
    """Load a zip written by :func:`save_ppo` with SB3's ``PPO.load``, supplying every object SB3 would
    otherwise unpickle (spaces, policy class and kwargs, schedules) from our JSON instead.

    ``env`` (optional) is attached for further training or evaluation; its spaces must match the saved ones.
    ``device`` and ``precision`` are chosen here as in :func:`make_ppo` (weights are float32 in every case).
    """
    device = resolve_device(device)
    precision = resolve_precision(precision, device)
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no policy checkpoint here (expected an SB3 zip written by save_ppo)")
    with zipfile.ZipFile(path) as zf:
        names = zf.namelist()
        if META_NAME not in names:
            raise ValueError(f"{path}: no {META_NAME} inside; this zip was not written by vibeact.policy.save_ppo")
        meta = json.loads(zf.read(META_NAME))
        data = json.loads(zf.read("data"))
    arch = PolicyArch(**meta["policy"])
    lr = meta["learning_rate"] if meta["learning_rate"] is not None else PPOConfig().learning_rate
    custom: dict[str, Any] = {
        "observation_space": _space_from_json(meta["observation_space"]),
        "action_space": _space_from_json(meta["action_space"]),
        "policy_class": MultiInputActorCriticPolicy,
        "policy_kwargs": policy_kwargs(arch, precision),
        "learning_rate": lr,
        "lr_schedule": FloatSchedule(lr),
        "clip_range": meta["clip_range"],
        "clip_range_vf": None,
        # rollout state: rebuilt by SB3 (env reset, fresh buffers) when learning continues
        "_last_obs": None, "_last_original_obs": None, "_last_episode_starts": None,
        "ep_info_buffer": None, "ep_success_buffer": None, "rollout_buffer_class": None,
    }
    unknown = sorted(k for k, v in data.items() if isinstance(v, dict) and ":serialized:" in v and k not in custom)
    if unknown:
        raise ValueError(f"{path}: field(s) {unknown} of the SB3 'data' entry would need unpickling; "
                         f"vibeact.policy.load_ppo only supplies {sorted(custom)}")
    custom.update(kwargs.pop("custom_objects", {}))
    return PPO.load(path, env=env, device=device, custom_objects=custom, **kwargs)


# ── parameter count ────────────────────────────────────────────────────────────────────────────────
def _n(module) -> int:
    if module is None:
        return 0
    if isinstance(module, torch.nn.Parameter):
        return module.numel()
    return sum(p.numel() for p in module.parameters())


def count_parameters(model) -> dict[str, int]:
    """Parameter breakdown of a PPO model (or its policy): extractor branches, actor, critic, total."""
    policy = getattr(model, "policy", model)
    out: dict[str, int] = {}
    fe = policy.features_extractor
    for key, net in getattr(fe, "branches", {}).items():
        out[f"extractor.{key}"] = _n(net)
    out["extractor"] = _n(fe)
    if not policy.share_features_extractor:
        out["extractor (critic copy)"] = _n(policy.vf_features_extractor)
    out["actor.head"] = _n(policy.mlp_extractor.policy_net)
    out["actor.action_mean"] = _n(policy.action_net)
    out["actor.log_std"] = _n(policy.log_std)
    out["actor"] = out["actor.head"] + out["actor.action_mean"] + out["actor.log_std"]
    out["critic.head"] = _n(policy.mlp_extractor.value_net)
    out["critic.value"] = _n(policy.value_net)
    out["critic"] = out["critic.head"] + out["critic.value"]
    out["total"] = _n(policy)
    return out


def observation_space(tactile_dim: int = 12, proprio_dim: int = PROPRIO_DIM, num_points: int = NUM_POINTS
                      ) -> gym.spaces.Dict:
    """The envs' observation contract (no ``"tactile"`` key when ``tactile_dim`` is 0)."""
    spaces = {
        PROPRIO_KEY: gym.spaces.Box(-np.inf, np.inf, (proprio_dim,), np.float32),
        POINT_CLOUD_KEY: gym.spaces.Box(-np.inf, np.inf, (num_points, 3), np.float32),
    }
    if tactile_dim:
        spaces[TACTILE_KEY] = gym.spaces.Box(-np.inf, np.inf, (tactile_dim,), np.float32)
    return gym.spaces.Dict(spaces)


def build_policy(action_dim: int = 23, tactile_dim: int = 12, arch: PolicyArch | None = None,
                 **space_kwargs) -> MultiInputActorCriticPolicy:
    """The policy network alone (no env, no PPO), for counting and inspection."""
    return MultiInputActorCriticPolicy(
        observation_space(tactile_dim, **space_kwargs), gym.spaces.Box(-1.0, 1.0, (action_dim,), np.float32),
        lr_schedule=FloatSchedule(3e-4), **policy_kwargs(arch),
    )


def parameter_table(action_dim: int = 23, tactile_dim: int = 12, arch: PolicyArch | None = None) -> str:
    counts = count_parameters(build_policy(action_dim, tactile_dim, arch))
    buf = io.StringIO()
    buf.write(f"policy parameters: {action_dim}-D action, proprio {PROPRIO_DIM}, point cloud ({NUM_POINTS}, 3), "
              f"tactile {tactile_dim or 'none'}\n")
    width = max(len(k) for k in counts)
    for k, v in counts.items():
        indent = "  " if "." in k else ""
        buf.write(f"  {indent}{k:<{width}}  {v:>9,d}\n")
    return buf.getvalue()


def main() -> None:
    print(parameter_table(23, 12))
    rows = [(task, a, v, t) for task, a in TASK_ACTION_DIMS.items() for v, t in (("none", 0), ("full", 12))]
    print("total per task and variant:")
    for task, a, v, t in rows:
        print(f"  {task:<16} {a:>2}-D  {v:<5} {count_parameters(build_policy(a, t))['total']:>9,d}")


if __name__ == "__main__":
    main()
