"""The tactile estimator: fingertip audio → per-finger contact onset, slip presence and slip speed.

``model`` (TactileEstimator and its variants), ``losses`` (TactileLoss), ``checkpoint`` (config, loading rules,
compatibility with datasets). The names below are imported lazily, so ``python -m vibeact.estimator.model``
(prints the layer table) and the light ``checkpoint`` module do not pull in the model first.
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "VARIANTS": "vibeact.estimator.model",
    "Architecture": "vibeact.estimator.model",
    "TactileEstimator": "vibeact.estimator.model",
    "LossWeights": "vibeact.estimator.losses",
    "TactileLoss": "vibeact.estimator.losses",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'vibeact.estimator' has no attribute {name!r}")
