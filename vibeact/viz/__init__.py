"""rerun visualisation of dataset episodes, clone replays and live runs (one entity layout for all).

``paths`` (the entity layout), ``layout`` (the default blueprint, series styles, the episode text panel),
``episode`` (log a dataset episode: audio, spectrograms, labels, predictions, joints, the 3D clone scene),
``live`` (:class:`LiveLogger` for a running deployment), ``rrd`` (save to and read back ``.rrd`` files with
rerun's own API), ``viewcheck`` (where views land on a screenshot and whether they show data, for
``make viewer-check``); ``docs/viewer.md`` describes the view. The names below are imported lazily, so
importing ``vibeact.viz`` pulls in neither rerun nor torch.
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "ENTITY_PATHS": "vibeact.viz.episode",
    "EpisodeLogReport": "vibeact.viz.episode",
    "blueprint": "vibeact.viz.episode",
    "log_episode": "vibeact.viz.episode",
    "visualize_episode": "vibeact.viz.episode",
    "LiveLogger": "vibeact.viz.live",
    "RrdContents": "vibeact.viz.rrd",
    "new_recording": "vibeact.viz.rrd",
    "read_rrd": "vibeact.viz.rrd",
    "rrd_entity_paths": "vibeact.viz.rrd",
    "save_recording": "vibeact.viz.rrd",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'vibeact.viz' has no attribute {name!r}")
