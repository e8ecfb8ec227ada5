"""The one place vibeact imports LeRobot's dataset classes.

LeRobot probes torchcodec at import and logs a long traceback where FFmpeg's libraries are missing (it
then falls back to PyAV, which vibeact asks for anyway); that probe is kept quiet here.
"""

from __future__ import annotations

import logging

logging.getLogger("lerobot.utils.import_utils").setLevel(logging.CRITICAL)
# it logs a damaged parquet file before raising; open_dataset then names the file, episodes and field itself
logging.getLogger("datasets.packaged_modules.parquet.parquet").setLevel(logging.CRITICAL)

from lerobot.datasets.lerobot_dataset import CODEBASE_VERSION, LeRobotDataset  # noqa: E402

import datasets  # noqa: E402

datasets.disable_progress_bars()  # per-episode "Map" bars drown our own progress bar

VIDEO_BACKEND = "pyav"

__all__ = ["CODEBASE_VERSION", "LeRobotDataset", "VIDEO_BACKEND"]
