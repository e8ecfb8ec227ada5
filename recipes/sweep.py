"""The paper's grids as Ray Tune trials, on this machine or a Ray cluster.

    # the policy grid: 5 tasks × 6 tactile variants × 3 seeds of recipes/train_policy.py (paper settings)
    python recipes/sweep.py --address=auto --cpus_per_trial=8 --gpus_per_trial=0.25

    # any subset, smaller runs, a local Ray instance on this machine's cores
    python recipes/sweep.py --tasks='[cube_rotation,peg_climb]' --variants='[none,full]' --seeds='[0]' \
        --train.n_envs=2 --train.total_steps=20000 --cpus_per_trial=1

    # the estimator's Table 1 grid (stages × architectures × seeds) with recipes/ablation.py's budget flags
    python recipes/sweep.py --grid=estimator --seeds='[0,1,2]' --estimator.quick=true \
        --estimator.pretrain_dataset.repo_id=... --estimator.pretrain_dataset.root=... \
        --estimator.finetune_dataset.repo_id=... --estimator.finetune_dataset.root=...

Policy grid: one trial per (task, variant, seed) calls ``train_policy.train`` with ``--train.*`` as its settings
and ``output_dir=<runs_dir>/<task>/<variant>/seed<k>`` (the layout ``eval_policy.py`` reads), reports every
periodic evaluation with ``tune.report`` (timesteps, success and drop rate, mean return) together with the run
folder as its checkpoint, and resumes from that checkpoint when Tune restarts it (``--max_failures``).
``--resume=true`` restores the experiment ``<storage>/<name>`` when it exists (its unfinished and failed trials
continue from their checkpoints); under a new ``--name`` it starts a sweep whose trials continue from what their
run folders hold (``last.zip``, up to ``--train.total_steps``). The trials' final numbers are printed as a
table; then ``eval_policy.py`` evaluates every run under ``runs_dir`` into its success table and the per-task
learning-curve figures.

Estimator grid: one trial per (architecture, seed) trains its stages in order (pretrain, then fine-tune; the
joint row trains once), reporting each stage; the rows are then scored and printed as Table 1, mean ± std over
seeds. ``--address`` joins a running cluster (``auto`` or ``HOST:PORT``); without it a local Ray instance
uses this machine's cores. Paths are made absolute: on a cluster they must be on storage every node sees.
"""

from __future__ import annotations

import importlib.util
import shutil
import sys
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import draccus
import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from vibeact.envs import TASK_ENV_IDS
from vibeact.policy.evaluate import format_markdown, read_eval_csv, success_table
from vibeact.policy.ppo import TACTILE_VARIANTS

RECIPES = Path(__file__).resolve().parent


def _recipe(name: str):
    """A sibling recipe as a module (the recipes are scripts, not a package; a trial imports them by path)."""
    key = f"recipe_{name}"
    if key not in sys.modules:
        spec = importlib.util.spec_from_file_location(key, RECIPES / f"{name}.py")
        module = importlib.util.module_from_spec(spec)
        sys.modules[key] = module  # dataclasses resolve string annotations through sys.modules
        spec.loader.exec_module(module)
    return sys.modules[key]


TrainPolicyConfig = _recipe("train_policy").TrainPolicyConfig
AblationConfig = _recipe("ablation").AblationConfig


@dataclass
class SweepConfig:
    #: policy | estimator
    grid: str = "policy"
    tasks: list[str] = field(default_factory=lambda: list(TASK_ENV_IDS))
    variants: list[str] = field(default_factory=lambda: list(TACTILE_VARIANTS))
    seeds: list[int] = field(default_factory=lambda: [0, 1, 2])
    #: a running Ray cluster (auto | HOST:PORT); none: a local Ray instance on this machine's cores
    address: str | None = None
    cpus_per_trial: float = 8.0
    #: fractions share a GPU between trials (0.25: four trials per GPU)
    gpus_per_trial: float = 0.0
    #: 0: as many as the cluster's resources allow
    max_concurrent_trials: int = 0
    #: restarts of a failed trial, each from its last checkpoint
    max_failures: int = 2
    #: continue an earlier sweep: every trial starts from what its run folder holds
    resume: bool = False
    #: Ray Tune's experiment folder (its state and the trials' checkpoints) is <storage>/<name>; a shared path or
    #: a URI (s3://...) on a cluster
    storage: str = "outputs/sweeps"
    name: str = "policy_grid"
    #: policy grid: every trial writes <runs_dir>/<task>/<variant>/seed<k>
    runs_dir: str = "outputs/policies"
    #: the settings of every policy trial (task, tactile, seed and output_dir are set per trial, no progress bars)
    train: TrainPolicyConfig = field(default_factory=TrainPolicyConfig)
    #: episodes per run of the final eval_policy.py table (0: no table, only the trials' own evaluations)
    eval_episodes: int = 20
    #: the estimator grid's datasets and budget (recipes/ablation.py's flags; its seed is set per trial)
    estimator: AblationConfig = field(default_factory=AblationConfig)


# ── policy trials ──────────────────────────────────────────────────────────────────────────────────


class TuneReport(BaseCallback):
    """After each periodic evaluation (a new row of ``eval.csv``): ``tune.report`` it, with the run folder
    (``last.zip``, ``best.zip``, ``eval.csv``) as the trial's checkpoint."""

    def __init__(self, run_dir: Path):
        super().__init__()
        self.run_dir = run_dir
        self.reported = -1

    def _on_training_start(self) -> None:
        csv = self.run_dir / "eval.csv"
        self.reported = read_eval_csv(csv)[-1]["timesteps"] if csv.exists() else -1  # rows a resumed run had

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        self._report()

    def _on_training_end(self) -> None:
        self._report()

    def _report(self) -> None:
        from ray import tune

        csv = self.run_dir / "eval.csv"
        rows = [r for r in read_eval_csv(csv) if r["timesteps"] > self.reported] if csv.exists() else []
        for r in rows:
            self.reported = r["timesteps"]
            keep = ("timesteps", "success_rate", "drop_rate", "mean_return", "std_return")
            tune.report({k: r[k] for k in keep},
                        checkpoint=tune.Checkpoint.from_directory(str(self.run_dir)) if r is rows[-1] else None)


def policy_trial(config: dict[str, Any]) -> None:
    """One (task, variant, seed) run of ``train_policy.train``, resumed from the trial's checkpoint if any."""
    from ray import tune

    train_policy = _recipe("train_policy")
    run_dir = Path(config["runs_dir"]) / config["task"] / config["tactile"] / f"seed{config['seed']}"
    run_dir.mkdir(parents=True, exist_ok=True)
    resume = bool(config["resume"]) and (run_dir / "last.zip").exists()
    ckpt = tune.get_checkpoint()
    if ckpt is not None:  # Tune restarted this trial: its reported state wins over what the folder holds now
        with ckpt.as_directory() as d:
            for f in ("last.zip", "best.zip", "eval.csv"):
                if (Path(d) / f).exists():
                    shutil.copy2(Path(d) / f, run_dir / f)
        resume = True
    cfg = draccus.decode(train_policy.TrainPolicyConfig, {
        **config["train"], "task": config["task"], "tactile": config["tactile"], "seed": config["seed"],
        "output_dir": str(run_dir), "resume": resume, "progress": False})  # no bars in the trials' logs
    train_policy.train(cfg, callbacks=[TuneReport(run_dir)])


# ── estimator trials ───────────────────────────────────────────────────────────────────────────────


def estimator_trial(config: dict[str, Any]) -> None:
    """The stages of one Table 1 architecture (or the joint row) for one seed; reports each stage."""
    from ray import tune

    ablation = _recipe("ablation")
    cfg = draccus.decode(ablation.AblationConfig, {**config["estimator"], "progress": False})
    _, test = ablation.test_split(cfg)
    for stage, report in ablation.train_chain(cfg, config["chain"], config["seed"], test):
        tune.report({"stage": stage, "best_score": float(report.best_score), "best_epoch": report.best_epoch,
                     "samples_per_s": float(report.samples_per_s), "best_dir": str(report.best_dir)})


# ── driver ─────────────────────────────────────────────────────────────────────────────────────────


def _check(cfg: SweepConfig) -> None:
    if cfg.grid not in ("policy", "estimator"):
        raise ValueError(f"--grid={cfg.grid!r}: expected 'policy' or 'estimator'")
    bad = [v for v in cfg.variants if v not in TACTILE_VARIANTS]
    if cfg.grid == "policy" and bad:
        raise ValueError(f"--variants: {bad} are not variants; expected some of {list(TACTILE_VARIANTS)}")
    if not cfg.seeds:
        raise ValueError("--seeds: expected at least one seed")


def run_grid(cfg: SweepConfig, trial_configs: list[dict], trainable, label) -> list:
    """Run ``trainable`` once per config (plain data: it travels to the trials) as Tune trials named
    ``label(config)``; returns Tune's results (one per trial)."""
    import ray
    from ray import tune

    if not ray.is_initialized():
        ray.init(address=cfg.address, include_dashboard=False, configure_logging=False)
    if __name__ != "__main__":  # loaded as a module (tests, notebooks): the trial functions travel by value
        ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])
    # a URI (s3://, gs://) goes to Tune as it is; a path is made absolute (the trials run in other folders)
    storage = cfg.storage if "://" in cfg.storage else str(Path(cfg.storage).resolve())
    experiment = f"{storage.rstrip('/')}/{cfg.name}"
    trainable = tune.with_resources(trainable, {"cpu": cfg.cpus_per_trial, "gpu": cfg.gpus_per_trial})
    if cfg.resume and tune.Tuner.can_restore(experiment):
        tuner = tune.Tuner.restore(experiment, trainable, resume_unfinished=True, resume_errored=True)
    else:
        tuner = tune.Tuner(
            trainable,
            param_space={"trial": tune.grid_search(trial_configs)},
            tune_config=tune.TuneConfig(max_concurrent_trials=cfg.max_concurrent_trials or None,
                                        trial_name_creator=lambda t: label(t.config["trial"]),
                                        trial_dirname_creator=lambda t: f"{label(t.config['trial'])}-{t.trial_id}"),
            run_config=tune.RunConfig(name=cfg.name, storage_path=storage, verbose=1,
                                      failure_config=tune.FailureConfig(max_failures=cfg.max_failures)),
        )
    return list(tuner.fit())


def _unwrap(trainable):
    """Tune's param space nests every trial's settings under ``trial`` (one grid_search over the list)."""
    def trial(config: dict[str, Any]) -> None:
        trainable(config["trial"])

    trial.__name__ = trainable.__name__
    return trial


def sweep_policies(cfg: SweepConfig) -> tuple[dict[tuple[str, str, int], dict], list[str]]:
    """The policy grid; returns each trial's final reported metrics and the names of failed trials."""
    runs_dir = Path(cfg.runs_dir).resolve()
    configs = [{"task": t, "tactile": v, "seed": s, "train": draccus.encode(cfg.train), "runs_dir": str(runs_dir),
                "resume": cfg.resume} for t in cfg.tasks for v in cfg.variants for s in cfg.seeds]
    t0 = time.perf_counter()
    results = run_grid(cfg, configs, _unwrap(policy_trial), lambda c: f"{c['task']}-{c['tactile']}-seed{c['seed']}")
    final, failed = {}, []
    for r in results:
        c = r.config["trial"]
        key = (c["task"], c["tactile"], c["seed"])
        if r.error is not None or not r.metrics:
            failed.append(f"{key[0]}/{key[1]}/seed{key[2]}: {r.error}")
        else:
            final[key] = {**r.metrics, "wall_s": r.metrics.get("time_total_s", float("nan"))}
    print(f"\n{len(final)} of {len(results)} trials finished in {time.perf_counter() - t0:.0f} s")
    return final, failed


def trials_table(final: dict[tuple[str, str, int], dict], tasks: list[str], variants: list[str]) -> str:
    """Success rate [%] of the trials' last periodic evaluation, mean ± std over seeds."""
    results: dict[tuple[str, str], list[float]] = {}
    for (task, variant, _), m in sorted(final.items()):
        results.setdefault((task, variant), []).append(m["success_rate"])
    header, rows = success_table(results, tasks, variants)
    return format_markdown(header, rows)


def main(argv: list[str] | None = None):
    cfg = draccus.parse(SweepConfig, args=argv)
    _check(cfg)
    if cfg.grid == "estimator":
        return sweep_estimator(cfg)
    final, failed = sweep_policies(cfg)
    print("success rate [%] at each trial's last periodic evaluation, mean ± std over seeds")
    print(trials_table(final, cfg.tasks, cfg.variants))
    walls = [m["wall_s"] for m in final.values()]
    if walls:
        print(f"wall time per trial: median {np.median(walls):.1f} s, max {np.max(walls):.1f} s "
              f"({cfg.train.total_steps:,d} steps, {cfg.train.n_envs} envs, {cfg.cpus_per_trial:g} CPUs / "
              f"{cfg.gpus_per_trial:g} GPUs per trial)")
    for line in failed:
        print(f"failed: {line}")
    if cfg.eval_episodes > 0 and final:
        argv = [f"--runs_dir={Path(cfg.runs_dir).resolve()}", f"--episodes={cfg.eval_episodes}",
                f"--device={'cpu' if cfg.gpus_per_trial == 0 else 'auto'}"]
        _recipe("eval_policy").main(argv + ([f"--env_id={cfg.train.env_id}"] if cfg.train.env_id else []))
    return final, failed


def sweep_estimator(cfg: SweepConfig) -> dict[int, dict]:
    """Table 1 over seeds: one trial per (architecture chain, seed), then every row scored and tabulated."""
    ablation = _recipe("ablation")
    est = ablation.apply_quick(replace(cfg.estimator, output_dir=str(Path(cfg.estimator.output_dir).resolve())))
    configs = [{"chain": chain, "seed": s, "estimator": draccus.encode(est)} for chain in ablation.CHAINS
               for s in cfg.seeds]
    name = cfg.name if cfg.name != SweepConfig.name else "estimator_grid"
    results = run_grid(replace(cfg, name=name), configs, _unwrap(estimator_trial),
                       lambda c: f"{c['chain']}-seed{c['seed']}")
    failed = [f"{r.config['trial']['chain']}/seed{r.config['trial']['seed']}: {r.error}"
              for r in results if r.error is not None]
    if failed:
        raise RuntimeError(f"estimator trials failed (rerun with --resume=true): {'; '.join(failed)}")
    ds, test = ablation.test_split(est)
    per_seed = {s: ablation.score_rows(est, ablation.row_checkpoints(est.output_dir, s), ds, test, s)
                for s in cfg.seeds}
    print(f"Table 1 over seeds {sorted(per_seed)} (test episodes {test}):")
    print(ablation.table({row: [per_seed[s][row] for s in sorted(per_seed)] for row in per_seed[min(per_seed)]}))
    return per_seed


if __name__ == "__main__":
    from vibeact.cli import run_recipe

    raise SystemExit(run_recipe(main))
