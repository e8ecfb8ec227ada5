"""Shared data of the viz tests: one small labelled episode and an untrained estimator checkpoint."""

from __future__ import annotations

import pytest

REPO = "vibeact-tests/viz"


@pytest.fixture(scope="session")
def labelled(tmp_path_factory):
    """One synthetic moving-object episode (about 6 s), ingested and labelled in the clone."""
    from vibeact.clone.label import label_dataset
    from vibeact.data.dataset import open_dataset
    from vibeact.data.ingest import ingest
    from vibeact.synth.session import synthesize

    base = tmp_path_factory.mktemp("viz")
    synthesize("moving-object", 0.12, 3, base / "raw", session_seconds=7.2, progress=False)
    ingest([base / "raw"], REPO, base / "dataset", progress=False)
    label_dataset(open_dataset(REPO, base / "dataset"), base / "labelled", progress=False)
    return base / "labelled"


@pytest.fixture(scope="session")
def checkpoint(tmp_path_factory):
    from vibeact.estimator.model import TactileEstimator

    path = tmp_path_factory.mktemp("ckpt") / "estimator"
    TactileEstimator().save_pretrained(path)
    return path


@pytest.fixture(scope="session")
def live_run(labelled):
    """``live_run(out, steps, **logger_kwargs)``: the first ``steps`` frames of the episode replayed through a
    :class:`~vibeact.viz.live.LiveLogger` saving to ``out`` (random tactile vectors, 720-sample noise audio
    blocks, the scene's data on odd steps and forward kinematics on even ones); returns the scene."""
    import mujoco
    import numpy as np

    from vibeact import schema
    from vibeact.clone.label import scene_for
    from vibeact.clone.scene import RigConfig
    from vibeact.data.dataset import open_dataset
    from vibeact.viz.live import LiveLogger

    ds = open_dataset(REPO, labelled)
    cols = ds.episode_columns(0)
    scene = scene_for(ds, RigConfig())

    def run(out, steps: int, **kwargs):
        data = mujoco.MjData(scene.model)
        rng = np.random.default_rng(0)
        with LiveLogger(save=out, scene=scene, **kwargs) as viz:
            for k in range(steps):
                q = cols[schema.STATE_KEY][k]
                scene.set_frame(data, q, np.zeros_like(q), {o: cols[schema.object_pose_key(o)][k] for o in ds.objects})
                mujoco.mj_forward(scene.model, data)
                audio = (0.01 * rng.standard_normal((8, 720))).astype(np.float32)  # 48 kHz / 66.7 Hz
                viz.log_step(k * schema.CONTROL_DT, q, rng.random(12), cols[schema.ACTION_KEY][k], audio_block=audio,
                             scene_data=data if k % 2 else None)
        return scene

    return run
