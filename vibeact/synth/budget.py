"""Label error budget: the same synthetic sessions with each perturbation of the world switched off in turn.

For every source of :data:`vibeact.synth.world.PERTURBATIONS` (plus ``none``: the default world, and
``all``: every source off) the sessions of one kind and seed are synthesized, ingested, labelled in memory
and scored against the world truth (:func:`vibeact.clone.quality.replay_quality`). The difference between a
row and ``none`` is what that source costs the labels; ``all`` is what the method itself costs (frame
rate, interpolation, the clone's rigid contacts). ``recipes/label_error_budget.py`` is the command line.
"""

from __future__ import annotations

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
