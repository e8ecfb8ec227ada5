"""Label error budget: the same synthetic sessions with each perturbation of the world switched off in turn.

For every source of :data:`vibeact.synth.world.PERTURBATIONS` (plus ``none``: the default world, and
``all``: every source off) the sessions of one kind and seed are synthesized, ingested, labelled in memory
and scored against the world truth (:func:`vibeact.clone.quality.replay_quality`). The difference between a
row and ``none`` is what that source costs the labels; ``all`` is what the method itself costs (frame
rate, interpolation, the clone's rigid contacts). ``recipes/label_error_budget.py`` is the command line.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from vibeact.synth.session import synthesize
from vibeact.synth.world import PERTURBATIONS

SOURCES = ("none", *PERTURBATIONS, "all")


def _ideal(source: str) -> tuple[str, ...]:
    if source == "none":
        return ()
    if source == "all":
        return tuple(PERTURBATIONS)
    if source not in PERTURBATIONS:
        raise ValueError(f"error-budget source {source!r}: expected one of {SOURCES}")
    return (source,)


def budget_dataset(kind: str, minutes: float, seed: int, source: str, out: str | Path, *,
                   session_minutes: float = 3.0, progress: bool = False) -> Path:
    """Synthesize and ingest the sessions of one budget row (kept: a second call reuses them); its root."""
    from vibeact.data.ingest import ingest

    base = Path(out) / f"{kind}-{seed}-{minutes:g}min" / source
    root = base / "dataset"
    if (root / "meta" / "info.json").exists():
        return root
    raw = base / "raw"
    done = raw / ".complete"
    if not done.exists():
        synthesize(kind, minutes, seed, raw, session_seconds=session_minutes * 60.0, progress=progress,
                   ideal=_ideal(source))
        done.touch()
    ingest([raw], f"budget/{kind}-{source}", root, progress=progress)
    return root


def labellings() -> dict[str, tuple]:
    """The labelling settings a budget scores: name -> (ReplayParams, OnsetParams or None)."""
    from vibeact.clone.onsets import OnsetParams
    from vibeact.clone.replay import ReplayParams

    return {
        "before": (ReplayParams(object_filter="none"), None),  # the replay before issue 12
        "filtered": (ReplayParams(object_filter="hand"), None),
        "filtered+audio": (ReplayParams(object_filter="hand"), OnsetParams()),
    }


@dataclass
class BudgetRow:
    """Scores of one source (switched off) under one labelling: per-finger means of vibeact.metrics."""

    kind: str
    source: str
    labelling: str
    scores: dict[str, float]


def budget_rows(kinds: list[str], minutes: float, seed: int, sources: list[str], out: str | Path,
                names: list[str] | None = None, *, session_minutes: float = 3.0) -> list[BudgetRow]:
    """Every (kind, source, labelling) of a budget, synthesizing what is not there yet."""
    from vibeact.clone.quality import replay_quality
    from vibeact.data.dataset import open_dataset

    settings = labellings()
    names = names or list(settings)
    unknown = sorted(set(names) - set(settings))
    if unknown:
        raise ValueError(f"labelling(s) {unknown}: expected some of {sorted(settings)}")
    rows = []
    for kind in kinds:
        for source in sources:
            root = budget_dataset(kind, minutes, seed, source, out, session_minutes=session_minutes)
            ds = open_dataset(f"budget/{kind}-{source}", root)
            for name in names:
                replay, onsets = settings[name]
                rows.append(BudgetRow(kind, source, name, replay_quality(ds, replay=replay, onsets=onsets).means()))
    return rows


def budget_table(rows: list[BudgetRow]) -> str:
    """Markdown tables, one per kind: a row per source switched off, onset F1 / slip F1 / slip MAE per labelling."""
    out = []
    for kind in dict.fromkeys(r.kind for r in rows):
        mine = [r for r in rows if r.kind == kind]
        names = list(dict.fromkeys(r.labelling for r in mine))
        head = "| switched off | " + " | ".join(f"{n}: onset F1 | slip F1 | MAE mm/s" for n in names) + " |"
        out += [f"{kind} (onset F1 ±1 frame, slip F1, slip MAE: per-finger means)", "", head,
                "|---|" + "---:|" * (3 * len(names))]
        for source in dict.fromkeys(r.source for r in mine):
            cells = []
            for n in names:
                s = next(r.scores for r in mine if r.source == source and r.labelling == n)
                cells += [f"{s['onset_f1']:.3f}", f"{s['slip_f1']:.3f}", f"{s['slip_mae_mm_s']:.2f}"]
            out.append(f"| {source} | " + " | ".join(cells) + " |")
        out.append("")
    return "\n".join(out)
