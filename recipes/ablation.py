"""The paper's Table 1: pretraining, joint training and staged training with three architectures.

    python recipes/ablation.py \
        --pretrain_dataset.repo_id=vibeact/vibeact_synth_fixed \
        --pretrain_dataset.root=outputs/demo/vibeact_synth_fixed_labelled \
        --finetune_dataset.repo_id=vibeact/vibeact_synth_moving \
        --finetune_dataset.root=outputs/demo/vibeact_synth_moving_labelled --quick=true

Rows (every row is scored on the same held-out **test** episodes of the fine-tune set):

    PT        pretrain only (IE+IH), on the pretraining set
    JT        joint training (IE+IH) on both sets
    ST IE+IH  pretrain, then fine-tune: the full model (reuses the PT checkpoint)
    ST SE+SH  the same with one shared encoder and shared heads
    ST SE+IH  the same with one shared encoder and independent heads
    probe     the linear probe (log-mel band statistics, vibeact.estimator.probe) fitted on the fine-tune
              set's training episodes of ST IE+IH with its feature statistics (``--probe=false`` drops it)

Episodes: ``--test_fraction`` of the fine-tune set's episodes (drawn once with ``--test_seed``) are the test
episodes; no run trains or validates on them. Each run picks its checkpoint on its own validation episodes
(``--val_fraction`` of what remains of its training set, drawn with the run's seed). Every row is trained once
per seed of ``--seeds`` and the table gives mean ± sample std over the seeds. ``--resume=true`` continues an
interrupted ablation: every stage resumes from its ``last/`` folder and a finished stage is not retrained, so
seeds run as separate jobs (one ``--seeds=[k]`` each, or one output directory per job whose ``seed{k}``
folders are gathered into one) are scored into one table by a last call with every seed and ``--resume=true``.
``--score_only=true`` trains nothing and scores each row over the seeds whose stages of that row have finished
(the table names them), e.g. when a budget ran out part-way through a seed. A row's score is kept in its stage's
``scores.json`` and read back while its checkpoint, the fine-tune set, the test episodes and the scoring stride
are unchanged (the probe's: also its stride, seed and ``--val_fraction``), so adding a seed scores only that
seed's rows; ``SCORE_FORMAT`` is part of the key and is bumped when the scoring code changes what it counts.

Defaults are the paper's budget (100 epochs per stage, 3e-4 / 3e-5, all frames, 3 seeds); ``--quick=true`` is a
minute-scale smoke run whose numbers say nothing about the method; ``--budget=cpu`` gives every stage the CPU
preset of ``train.BUDGETS`` (step counts, rates, sampling, slip weight; docs/estimator.md). The budget is
printed with the table.
"""

from __future__ import annotations

import copy
import hashlib
import json
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import draccus
import numpy as np

from vibeact import schema
from vibeact.data.meta import atomic_write_json
from vibeact.data.training import split_episodes
from vibeact.errors import VibeactDataError
from vibeact.estimator.checkpoint import CONFIG_FILE, WEIGHTS_FILE
from vibeact.estimator.model import TactileEstimator
from vibeact.estimator.probe import fit_probe_on_episodes
from vibeact.estimator.train import (
    DEFAULT_LR,
    STATE_FILE,
    DatasetConfig,
    Evaluation,
    TrainConfig,
    TrainReport,
    budget,
    evaluate_all,
    open_config_dataset,
    resolve_device,
    train,
    training_split,
)
from vibeact.metrics import UNDEFINED, FingerScores, fmt, summarize

ROWS = ("PT", "JT", "ST IE+IH", "ST SE+SH", "ST SE+IH")
PROBE_ROW = "probe"
#: the scores of a stage's rows, beside its checkpoints (score_rows)
SCORES_FILE = "scores.json"
#: part of every kept score's key: bump it when what evaluate_all counts (or the probe's fit) changes, so that
#: scores kept by older code are not read back
SCORE_FORMAT = 1


@dataclass
class AblationConfig:
    pretrain_dataset: DatasetConfig = field(default_factory=DatasetConfig)
    finetune_dataset: DatasetConfig = field(default_factory=DatasetConfig)
    epochs: int = 100  # per stage
    pretrain_lr: float = DEFAULT_LR["pretrain"]
    finetune_lr: float = DEFAULT_LR["finetune"]
    batch_size: int = 64
    frames_per_episode: int | None = None
    frame_stride: int = 1
    val_frame_stride: int = 1
    #: frame stride of the final scoring on the fine-tune set's test episodes
    eval_frame_stride: int = 1
    stats_windows: int = 2048
    #: fine-tune set episodes held out as the test episodes (drawn once with test_seed)
    test_fraction: float = 0.2
    test_seed: int = 0
    #: validation episodes (checkpoint selection) per run, out of its training set's remaining episodes
    val_fraction: float = 0.2
    #: every row is trained once per seed; the table gives mean ± std over them
    seeds: list[int] = field(default_factory=lambda: [0, 1, 2])
    output_dir: str = "outputs/estimator/ablation"
    device: str = "auto"
    progress: bool = True
    #: a named budget of ``train.BUDGETS`` (``cpu``) for every stage instead of the paper's epochs and learning
    #: rates (explicit flags other than epochs and the learning rates still win)
    budget: str | None = None
    #: continue every stage from its last/ folder (a finished stage is not retrained)
    resume: bool = False
    #: train nothing: score the rows whose stages have finished, each over the seeds that have it
    score_only: bool = False
    #: the linear-probe row, and the stride of its training windows (every k-th frame)
    probe: bool = True
    probe_frame_stride: int = 5
    #: minute-scale preset: 1 epoch per stage, 12 frames per episode, batch 16, every 10th frame scored
    quick: bool = False


QUICK = {"epochs": 1, "frames_per_episode": 12, "batch_size": 16, "stats_windows": 128, "val_frame_stride": 20,
         "eval_frame_stride": 10}


@dataclass
class AblationResult:
    """Every row's evaluations on the test episodes, one per seed, and the training reports."""

    test_episodes: list[int]
    seeds: list[int]
    rows: dict[str, list[Evaluation]]
    reports: dict[int, dict[str, TrainReport]]


def stage(cfg: AblationConfig, seed: int, name: str, test: list[int], **kw) -> TrainConfig:
    """One training run of the ablation, sharing its budget; the test episodes held out."""
    if cfg.budget:
        kw["lr"] = None  # the budget's per-stage rate
    tc = TrainConfig(epochs=cfg.epochs, batch_size=cfg.batch_size, frames_per_episode=cfg.frames_per_episode,
                       frame_stride=cfg.frame_stride, val_frame_stride=cfg.val_frame_stride,
                       stats_windows=cfg.stats_windows, val_fraction=cfg.val_fraction, device=cfg.device,
                       seed=seed, progress=cfg.progress, output_dir=str(Path(cfg.output_dir) / f"seed{seed}" / name),
                       audio_cache_dir=str(Path(cfg.output_dir) / "audio_cache"),
                       test_dataset=copy.copy(cfg.finetune_dataset), test_episodes=list(test),
                       **{"resume": cfg.resume, **kw})
    return budget(tc, cfg.budget) if cfg.budget else tc


#: the trained chains (recipes/sweep.py runs one trial per chain and seed): an architecture is pretrained then
#: fine-tuned; the joint row trains once
CHAINS = ("ie_ih", "se_sh", "se_ih", "joint")
TAGS = {"ie_ih": "IE+IH", "se_sh": "SE+SH", "se_ih": "SE+IH"}


def apply_quick(cfg: AblationConfig) -> AblationConfig:
    """The ``--quick`` preset, where a field still holds its default."""
    if cfg.quick:
        defaults = AblationConfig()
        for k, v in QUICK.items():
            if getattr(cfg, k) == getattr(defaults, k):
                setattr(cfg, k, v)
    return cfg


def test_split(cfg: AblationConfig):
    """The fine-tune dataset and its held-out test episodes (drawn once with ``test_seed``)."""
    ds = open_config_dataset(cfg.finetune_dataset, Path(cfg.output_dir) / "audio_cache")
    test = split_episodes(ds.num_episodes, cfg.test_fraction, cfg.test_seed)[1]
    if not test or ds.num_episodes - len(test) < 2:
        raise VibeactDataError("too few episodes for test, validation and training episodes", file=ds.root,
                               field="episodes", expected="at least 3 episodes and test_fraction > 0",
                               found=f"{ds.num_episodes} episodes, test_fraction {cfg.test_fraction}")
    return ds, test


def train_chain(cfg: AblationConfig, chain: str, seed: int, test: list[int]) -> Iterator[tuple[str, TrainReport]]:
    """Train the stages of one chain for one seed in order, yielding ``(stage name, report)`` as each finishes."""
    pre, fin = cfg.pretrain_dataset, cfg.finetune_dataset
    if chain == "joint":
        yield "joint IE+IH", train(stage(cfg, seed, "joint_ie_ih", test, stage="joint", dataset=pre,
                                         finetune_dataset=copy.copy(fin), variant="ie_ih", lr=cfg.pretrain_lr))
        return
    r = train(stage(cfg, seed, f"pretrain_{chain}", test, stage="pretrain", dataset=pre, variant=chain,
                    lr=cfg.pretrain_lr))
    yield f"pretrain {TAGS[chain]}", r
    # a fine-tune saved before its pretraining was (re)trained in this call started from other weights
    resume = cfg.resume and not np.isfinite(r.samples_per_s)
    yield f"finetune {TAGS[chain]}", train(stage(cfg, seed, f"finetune_{chain}", test, stage="finetune",
                                                 dataset=fin, init_from=str(r.best_dir), lr=cfg.finetune_lr,
                                                 resume=resume))


def row_checkpoints(output_dir: str | Path, seed: int) -> dict[str, Path]:
    """The best checkpoint of every Table 1 row of one seed (PT is the pretraining stage of ST IE+IH)."""
    out = Path(output_dir) / f"seed{seed}"
    return {"PT": out / "pretrain_ie_ih" / "best", "JT": out / "joint_ie_ih" / "best",
            **{f"ST {tag}": out / f"finetune_{chain}" / "best" for chain, tag in TAGS.items()}}


def finished(tc: TrainConfig) -> bool:
    """Whether the stage ``tc`` has run to the end of *its* schedule (``max_steps``, else ``epochs``; its
    ``last/`` state), so a run to a shorter schedule than this call's does not count."""
    path = Path(tc.output_dir) / "last" / STATE_FILE
    if not path.is_file():
        return False
    state = json.loads(path.read_text())
    if tc.max_steps is not None:
        return int(state["step"]) >= tc.max_steps
    return int(state["epoch"]) >= tc.epochs


def finished_rows(cfg: AblationConfig, seed: int, test: list[int]) -> list[str]:
    """The rows of one seed whose every stage has finished this call's schedule (an ST row: its pretraining
    and fine-tune; the probe: ST IE+IH's)."""
    stages = {"PT": ["pretrain_ie_ih"], "JT": ["joint_ie_ih"],
              **{f"ST {tag}": [f"pretrain_{chain}", f"finetune_{chain}"] for chain, tag in TAGS.items()},
              PROBE_ROW: ["pretrain_ie_ih", "finetune_ie_ih"]}

    def done(name: str) -> bool:
        return finished(stage(cfg, seed, name, test, stage=name.split("_")[0], dataset=cfg.pretrain_dataset))

    return [row for row, names in stages.items() if all(done(n) for n in names)]


def probe_for(cfg: AblationConfig, seed: int, runs: dict[str, Path], ds, test: list[int]):
    """The probe row's model of one seed: fitted on the training episodes of the seed's ST IE+IH fine-tune
    (the same split its network trained on) with that checkpoint's feature statistics."""
    net = TactileEstimator.from_pretrained(str(runs["ST IE+IH"]))
    tc = stage(cfg, seed, "finetune_ie_ih", test, stage="finetune", dataset=cfg.finetune_dataset)
    episodes = training_split(tc, cfg.finetune_dataset, ds)[0]
    return fit_probe_on_episodes(ds, episodes, net.stats, cfg.probe_frame_stride, seed)


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def read_scores(store: Path) -> dict[str, dict]:
    """The kept scores of ``store``; a damaged file, or entries of another layout, count as none kept (they are
    scored again and the file rewritten)."""
    if not store.is_file():
        return {}
    try:
        kept = json.loads(store.read_text())
        for raw in kept.values():
            Evaluation.from_json(raw)
    except (ValueError, KeyError, TypeError, AttributeError):
        return {}
    return kept


def score_key(cfg: AblationConfig, row: str, checkpoint: Path, ds, test: list[int], seed: int | None) -> str:
    """What a row's score depends on: its checkpoint's weights and config (the probe: ST IE+IH's, with the
    probe's stride, seed and ``val_fraction``, which choose its training episodes), the fine-tune set's content
    (``meta/vibeact.json``: its content version and history), the test episodes, the scoring stride and
    :data:`SCORE_FORMAT`. Batch size, device and threads are left out: they change only rounding."""
    parts = {"format": SCORE_FORMAT, "row": row, "weights": _sha256(checkpoint / WEIGHTS_FILE),
             "config": _sha256(checkpoint / CONFIG_FILE),
             "dataset": ds.repo_id, "meta": _sha256(Path(ds.root) / schema.VIBEACT_META_PATH), "test": list(test),
             "eval_frame_stride": cfg.eval_frame_stride}
    if row == PROBE_ROW:
        parts |= {"probe_frame_stride": cfg.probe_frame_stride, "seed": seed, "val_fraction": cfg.val_fraction}
    return hashlib.sha256(json.dumps(parts, sort_keys=True).encode()).hexdigest()


def score_rows(cfg: AblationConfig, runs: dict[str, Path], ds, test: list[int],
               seed: int | None = None, only: list[str] | None = None) -> dict[str, Evaluation]:
    """Every row's checkpoint (or the rows ``only``) scored on the fine-tune set's test episodes (with ``seed``
    and ``cfg.probe``, the probe row too). A score is kept in ``scores.json`` beside its stage's checkpoint under
    :func:`score_key` and read back while nothing it depends on has changed, so a table over more seeds, or
    rescored after one stage is retrained, scores only what is new."""
    device = resolve_device(cfg.device)
    want = [*ROWS, PROBE_ROW] if only is None else only
    wanted = [row for row in ROWS if row in want]
    if cfg.probe and seed is not None and PROBE_ROW in want:
        wanted.append(PROBE_ROW)
    out: dict[str, Evaluation] = {}
    for row in wanted:
        ckpt = runs["ST IE+IH" if row == PROBE_ROW else row]
        store = ckpt.parent / SCORES_FILE
        key = score_key(cfg, row, ckpt, ds, test, seed)
        kept = read_scores(store)
        if key in kept:
            out[row] = Evaluation.from_json(kept[key])
            continue
        model = probe_for(cfg, seed, runs, ds, test) if row == PROBE_ROW else \
            TactileEstimator.from_pretrained(str(ckpt))
        out[row] = evaluate_all(model.to(device), ds, test, frame_stride=cfg.eval_frame_stride,
                                batch_size=cfg.batch_size, device=device, progress=cfg.progress)
        atomic_write_json(store, {**kept, key: out[row].to_json()})
    return out


def main(argv: list[str] | None = None) -> AblationResult:
    cfg = apply_quick(draccus.parse(AblationConfig, args=argv))
    if not cfg.seeds:
        raise ValueError("--seeds: give at least one seed")
    ds, test = test_split(cfg)
    rows: dict[str, list[Evaluation]] = {row: [] for row in (*ROWS, *([PROBE_ROW] if cfg.probe else []))}
    reports: dict[int, dict[str, TrainReport]] = {}
    scored: dict[str, list[int]] = {row: [] for row in rows}
    for seed in cfg.seeds:
        only = finished_rows(cfg, seed, test) if cfg.score_only else None
        if not cfg.score_only:
            reports[seed] = dict(kv for chain in CHAINS for kv in train_chain(cfg, chain, seed, test))
        for row, ev in score_rows(cfg, row_checkpoints(cfg.output_dir, seed), ds, test, seed, only).items():
            rows[row].append(ev)
            scored[row].append(seed)
    rows = {row: evs for row, evs in rows.items() if evs}
    if not rows:
        raise VibeactDataError("no finished row to score", file=Path(cfg.output_dir),
                               expected="a stage whose last/ state is at its max_steps or last epoch",
                               found=f"seeds {list(cfg.seeds)}")
    result = AblationResult(test, list(cfg.seeds), rows, reports)

    every = [r for per_seed in reports.values() for r in per_seed.values()]
    frames = {k: r.train_frames_per_epoch for k, r in next(iter(reports.values()), {}).items()}
    rates = [r.samples_per_s for r in every if np.isfinite(r.samples_per_s)]  # resumed stages did not train
    speed = f"{np.mean(rates):.1f}" if rates else UNDEFINED
    what = (f"--budget={cfg.budget} (train.BUDGETS)" if cfg.budget
            else f"{cfg.epochs} epoch(s) per stage, lr {cfg.pretrain_lr:g} / {cfg.finetune_lr:g}")
    print(f"\nTable 1 (budget: {what}, "
          f"batch {cfg.batch_size}, frames/episode {cfg.frames_per_episode or 'all'}, stride {cfg.frame_stride}; "
          + ("training frames per epoch: " + ", ".join(f"{k} {v}" for k, v in frames.items())
             + f"; {speed} training samples/s (stages trained in this call)" if frames
             else "nothing trained (--score_only)") + f"; seeds {list(cfg.seeds)})")
    ev0 = next(iter(rows.values()))[0]
    val = sorted({e for r in every for e in r.val_episodes}) if every else "each run's own"
    print(f"scored on {ds.repo_id} test episodes {test} (never trained or validated on; validation episodes "
          f"used for checkpoint selection: {val}): {ev0.frames} frames"
          + (f" (every {ev0.frame_stride}th)" if ev0.frame_stride > 1 else "")
          + "; onset F1 ±1 frame; MAE over reference-slipping frames")
    print(table(rows, {row: scored[row] for row in rows}))
    return result


def support_line(name: str, scores: list[FingerScores]) -> str:
    """The per-finger support of one reference: onset events and slipping frames."""
    pairs = list(zip(schema.FINGERS, scores, strict=True))
    return (f"support {name}: onset events " + ", ".join(f"{f} {s.onset_events}" for f, s in pairs)
            + "; slipping frames " + ", ".join(f"{f} {s.slipping_frames}" for f, s in pairs))


def mean_std(values: list[float]) -> str:
    """``mean ± sample std`` of the defined values (one value: the value; none: ``–``)."""
    v = np.array([x for x in values if not np.isnan(x)])
    if len(v) == 0:
        return UNDEFINED
    if len(v) == 1:
        return fmt(float(v[0]))
    return f"{fmt(float(v.mean()))} ± {fmt(float(v.std(ddof=1)))}"


#: The table's columns: (header, Summary field, finger-count field of a per-finger mean).
COLUMNS = (("onset pooled", "onset_f1_pooled", None), ("onset mean (n)", "onset_f1", "onset_fingers"),
           ("slip pooled", "slip_f1_pooled", None), ("slip mean (n)", "slip_f1", "slip_fingers"),
           ("MAE mm/s", "slip_mae_pooled_mm_s", None))


def _cells(evals: list[Evaluation], reference: str) -> list[str]:
    scores = [getattr(ev, reference) for ev in evals]
    if any(s is None for s in scores):
        return [UNDEFINED] * len(COLUMNS)
    sums = [summarize(s) for s in scores]
    out = []
    for _, key, count in COLUMNS:
        text = mean_std([getattr(m, key) for m in sums])
        if count is not None:
            ns = sorted({getattr(m, count) for m in sums})
            text += f" ({ns[0]})" if len(ns) == 1 else f" ({ns[0]}-{ns[-1]})"
        out.append(text)
    return out


def table(rows: dict[str, list[Evaluation]], seeds: dict[str, list[int]] | None = None) -> str:
    """Per row, against the labels and then the world truth: pooled F1s, the per-finger means (over the n
    fingers with a defined score) and the pooled MAE, each mean ± std over the seeds (``seeds``: which, per
    row, named when the rows differ); the support above."""
    first = next(iter(rows.values()))[0]
    lines = [support_line("vs labels", first.labels)]
    if first.truth is not None:
        lines.append(support_line("vs world truth", first.truth))
    cells = {row: _cells(evals, "labels") + _cells(evals, "truth") for row, evals in rows.items()}
    heads = [h for h, _, _ in COLUMNS] * 2
    widths = [max(len(h), *(len(c[i]) for c in cells.values())) for i, h in enumerate(heads)]
    k = len(COLUMNS)
    left = sum(widths[:k]) + k - 1
    right = sum(widths[k:]) + k - 1
    lines.append(f"{'':<10} | {'vs labels':^{left}} | {'vs world truth':^{right}}")

    def line(name: str, items: list[str]) -> str:
        parts = [f"{x:>{w}}" for x, w in zip(items, widths, strict=True)]
        return f"{name:<10} | {' '.join(parts[:k])} | {' '.join(parts[k:])}"

    lines.append(line("row", heads))
    lines.append("-" * len(lines[-1]))
    lines += [line(row, c) for row, c in cells.items()]
    counts = {len(evals) for evals in rows.values()}
    if len(counts) == 1 and (seeds is None or len({tuple(v) for v in seeds.values()}) == 1):
        over = f"{counts.pop()} seed(s)"
    else:
        over = "the seeds " + "; ".join(f"{row} {seeds[row] if seeds else len(evals)}" for row, evals in rows.items())
    lines.append(f"mean ± sample std over {over}; (n) = fingers with a defined score; {UNDEFINED} = "
                 "nothing to find and nothing found")
    return "\n".join(lines)


if __name__ == "__main__":
    from vibeact.cli import run_recipe

    raise SystemExit(run_recipe(main))
