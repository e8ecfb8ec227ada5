import pytest

from vibeact import schema
from vibeact.data._lerobot import VIDEO_BACKEND, LeRobotDataset
from vibeact.data.dataset import open_dataset
from vibeact.demo import DEMO_REPO_ID, run_demo


@pytest.mark.slow
def test_demo_from_nothing(tmp_path, capsys):
    labelled = run_demo(tmp_path / "demo", sessions=2, seconds=4.0)
    out = capsys.readouterr().out
    assert "ingested 2 sessions" in out and "contact %" in out and "label" in out
    for root in (tmp_path / "demo" / "dataset", labelled):  # every root opens with stock LeRobot
        LeRobotDataset(DEMO_REPO_ID, root=root, video_backend=VIDEO_BACKEND)
    ds = open_dataset(DEMO_REPO_ID, labelled)
    assert [h["op"] for h in ds.meta.history] == ["ingest", "label"]
    contact = ds.columns([schema.LABEL_CONTACT_KEY])[schema.LABEL_CONTACT_KEY]
    assert contact[:, 0].mean() > 0.05  # the example cube sweeps against the index fingertip
