"""Training and evaluation of the tactile estimator: pretrain, fine-tune and joint training.

Stages (``TrainConfig.stage``)

``"pretrain"``  one dataset (the fixed-object set), from scratch, lr 3e-4
``"finetune"``  from the ``init_from`` checkpoint (weights and feature statistics), lr 3e-5
``"joint"``     ``dataset`` and ``finetune_dataset`` together, from scratch, lr 3e-4

Everything else follows the paper (``docs/design.md``): AdamW, cosine decay of the learning rate per optimizer
step to 0 over all epochs, 100 epochs, threshold 0.5, :class:`~vibeact.estimator.losses.TactileLoss`.

Data
    Episodes are split into train / validation with :func:`~vibeact.data.training.split_episodes` (no
    episode in both). Samples come from :class:`~vibeact.data.training.AudioWindowDataset` over datasets
    opened with a decoded-audio cache (``audio_cache_dir``). **Frame subsampling**: a full epoch is one sample
    per frame, about 20 samples/s for the full model on a 2-core CPU (a few hundred on a GPU), so CPU runs use
    ``frames_per_episode`` (a fresh random draw of that many frames of each training episode every epoch) or
    ``frame_stride`` (every k-th frame, with a random offset per episode and epoch). Validation uses
    ``val_frame_stride`` (every k-th frame of each validation episode, in order; onset events are then
    matched on the subsampled series, so ±1 frame means ±k frames of the dataset).

Normalisation
    :class:`~vibeact.audio.features.FeatureStats` are computed from ``stats_windows`` random windows of the
    training split and stored in the model (its checkpoint config). Fine-tuning keeps the checkpoint's
    statistics (``refit_stats=True`` recomputes them on the fine-tune set).

Checkpoints (``output_dir``)
    ``best/``  ``save_pretrained`` of the epoch with the highest validation score
               :func:`vibeact.metrics.selection_score` (pooled onset F1 + pooled slip F1 vs labels, which a
               constant predictor cannot win; ties: the lower validation loss, then the earlier epoch). The
               validation frames must hold onset events or slipping frames; a run whose validation split
               holds none is refused before it trains. Without a validation split (``val_fraction=0``) the
               last epoch is the best.
    ``last/``  ``save_pretrained`` of the last finished epoch, plus ``training_state.json`` (epoch, step,
               scheduler state, optimizer hyper-parameters, history, best score) and
               ``optimizer.safetensors`` (the AdamW moments). No pickle anywhere: ``resume=True`` reads
               these two files and continues with the next epoch (and starts afresh when ``last/`` holds
               no training state; the run's other settings come from the command line, not the state).

Determinism
    The batch order of epoch ``k`` depends only on ``(seed, k)`` and the dropout RNG is re-seeded from
    ``(seed, k)`` at the start of every epoch, so a resumed run repeats an uninterrupted one (on the same
    device and thread count).
"""

from __future__ import annotations

import contextlib
import json
import math
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

import numpy as np
import torch

from vibeact import schema, tactile
from vibeact.audio.features import FeatureStats, compute_feature_stats
from vibeact.data.dataset import VibeactDataset, open_dataset
from vibeact.data.training import AudioWindowDataset, split_episodes
from vibeact.errors import VibeactDataError
from vibeact.estimator.augment import AugmentConfig, Augmenter, no_event_frames
from vibeact.estimator.losses import LossWeights, TactileLoss
from vibeact.estimator.model import VARIANTS, TactileEstimator
from vibeact.metrics import FingerScores, fmt, rising_edges, score_table, selection_score, summarize

STAGES = ("pretrain", "finetune", "joint")
#: The paper's learning rates per stage.
DEFAULT_LR = {"pretrain": 3e-4, "finetune": 3e-5, "joint": 3e-4}
STATE_FILE = "training_state.json"
OPTIMIZER_FILE = "optimizer.safetensors"
LABEL_SAMPLE_KEYS = schema.ESTIMATOR_LABEL_KEYS


@dataclass
class DatasetConfig:
    """Where a dataset lives (LeRobot's ``--dataset.repo_id / .root / .revision``)."""

    repo_id: str = ""
    root: str | None = None
    revision: str | None = None


@dataclass
class TrainConfig:
    """One estimator training run (defaults: the paper's)."""

    #: pretrain | finetune | joint
    stage: str = "pretrain"
    #: the training set (pretrain: fixed-object set; finetune: the fine-tune set; joint: the pretraining set)
    dataset: DatasetConfig = field(default_factory=DatasetConfig)
    #: joint only: the fine-tune set trained together with ``dataset``
    finetune_dataset: DatasetConfig | None = None
    #: episodes of ``test_dataset`` that neither training nor validation may see (the test episodes a recipe
    #: reports); applied to every training dataset that is ``test_dataset``
    test_episodes: list[int] | None = None
    test_dataset: DatasetConfig | None = None
    #: finetune: checkpoint folder or Hub id to start from
    init_from: str | None = None
    #: ie_ih (the paper's model) | se_ih | se_sh; ignored by finetune (the checkpoint's variant)
    variant: str = "ie_ih"
    epochs: int = 100
    #: None: the stage's default (3e-4 pretrain / joint, 3e-5 finetune)
    lr: float | None = None
    weight_decay: float = 0.01
    batch_size: int = 64
    val_fraction: float = 0.1
    #: training frames drawn per episode and epoch (None: all, subject to frame_stride); CPU runs need this
    frames_per_episode: int | None = None
    #: every k-th training frame (random offset per episode and epoch)
    frame_stride: int = 1
    #: every k-th validation frame
    val_frame_stride: int = 1
    #: validate every n epochs (and always after the last)
    val_every: int = 1
    #: the same training frames every epoch (the stride's offset and the per-episode draw fixed by the seed),
    #: so that the feature cache serves every epoch after the first; off: a fresh draw per epoch
    fixed_frames: bool = False
    #: event-aware sampling: every frame with an onset label (any finger) is added this many times more per
    #: epoch (onsets are 0.1-1 % of the frames; 0 = off)
    onset_repeat: int = 0
    #: positive-class weight of the slip BCE (None: the paper's 0.5); a short run on data with 1-10 % slipping
    #: frames needs more to lift the slip logits above 0 (docs/estimator.md, "CPU budget")
    slip_pos_weight: float | None = None
    #: stop after this many optimizer steps (the schedule spans them; None: epochs × steps per epoch)
    max_steps: int | None = None
    #: linear learning-rate warm-up over this many steps before the cosine decay
    warmup_steps: int = 0
    #: windows of the training split used for the feature statistics
    stats_windows: int = 2048
    #: finetune: recompute the feature statistics on the fine-tune set instead of keeping the checkpoint's
    refit_stats: bool = False
    threshold: float = 0.5
    onset_tolerance: int = 1
    output_dir: str = "outputs/estimator/train"
    #: decoded-audio cache (None: <output_dir>/../audio_cache)
    audio_cache_dir: str | None = None
    #: auto (cuda when available) | cpu | cuda | cuda:N
    device: str = "auto"
    #: auto (bfloat16 autocast on a CPU with native bf16 matmul, AMX / AVX512-BF16; float32 elsewhere, the
    #: CUDA path included) | float32 | bfloat16. Validation runs in the same precision.
    precision: str = "auto"
    #: keep every window's features (normalised log-mel, amplitude scalars) and labels after their first
    #: computation and reuse them in later epochs and validations; valid because no augmentation changes a
    #: window's audio and the feature statistics are fixed for the run
    cache_features: bool = True
    #: memory cap of that cache [MiB] (about 39 KiB per window); windows beyond it are recomputed each time
    feature_cache_mib: int = 4096
    #: ManiWAV-style augmentation of the training windows (off: the paper); with its audio-level transforms on,
    #: training windows bypass the feature cache
    augment: AugmentConfig = field(default_factory=AugmentConfig)
    resume: bool = False
    #: stop after this many epochs in this call (time-sliced jobs; resume=True continues the schedule)
    stop_after: int | None = None
    seed: int = 0
    progress: bool = True


@dataclass
class TrainReport:
    """What a training run did."""

    output_dir: Path
    best_dir: Path
    last_dir: Path
    epochs_done: int
    best_epoch: int
    best_score: float
    history: list[dict]
    train_frames_per_epoch: int
    val_frames: int
    samples_per_s: float
    #: per training dataset: the episodes trained on; and the validation episodes (of the last dataset)
    train_episodes: list[list[int]] = field(default_factory=list)
    val_episodes: list[int] = field(default_factory=list)

    def table(self) -> str:
        head = (f"{'epoch':>5} {'lr':>9} {'train loss':>10} {'val loss':>9} {'onset F1':>9} {'slip F1':>8} "
                f"{'MAE mm/s':>9} {'score':>6} {'samples/s':>9}")
        rows = [head, "-" * len(head)]
        for h in self.history:
            val = (f"{h['val_loss']:9.4f} {fmt(h['onset_f1_pooled'], 9)} {fmt(h['slip_f1_pooled'], 8)} "
                   f"{fmt(h['slip_mae_pooled_mm_s'], 9, 2)} {fmt(h['score'], 6)}"
                   if "val_loss" in h else f"{'':>9} {'':>9} {'':>8} {'':>9} {'':>6}")
            rows.append(f"{h['epoch']:>5} {h['lr']:9.2e} {h['train_loss']:10.4f} {val} {h['samples_per_s']:9.1f}")
        support = next((h for h in self.history if "onset_events" in h), None)
        rows.append("validation scores vs labels, pooled over fingers"
                    + (f" (support: {support['onset_events']} onset events, {support['slipping_frames']} slipping "
                       "frames)" if support else ""))
        rows.append(f"best epoch {self.best_epoch} (score {fmt(self.best_score)} = pooled onset F1 + pooled slip "
                    f"F1); {self.train_frames_per_epoch} training frames/epoch, {self.val_frames} validation frames")
        return "\n".join(rows)


# ── helpers ────────────────────────────────────────────────────────────────────────────────────────────


def resolve_device(device: str) -> torch.device:
    if device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(device)


def default_cache_dir(output_dir: str | Path) -> Path:
    return Path(output_dir).resolve().parent / "audio_cache"


def open_config_dataset(cfg: DatasetConfig, audio_cache_dir: str | Path | None) -> VibeactDataset:
    ds = open_dataset(cfg.repo_id, cfg.root, cfg.revision, audio_cache_dir=audio_cache_dir)
    if not ds.has_labels:
        raise VibeactDataError("dataset has no labels", file=ds.root, field=schema.LABEL_ONSET_KEY,
                               expected="a labelled dataset (vibeact label)")
    return ds


def same_dataset(a: DatasetConfig, b: DatasetConfig) -> bool:
    """Whether two dataset configs name the same dataset (repo id, resolved root, revision)."""
    def root(c: DatasetConfig) -> str | None:
        return str(Path(c.root).resolve()) if c.root else None
    return (a.repo_id, root(a), a.revision) == (b.repo_id, root(b), b.revision)


def label_params(ds: VibeactDataset) -> tactile.TactileParams:
    """The tactile parameters of the dataset's last labelling run (defaults if it has none)."""
    for entry in reversed(ds.meta.history):
        if entry.get("op") == "label":
            return tactile.TactileParams(**entry["params"]["tactile"])
    return tactile.TactileParams()


def cosine_factor(step: int, total: int, warmup: int = 0) -> float:
    """Linear warm-up from 1/``warmup`` to 1 over ``warmup`` steps, then cosine decay from 1 to 0 over the
    remaining ``total - warmup`` steps."""
    if step < warmup:
        return (step + 1) / warmup
    step, total = step - warmup, total - warmup
    return 0.5 * (1.0 + math.cos(math.pi * min(step, total) / max(1, total)))


def _epoch_rng(seed: int, epoch: int) -> np.random.Generator:
    return np.random.default_rng([seed, epoch])


class _Source:
    """Training frames of one dataset's chosen episodes."""

    def __init__(self, ds: VibeactDataset, episodes: Sequence[int], keys: Sequence[str]) -> None:
        self.ds = ds
        self.windows = AudioWindowDataset(ds, episodes, keys=keys)

    def onset_frames(self) -> np.ndarray:
        """Window indices whose onset label is set for some finger."""
        onset = self.windows._columns.get(schema.LABEL_ONSET_KEY)
        return np.zeros(0, dtype=np.int64) if onset is None else np.flatnonzero((onset > 0.5).any(axis=1))

    def frames(self, rng: np.random.Generator, per_episode: int | None, stride: int,
               onset_repeat: int = 0) -> np.ndarray:
        out = [np.tile(self.onset_frames(), onset_repeat)] if onset_repeat > 0 else []
        for a, b in zip(self.windows.episode_from, self.windows.episode_to, strict=True):
            idx = np.arange(a, b)
            if stride > 1:
                idx = idx[int(rng.integers(stride))::stride]
            if per_episode is not None and per_episode < len(idx):
                idx = np.sort(rng.choice(idx, per_episode, replace=False))
            out.append(idx)
        return np.concatenate(out) if out else np.zeros(0, dtype=np.int64)


def _load(sources: list[_Source], keys: list[tuple[int, int]]) -> list[dict]:
    """Samples of ``(source, window)`` keys grouped by source (sources in order, windows in key order)."""
    samples: list[dict] = []
    for s, src in enumerate(sources):
        idx = [i for k, i in keys if k == s]
        if idx:
            samples += src.windows.__getitems__(idx)
    return samples


def _batches(sources: list[_Source], order: list[tuple[int, int]], batch_size: int,
             cache: FeatureCache | None = None, features=None, device: torch.device | None = None):
    """Training batches of ``order``; with ``cache``, of cached features (``features`` computes missing ones)."""
    for start in range(0, len(order), batch_size):
        chunk = order[start:start + batch_size]
        keys = [(s, i) for s in range(len(sources)) for k, i in chunk if k == s]  # grouped as _load groups
        if cache is None:
            yield torch.utils.data.default_collate(_load(sources, keys))
        else:
            yield cache.batch(keys, lambda missing: _load(sources, missing), features, device or torch.device("cpu"),
                              LABEL_SAMPLE_KEYS)


def _epoch_order(sources: list[_Source], cfg: TrainConfig, epoch: int) -> list[tuple[int, int]]:
    rng = _epoch_rng(cfg.seed, epoch)
    pick = np.random.default_rng([cfg.seed, 20_000]) if cfg.fixed_frames else rng
    order = [(s, int(i)) for s, src in enumerate(sources)
             for i in src.frames(pick, cfg.frames_per_episode, cfg.frame_stride, cfg.onset_repeat)]
    perm = rng.permutation(len(order))
    return [order[i] for i in perm]


def _to(batch: dict, device: torch.device) -> dict:
    return {k: v.to(device) if isinstance(v, torch.Tensor) else v for k, v in batch.items()}


PRECISIONS = ("auto", "float32", "bfloat16")
#: The stated agreement of the bfloat16-autocast network with float32: every output (onset / slip logits,
#: magnitude) within ``relative`` × its largest float32 magnitude over the batch. Measured 0.4-0.6 % on a
#: random se_ih model with trained-like BatchNorm statistics and windows at -60..-20 dB (bf16 keeps 8
#: mantissa bits, 0.4 % per rounding); tested in tests/estimator/test_train.py.
BF16_BOUND = {"relative": 0.02}
LOGMEL, AMPLITUDE = "features.logmel", "features.amplitude"


def training_loss(cfg: TrainConfig) -> TactileLoss:
    """The training loss: the paper's weights, with ``cfg.slip_pos_weight`` where it is set."""
    if cfg.slip_pos_weight is None:
        return TactileLoss()
    return TactileLoss(LossWeights(slip_pos_weight=cfg.slip_pos_weight))


def make_optimizer(model: torch.nn.Module, lr: float, weight_decay: float) -> torch.optim.Optimizer:
    """AdamW, its fused kernel where this torch has one for the parameters' device (one pass over all parameters instead
    of about ten small ops per parameter tensor; the same update)."""
    try:
        return torch.optim.AdamW(model.parameters(), lr=lr, weight_decay=weight_decay, fused=True)
    except (RuntimeError, ValueError):
        return torch.optim.AdamW(model.parameters(), lr=lr, weight_decay=weight_decay)


def resolve_precision(precision: str, device: torch.device) -> str:
    """``"auto"`` → ``"bfloat16"`` on a CPU with native bf16 matmul, ``"float32"`` elsewhere (CUDA included)."""
    if precision not in PRECISIONS:
        raise ValueError(f"precision {precision!r}: expected one of {PRECISIONS}")
    if precision != "auto":
        return precision
    from vibeact.estimator.streaming import bf16_matmul_is_fast

    return "bfloat16" if device.type == "cpu" and bf16_matmul_is_fast() else "float32"


def autocast(precision: str, device: torch.device):
    """The network's precision context: bfloat16 autocast, or nothing (float32). Features and the loss stay
    float32 (they run outside it, and the outputs are cast back)."""
    if precision == "bfloat16":
        return torch.autocast(device_type=device.type, dtype=torch.bfloat16)
    return contextlib.nullcontext()


def network(model: TactileEstimator, batch: dict, precision: str, device: torch.device) -> dict[str, torch.Tensor]:
    """The model's float32 outputs on a batch of audio, or of cached features (``features.*`` keys)."""
    if LOGMEL in batch:
        logmel, amp = batch[LOGMEL], batch[AMPLITUDE]
    else:
        logmel, amp = model.features(batch[schema.AUDIO_KEY], batch[schema.AUDIO_PAD_KEY])
    with autocast(precision, device):
        out = model.from_features(logmel, amp)
    return {k: v.float() for k, v in out.items()}


class FeatureCache:
    """Features and labels of windows, by ``(source, window index)``, computed once (``batch``) and reused.

    Valid while no augmentation changes a window's audio and the model's feature statistics stay fixed (both
    hold for one training run). Entries live on the CPU; ``max_bytes`` caps them, windows past it are
    recomputed whenever asked for.
    """

    def __init__(self, max_bytes: int) -> None:
        self.max_bytes = max_bytes
        self.bytes = 0
        self.entries: dict[tuple[int, int], dict[str, torch.Tensor]] = {}
        self.hits = self.misses = 0

    def batch(self, keys: list[tuple[int, int]], load, features, device: torch.device,
              label_keys: Sequence[str]) -> dict[str, torch.Tensor]:
        """The collated batch of ``keys`` (features under ``features.*``, labels): cached entries as they are,
        the others loaded with ``load(missing_keys) -> list[sample]`` and featurised with ``features``."""
        missing = [k for k in keys if k not in self.entries]
        self.hits, self.misses = self.hits + len(keys) - len(missing), self.misses + len(missing)
        fresh: dict[tuple[int, int], dict[str, torch.Tensor]] = {}
        if missing:
            raw = _to(torch.utils.data.default_collate(load(missing)), device)
            with torch.no_grad():
                logmel, amp = features(raw[schema.AUDIO_KEY], raw[schema.AUDIO_PAD_KEY])
            for j, key in enumerate(missing):
                entry = {LOGMEL: logmel[j].cpu().clone(), AMPLITUDE: amp[j].cpu().clone(),
                         **{k: raw[k][j].cpu().clone() for k in label_keys}}
                fresh[key] = entry
                size = sum(v.numel() * v.element_size() for v in entry.values())
                if self.bytes + size <= self.max_bytes:
                    self.entries[key], self.bytes = entry, self.bytes + size
        rows = [fresh[k] if k in fresh else self.entries[k] for k in keys]
        return _to({name: torch.stack([r[name] for r in rows]) for name in rows[0]}, device)


# ── evaluation ─────────────────────────────────────────────────────────────────────────────────────────


@dataclass
class Evaluation:
    """Scores of an estimator on some episodes: vs the labels and (synthetic datasets) vs the world truth."""

    labels: list[FingerScores]
    truth: list[FingerScores] | None
    loss: float
    frames: int
    frame_stride: int = 1

    @staticmethod
    def means(scores: list[FingerScores]) -> dict[str, float]:
        """:func:`vibeact.metrics.summarize` as a dict (means over defined fingers, pooled scores, support)."""
        return summarize(scores).as_dict()

    def score(self) -> float:
        """The checkpoint-selection score vs labels (:func:`vibeact.metrics.selection_score`)."""
        return selection_score(self.labels)

    def to_json(self) -> dict:
        """A JSON-ready dict that :meth:`from_json` turns back into an equal evaluation."""
        return asdict(self)

    @staticmethod
    def from_json(raw: dict) -> Evaluation:
        def fingers(rows: list[dict] | None) -> list[FingerScores] | None:
            if rows is None:
                return None
            names = {f.name for f in fields(FingerScores)}
            if any(set(r) != names for r in rows):
                raise KeyError(f"finger scores need exactly the fields {sorted(names)}")
            return [FingerScores(**{**r, "onset": tuple(r["onset"]), "slip": tuple(r["slip"])}) for r in rows]

        return Evaluation(fingers(raw["labels"]), fingers(raw["truth"]), float(raw["loss"]), int(raw["frames"]),
                          int(raw["frame_stride"]))

    def table(self, title: str = "") -> str:
        what = f"{self.frames} frames" + (f", every {self.frame_stride}th frame" if self.frame_stride > 1 else "")
        text = score_table(self.labels, f"{title}vs labels ({what}; onset F1 ±1 frame; MAE over slipping frames)")
        if self.truth is not None:
            text += "\n\n" + score_table(self.truth, f"{title}vs world truth ({what})")
        return text


@torch.no_grad()
def evaluate_all(
    model: TactileEstimator,
    dataset: VibeactDataset,
    episodes: Sequence[int] | None = None,
    *,
    frame_stride: int = 1,
    batch_size: int = 64,
    device: str | torch.device = "cpu",
    threshold: float = 0.5,
    tolerance: int = 1,
    progress: bool = False,
    precision: str = "float32",
    feature_cache: FeatureCache | None = None,
    loss: TactileLoss | None = None,
) -> Evaluation:
    """Predict every ``frame_stride``-th frame of each episode and score it against labels and truth.

    Predictions follow :meth:`TactileEstimator.predict` (``b``, ``e`` above ``threshold``); the slip speed
    scored is the magnitude head clipped to ``[0, m_max]`` on the reference's slipping frames. The truth goes
    through :func:`vibeact.tactile.legacy_vector` with the label run's tactile parameters (as
    :mod:`vibeact.clone.quality` does). ``precision`` as in :class:`TrainConfig`; ``feature_cache`` (training's
    validation: the same episodes and stride every call) keeps the windows' features between calls; ``loss``
    (default: the paper's weights) is the loss reported, training's own during validation.
    """
    device = torch.device(device)
    precision = resolve_precision(precision, device)
    episodes = list(range(dataset.num_episodes)) if episodes is None else list(episodes)
    has_truth = all(k in dataset.features for k in schema.TRUTH_KEYS)
    keys = (*LABEL_SAMPLE_KEYS, *(schema.TRUTH_KEYS if has_truth else ()))
    windows = AudioWindowDataset(dataset, episodes, keys=keys)
    params = label_params(dataset)
    loss_fn = loss if loss is not None else TactileLoss()
    labels = [FingerScores() for _ in schema.FINGERS]
    truth = [FingerScores() for _ in schema.FINGERS] if has_truth else None
    was_training = model.training
    model.eval()
    loss_sum, frames = 0.0, 0
    it = list(zip(episodes, windows.episode_from, windows.episode_to, strict=True))
    if progress:
        from tqdm.auto import tqdm

        it = tqdm(it, desc="evaluate", unit="episode", leave=False)
    try:
        for ep, a, b in it:
            idx = np.arange(a, b)[::max(1, frame_stride)]
            preds: dict[str, list] = {"onset": [], "slip": [], "speed": []}
            refs: dict[str, list] = {k: [] for k in keys}
            for start in range(0, len(idx), batch_size):
                chunk = idx[start:start + batch_size]
                if feature_cache is None:
                    batch = _to(torch.utils.data.default_collate(windows.__getitems__(chunk)), device)
                else:
                    batch = feature_cache.batch([(-1, int(i)) for i in chunk],
                                                lambda missing: windows.__getitems__([i for _, i in missing]),
                                                model.features, device, keys)
                out = network(model, batch, precision, device)
                loss_sum += float(loss_fn(out, batch)["loss"]) * len(chunk)
                preds["onset"].append((torch.sigmoid(out["onset_logit"]) > threshold).float().cpu().numpy())
                preds["slip"].append((torch.sigmoid(out["slip_logit"]) > threshold).float().cpu().numpy())
                preds["speed"].append(out["magnitude"].clamp(0.0, model.m_max).cpu().numpy())
                for k in keys:
                    refs[k].append(batch[k].cpu().numpy())
            frames += len(idx)
            p = {k: np.concatenate(v) for k, v in preds.items()}
            r = {k: np.concatenate(v) for k, v in refs.items()}
            for f in range(schema.NUM_FINGERS):
                labels[f].add(r[schema.LABEL_ONSET_KEY][:, f], p["onset"][:, f], r[schema.LABEL_SLIP_KEY][:, f],
                              p["slip"][:, f], r[schema.LABEL_SLIP_SPEED_KEY][:, f], p["speed"][:, f], tolerance)
            if truth is not None:
                # truth rules at the dataset rate over the whole episode, then the same frames
                full = dataset.columns([schema.TRUTH_CONTACT_KEY, schema.TRUTH_SLIP_SPEED_KEY], [ep])
                z = tactile.legacy_vector(full[schema.TRUTH_CONTACT_KEY] > 0.5, full[schema.TRUTH_SLIP_SPEED_KEY],
                                          dataset.fps, params)[::max(1, frame_stride)]
                speed = full[schema.TRUTH_SLIP_SPEED_KEY][::max(1, frame_stride)]
                for f in range(schema.NUM_FINGERS):
                    truth[f].add(z[:, 3 * f + 2], p["onset"][:, f], z[:, 3 * f], p["slip"][:, f], speed[:, f],
                                 p["speed"][:, f], tolerance)
    finally:
        model.train(was_training)
    return Evaluation(labels, truth, loss_sum / max(1, frames), frames, max(1, frame_stride))


def evaluate(model: TactileEstimator, dataset: VibeactDataset, episodes: Sequence[int] | None = None, *,
             against: str = "labels", **kwargs) -> list[FingerScores]:
    """Per-finger scores against ``"labels"`` or ``"truth"`` (see :func:`evaluate_all` for the options)."""
    ev = evaluate_all(model, dataset, episodes, **kwargs)
    if against == "labels":
        return ev.labels
    if against == "truth":
        if ev.truth is None:
            raise VibeactDataError("dataset has no world truth", file=dataset.root, field=schema.TRUTH_CONTACT_KEY,
                                   expected="a dataset of the synthetic rig")
        return ev.truth
    raise ValueError(f"against={against!r}: expected 'labels' or 'truth'")


# ── training state (no pickle) ─────────────────────────────────────────────────────────────────────────


def save_training_state(folder: Path, optimizer: torch.optim.Optimizer, scheduler, state: dict) -> None:
    from safetensors.torch import save_file

    opt = optimizer.state_dict()
    tensors = {f"{i}.{k}": v.detach().cpu().contiguous() for i, s in opt["state"].items()
               for k, v in s.items() if isinstance(v, torch.Tensor)}
    save_file(tensors, str(folder / OPTIMIZER_FILE))
    sched = {k: v for k, v in scheduler.state_dict().items() if k != "lr_lambdas"}
    body = {**state, "param_groups": opt["param_groups"], "scheduler": sched}
    (folder / STATE_FILE).write_text(json.dumps(body, indent=2, default=float) + "\n")


def load_training_state(folder: Path, optimizer: torch.optim.Optimizer, scheduler) -> dict:
    from safetensors.torch import load_file

    path = folder / STATE_FILE
    try:
        body = json.loads(path.read_text())
    except FileNotFoundError as exc:
        raise VibeactDataError("nothing to resume", file=path, field="training_state",
                               expected="a run's last/ folder (train without --resume first)") from exc
    tensors = load_file(str(folder / OPTIMIZER_FILE))
    state: dict[int, dict] = {}
    for name, value in tensors.items():
        i, k = name.split(".", 1)
        state.setdefault(int(i), {})[k] = value
    optimizer.load_state_dict({"state": state, "param_groups": body.pop("param_groups")})
    sched = body.pop("scheduler")
    scheduler.load_state_dict({**sched, "lr_lambdas": [None] * len(optimizer.param_groups)})
    return body


# ── training ───────────────────────────────────────────────────────────────────────────────────────────


def validation_support(ds: VibeactDataset, episodes: Sequence[int], frame_stride: int = 1) -> tuple[int, int]:
    """(onset events, slipping frames) of the labels on the frames validation scores (every
    ``frame_stride``-th frame of each episode, as :func:`evaluate_all` takes them), all fingers."""
    onsets = slipping = 0
    step = max(1, frame_stride)
    for ep in episodes:
        c = ds.columns([schema.LABEL_ONSET_KEY, schema.LABEL_SLIP_KEY], [ep])
        onset, slip = c[schema.LABEL_ONSET_KEY][::step] > 0.5, c[schema.LABEL_SLIP_KEY][::step] > 0.5
        onsets += sum(len(rising_edges(onset[:, f])) for f in range(onset.shape[1]))
        slipping += int(slip.sum())
    return onsets, slipping


def require_validation_events(ds: VibeactDataset, episodes: Sequence[int], frame_stride: int = 1) -> None:
    """Refuse a validation split whose scored frames hold no onset event and no slipping frame: every
    checkpoint would score the same and a model that predicts nothing could be kept."""
    if episodes and validation_support(ds, episodes, frame_stride) == (0, 0):
        raise VibeactDataError(
            f"the validation episodes {list(episodes)} hold no onset event and no slipping frame"
            + (f" on every {frame_stride}th frame" if frame_stride > 1 else ""), file=ds.root,
            field=f"{schema.LABEL_ONSET_KEY}, {schema.LABEL_SLIP_KEY}",
            expected="validation frames with contact events to choose a checkpoint on (raise val_fraction, "
                     "lower val_frame_stride, or record more contact)", found="none")


def _fit_stats(sources: list[_Source], cfg: TrainConfig) -> FeatureStats:
    rng = np.random.default_rng([cfg.seed, 10_000])
    order = [(s, int(i)) for s, src in enumerate(sources) for i in range(len(src.windows))]
    pick = rng.permutation(len(order))[:cfg.stats_windows]
    chosen = [order[i] for i in sorted(pick)]
    return compute_feature_stats(_batches(sources, chosen, cfg.batch_size), progress=cfg.progress,
                                 max_batches=None)


def noise_bank(sources: list[_Source], cfg: TrainConfig) -> torch.Tensor:
    """Up to ``cfg.augment.noise_bank`` training windows without onset or slip on any finger (audio (N, 8, S)),
    drawn once from every training source with the run's seed: the "recorded noise" of the augmentation."""
    keys = []
    for s, src in enumerate(sources):
        cols = src.windows._columns
        frames = round(schema.AUDIO_WINDOW_S * src.ds.fps)
        idx = no_event_frames(cols[schema.LABEL_ONSET_KEY], cols[schema.LABEL_SLIP_KEY], src.windows.episode_from,
                              src.windows.episode_to, frames)
        keys += [(s, int(i)) for i in idx]
    rng = np.random.default_rng([cfg.seed, 30_000])
    chosen = sorted(keys[i] for i in rng.permutation(len(keys))[:cfg.augment.noise_bank])
    if not chosen:
        return torch.zeros(0, schema.NUM_MICROPHONES, schema.AUDIO_WINDOW_SAMPLES)
    return torch.stack([torch.as_tensor(x[schema.AUDIO_KEY]) for x in _load(sources, chosen)])


def better(score: float, loss: float, best_score: float, best_loss: float) -> bool:
    """Whether a validation result beats the best so far: a higher selection score, or the same score at a
    lower validation loss (the earlier epoch wins a full tie)."""
    if math.isnan(score):
        return False
    return score > best_score or (score == best_score and loss < best_loss)


def _trainable_episodes(cfg: TrainConfig, spec: DatasetConfig, ds: VibeactDataset) -> list[int]:
    """The dataset's episodes less the test episodes when it is the test dataset."""
    episodes = list(range(ds.num_episodes))
    if not cfg.test_episodes or cfg.test_dataset is None or not same_dataset(spec, cfg.test_dataset):
        return episodes
    bad = [e for e in cfg.test_episodes if not 0 <= e < ds.num_episodes]
    if bad:
        raise VibeactDataError("test episodes out of range", file=ds.root, episode=bad[0], field="test_episodes",
                               expected=f"0 <= episode < {ds.num_episodes}")
    held = set(cfg.test_episodes)
    return [e for e in episodes if e not in held]


def training_split(cfg: TrainConfig, spec: DatasetConfig, ds: VibeactDataset) -> tuple[list[int], list[int]]:
    """The (training, validation) episodes a run of ``cfg`` uses of the dataset ``spec`` (opened as ``ds``)."""
    return split_episodes(_trainable_episodes(cfg, spec, ds), cfg.val_fraction, cfg.seed)


def train(cfg: TrainConfig) -> TrainReport:
    """Run one training stage (see the module docstring); returns the report, checkpoints under ``output_dir``."""
    if cfg.stage not in STAGES:
        raise ValueError(f"stage {cfg.stage!r}: expected one of {STAGES}")
    if cfg.variant not in VARIANTS:
        raise ValueError(f"variant {cfg.variant!r}: expected one of {VARIANTS}")
    if cfg.stage == "finetune" and not cfg.init_from:
        raise ValueError("stage finetune needs init_from (a checkpoint folder or Hub id)")
    if cfg.stage == "joint" and cfg.finetune_dataset is None:
        raise ValueError("stage joint needs finetune_dataset (trained together with dataset)")
    device = resolve_device(cfg.device)
    out = Path(cfg.output_dir)
    best_dir, last_dir = out / "best", out / "last"
    out.mkdir(parents=True, exist_ok=True)
    cache = cfg.audio_cache_dir or default_cache_dir(out)
    torch.manual_seed(cfg.seed)

    # data: episode-level splits of every training dataset
    specs = [cfg.dataset] + ([cfg.finetune_dataset] if cfg.stage == "joint" else [])
    datasets = [open_config_dataset(d, cache) for d in specs]
    splits = [training_split(cfg, spec, ds) for spec, ds in zip(specs, datasets, strict=True)]
    sources = [_Source(ds, tr, LABEL_SAMPLE_KEYS) for ds, (tr, _) in zip(datasets, splits, strict=True)]
    # validation: the last dataset's held-out episodes (the fine-tune set in joint training)
    val_ds, val_eps = datasets[-1], splits[-1][1]
    require_validation_events(val_ds, val_eps, cfg.val_frame_stride)

    # model
    resuming = cfg.resume and (last_dir / STATE_FILE).exists()
    if resuming:
        model = TactileEstimator.from_pretrained(str(last_dir))
    elif cfg.stage == "finetune":
        model = TactileEstimator.from_pretrained(cfg.init_from)
        if cfg.refit_stats:
            model.set_feature_stats(_fit_stats(sources, cfg))
    else:
        model = TactileEstimator(cfg.variant)
        model.set_feature_stats(_fit_stats(sources, cfg))
    for ds in datasets:
        model.check_compatible(ds)
    model.to(device).train()

    # optimizer and per-step cosine schedule
    lr = cfg.lr if cfg.lr is not None else DEFAULT_LR[cfg.stage]
    steps_per_epoch = math.ceil(len(_epoch_order(sources, cfg, 0)) / cfg.batch_size)
    epochs, total_steps = cfg.epochs, steps_per_epoch * cfg.epochs
    if cfg.max_steps is not None:
        epochs, total_steps = math.ceil(cfg.max_steps / max(1, steps_per_epoch)), cfg.max_steps
    optimizer = make_optimizer(model, lr, cfg.weight_decay)
    scheduler = torch.optim.lr_scheduler.LambdaLR(
        optimizer, lambda step: cosine_factor(step, total_steps, cfg.warmup_steps))
    loss_fn = training_loss(cfg)
    precision = resolve_precision(cfg.precision, device)
    augmenter = (Augmenter(cfg.augment, noise_bank(sources, cfg), cfg.seed) if cfg.augment.enabled else None)
    cache = (FeatureCache(cfg.feature_cache_mib << 20) if cfg.cache_features and augmenter is None else None)
    val_cache = FeatureCache(cfg.feature_cache_mib << 20) if cfg.cache_features else None
    start_epoch, history, best_score, best_epoch, best_loss = 0, [], -math.inf, -1, math.inf
    if resuming:
        st = load_training_state(last_dir, optimizer, scheduler)
        start_epoch, history = int(st["epoch"]), list(st["history"])
        best_score, best_epoch = float(st["best_score"]), int(st["best_epoch"])
        best_loss = float(st.get("best_val_loss", math.inf))

    from tqdm.auto import tqdm

    samples_done, train_seconds, val_frames = 0, 0.0, 0
    end_epoch = epochs if cfg.stop_after is None else min(epochs, start_epoch + cfg.stop_after)
    for epoch in range(start_epoch, end_epoch):
        torch.manual_seed(cfg.seed * 100_003 + epoch)
        if augmenter is not None:  # per epoch, so a resumed run draws what the uninterrupted one would
            augmenter.gen.manual_seed(cfg.seed * 100_003 + epoch + 50_000)
        order = _epoch_order(sources, cfg, epoch)
        t0 = time.perf_counter()
        loss_sum, n = 0.0, 0
        bar = tqdm(_batches(sources, order, cfg.batch_size, cache, model.features, device),
                   total=math.ceil(len(order) / cfg.batch_size), desc=f"{cfg.stage} epoch {epoch + 1}/{epochs}",
                   disable=not cfg.progress, leave=False)
        for batch in bar:
            if scheduler.last_epoch >= total_steps:  # max_steps reached inside the last epoch
                break
            batch = _to(batch, device)
            if augmenter is not None:
                batch = augmenter.features(model, batch, LOGMEL, AMPLITUDE)
            loss = loss_fn(network(model, batch, precision, device), batch)["loss"]
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
            scheduler.step()
            b = len(batch[schema.LABEL_SLIP_KEY])
            loss_sum, n = loss_sum + float(loss.detach()) * b, n + b
            bar.set_postfix(loss=f"{float(loss.detach()):.4f}", lr=f"{scheduler.get_last_lr()[0]:.2e}")
        dt = time.perf_counter() - t0
        samples_done, train_seconds = samples_done + n, train_seconds + dt
        row = {"epoch": epoch + 1, "lr": float(scheduler.get_last_lr()[0]), "train_loss": loss_sum / max(1, n),
               "train_frames": n, "seconds": dt, "samples_per_s": n / max(dt, 1e-9)}
        if val_eps and ((epoch + 1) % cfg.val_every == 0 or epoch + 1 == epochs):
            ev = evaluate_all(model, val_ds, val_eps, frame_stride=cfg.val_frame_stride, batch_size=cfg.batch_size,
                              device=device, threshold=cfg.threshold, tolerance=cfg.onset_tolerance,
                              progress=cfg.progress, precision=precision, feature_cache=val_cache,
                              loss=loss_fn)
            val_frames = ev.frames
            row.update({"val_loss": ev.loss, **ev.means(ev.labels), "score": ev.score()})
            if ev.truth is not None:
                row.update({f"truth_{k}": v for k, v in ev.means(ev.truth).items()})
            if better(ev.score(), ev.loss, best_score, best_loss) or best_epoch < 0:
                best_score, best_epoch, best_loss = ev.score(), epoch + 1, ev.loss
                model.save_pretrained(best_dir)
        elif not val_eps:
            best_epoch, best_score = epoch + 1, float("nan")  # no validation split: best = last
            model.save_pretrained(best_dir)
        history.append(row)
        if cfg.progress:
            msg = f"epoch {epoch + 1}: train loss {row['train_loss']:.4f}"
            if "val_loss" in row:
                msg += (f", val loss {row['val_loss']:.4f}, pooled onset F1 {fmt(row['onset_f1_pooled'])}, slip F1 "
                        f"{fmt(row['slip_f1_pooled'])}, MAE {fmt(row['slip_mae_pooled_mm_s'], digits=2)} mm/s")
            tqdm.write(msg)
        model.save_pretrained(last_dir)
        save_training_state(last_dir, optimizer, scheduler, {
            "epoch": epoch + 1, "step": int(scheduler.last_epoch), "stage": cfg.stage, "history": history,
            "best_score": best_score, "best_epoch": best_epoch, "best_val_loss": best_loss, "config": asdict(cfg)})
    return TrainReport(out, best_dir, last_dir, len(history), best_epoch, best_score, history,
                       len(_epoch_order(sources, cfg, 0)), val_frames,
                       samples_done / train_seconds if train_seconds else float("nan"),
                       [list(tr) for tr, _ in splits], list(val_eps))


#: The minute-scale preset of ``--quick`` (applied to the fields still at their defaults).
QUICK = {"epochs": 2, "frames_per_episode": 16, "batch_size": 16, "stats_windows": 128, "val_frame_stride": 10}


#: Named training budgets (``--budget=NAME``), per stage, applied to the fields still at their defaults. ``cpu``:
#: pretrain → fine-tune of the full ie_ih model in about 30 minutes on 2 CPU cores (docs/estimator.md,
#: "CPU budget"): a fixed pool of every 20th (pretrain) / 10th (fine-tune) frame so the feature cache serves
#: every epoch after the first, onset frames added twice (pretrain) / once (fine-tune), a linear warm-up and the
#: cosine schedule over the real number of steps (800 / 400 at batch 64), validation on every 10th / 4th
#: frame after each epoch; higher learning rates than the paper's 100-epoch ones; slip positives weighted 10
#: (the paper's 0.5 leaves the slip logits below 0 at these step counts; the weight and the step counts are the
#: best validation score of three configurations, docs/results.md).
BUDGETS = {
    "cpu": {
        "pretrain": {"max_steps": 800, "warmup_steps": 20, "lr": 1e-3, "frame_stride": 20, "fixed_frames": True,
                     "onset_repeat": 2, "val_frame_stride": 10, "stats_windows": 1024, "slip_pos_weight": 10.0},
        "finetune": {"max_steps": 400, "warmup_steps": 10, "lr": 3e-4, "frame_stride": 10, "fixed_frames": True,
                     "onset_repeat": 1, "val_frame_stride": 4, "slip_pos_weight": 10.0},
        "joint": {"max_steps": 1200, "warmup_steps": 20, "lr": 1e-3, "frame_stride": 20, "fixed_frames": True,
                  "onset_repeat": 2, "val_frame_stride": 4, "stats_windows": 1024, "slip_pos_weight": 10.0},
    },
}


def budget(cfg, name: str):
    """Apply the stage's preset of the named budget (:data:`BUDGETS`) to the fields of ``cfg`` still at their
    defaults; returns ``cfg``."""
    if name not in BUDGETS:
        raise ValueError(f"budget {name!r}: expected one of {sorted(BUDGETS)}")
    return quick(cfg, BUDGETS[name][cfg.stage])


def quick(cfg, preset: dict | None = None):
    """Apply the ``--quick`` preset to ``cfg`` where a field still holds its class default; returns ``cfg``.

    The preset (2 epochs, 16 frames per episode, batch 16, 128 windows of statistics, every 10th validation
    frame) is a smoke test of the whole pipeline in about a minute on a CPU, not a result.
    """
    defaults = type(cfg)()
    for name, value in (QUICK if preset is None else preset).items():
        if hasattr(cfg, name) and getattr(cfg, name) == getattr(defaults, name):
            setattr(cfg, name, value)
    return cfg
