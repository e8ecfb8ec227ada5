"""The quickstart notebooks run: each is executed with nbclient against one tiny labelled dataset.

The kernel is this interpreter's (a kernelspec written to a temporary ``JUPYTER_PATH``, so a fresh machine
with only ``.venv`` works), and it inherits ``os.environ``: the private offline Hugging Face cache of
``conftest.py`` and the notebooks' ``VIBEACT_NB_*`` parameters.
"""

from __future__ import annotations

import importlib.util
import json
import os
import sys
from pathlib import Path

import nbformat
import pytest

from vibeact import schema
from vibeact.viz.episode import ENTITY_PATHS, audio_path, label_path, prediction_path

NOTEBOOKS = Path(__file__).resolve().parents[1] / "notebooks"
NAMES = ("01_load_and_plot.ipynb", "02_finetune_estimator.ipynb", "03_rerun_episode.ipynb")
REPO_ID = "vibeact-tests/notebooks"
#: A smoke budget for the estimator recipes on three 3-second episodes (one held out).
TRAIN_FLAGS = ("--variant=se_sh --epochs=1 --frames_per_episode=6 --batch_size=6 --stats_windows=24 "
               "--val_frame_stride=8 --device=cpu --progress=false")


def test_notebooks_are_committed_executed_with_small_outputs():
    """The committed notebooks are the generator's cells, run: outputs (figures) a reader sees without
    running anything, no errors, and small files."""
    spec = importlib.util.spec_from_file_location("vibeact_build_notebooks", NOTEBOOKS / "build_notebooks.py")
    generator = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(generator)
    assert set(generator.NOTEBOOKS) == set(NAMES)
    for name in NAMES:
        nb = nbformat.read(NOTEBOOKS / name, as_version=4)
        nbformat.validate(nb)
        assert nb.cells[0].cell_type == "markdown" and "make demo" in nb.cells[0].source, name
        built = generator.build(name)
        assert [c.source for c in nb.cells] == [c.source for c in built.cells], f"{name}: regenerate it"
        code = [c for c in nb.cells if c.cell_type == "code"]
        assert all(c.execution_count is not None for c in code) and any(c.outputs for c in code), \
            f"{name}: execute it"
        assert not any(o.output_type == "error" for c in code for o in c.outputs), name
        assert (NOTEBOOKS / name).stat().st_size < 800_000, f"{name}: outputs too large"
    for name in ("01_load_and_plot.ipynb", "02_finetune_estimator.ipynb"):
        nb = nbformat.read(NOTEBOOKS / name, as_version=4)
        figures = [o for c in nb.cells for o in c.get("outputs", []) if "image/png" in o.get("data", {})]
        assert figures, f"{name}: no figure among its outputs"


@pytest.fixture(scope="module")
def labelled(tmp_path_factory, _offline_session) -> Path:
    """Three 3-second episodes of the example session with world truth, ingested and labelled in the clone."""
    from vibeact.clone.label import label_dataset
    from vibeact.data.dataset import open_dataset
    from vibeact.data.example import write_example_session
    from vibeact.data.ingest import ingest

    base = tmp_path_factory.mktemp("notebooks_data")
    raw = write_example_session(base / "raw" / "s0", seconds=3.0, episodes=3, seed=0, truth=True)
    ingest([raw], REPO_ID, base / "dataset", progress=False)
    return Path(label_dataset(open_dataset(REPO_ID, base / "dataset"), base / "labelled", progress=False).root)


@pytest.fixture(scope="module")
def jupyter_env(tmp_path_factory):
    """A ``python3`` kernelspec that runs this interpreter, and private Jupyter / IPython folders."""
    from ipykernel.kernelspec import install

    base = tmp_path_factory.mktemp("jupyter")
    install(prefix=str(base), kernel_name="python3")
    spec = json.loads((base / "share" / "jupyter" / "kernels" / "python3" / "kernel.json").read_text())
    assert spec["argv"][0] == sys.executable
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("JUPYTER_PATH", os.pathsep.join(filter(None, [str(base / "share" / "jupyter"),
                                                                os.environ.get("JUPYTER_PATH")])))
        mp.setenv("JUPYTER_RUNTIME_DIR", str(base / "runtime"))
        mp.setenv("JUPYTER_DATA_DIR", str(base / "data"))
        mp.setenv("IPYTHONDIR", str(base / "ipython"))
        mp.setenv("MPLBACKEND", "Agg")
        mp.setenv("PYDEVD_DISABLE_FILE_VALIDATION", "1")
        yield base


def execute(name: str, cwd: Path, env: dict[str, str], monkeypatch) -> nbformat.NotebookNode:
    """Run notebook ``name`` in a fresh kernel (working directory ``cwd``) with ``env`` set; return it run."""
    from jupyter_client.kernelspec import KernelSpecManager
    from nbclient import NotebookClient

    for key, value in env.items():
        monkeypatch.setenv(key, value)
    assert KernelSpecManager().get_kernel_spec("python3").argv[0] == sys.executable
    nb = nbformat.read(NOTEBOOKS / name, as_version=4)
    NotebookClient(nb, timeout=300, kernel_name="python3", resources={"metadata": {"path": str(cwd)}}).execute()
    nbformat.write(nb, cwd / name)  # the executed copy, for reading when something is off
    return nb


def text_of(nb: nbformat.NotebookNode) -> str:
    out = []
    for cell in nb.cells:
        for o in cell.get("outputs", []):
            out.append(o.get("text", "") if o.get("output_type") == "stream" else str(o.get("data", {})))
    return "\n".join(out)


def assert_kernel_is_ours(nb: nbformat.NotebookNode) -> None:
    text = text_of(nb)
    assert f"python: {sys.executable}\n" in text
    assert "Hugging Face Hub: offline (HF_HUB_OFFLINE=1)" in text  # the test environment reached the kernel


@pytest.mark.slow
def test_notebook_01_plots_audio_spectrogram_and_labels(labelled, jupyter_env, tmp_path, monkeypatch):
    out = tmp_path / "out"
    nb = execute("01_load_and_plot.ipynb", tmp_path, {
        "VIBEACT_NB_REPO_ID": REPO_ID, "VIBEACT_NB_ROOT": str(labelled), "VIBEACT_NB_EPISODE": "1",
        "VIBEACT_NB_OUT": str(out)}, monkeypatch)
    assert_kernel_is_ours(nb)
    for fig in ("01_audio.png", "01_logmel.png", "01_labels.png"):
        assert (out / fig).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", fig
    text = text_of(nb)
    assert "episode 1:" in text and "log-mel (8, " in text and ", 64) (microphone, frame, mel band)" in text


@pytest.mark.slow
def test_notebook_01_says_to_run_make_demo_when_offline_without_data(jupyter_env, tmp_path, monkeypatch):
    from nbclient.exceptions import CellExecutionError

    with pytest.raises(CellExecutionError, match="make demo"):
        execute("01_load_and_plot.ipynb", tmp_path, {
            "VIBEACT_NB_ROOT": str(tmp_path / "missing"), "VIBEACT_NB_OUT": str(tmp_path / "out")}, monkeypatch)


@pytest.mark.slow
def test_notebook_02_pretrains_finetunes_evaluates_and_plots(labelled, jupyter_env, tmp_path, monkeypatch):
    out = tmp_path / "out"
    nb = execute("02_finetune_estimator.ipynb", tmp_path, {
        "VIBEACT_NB_PRETRAIN_REPO_ID": REPO_ID, "VIBEACT_NB_PRETRAIN_ROOT": str(labelled),
        "VIBEACT_NB_FINETUNE_REPO_ID": REPO_ID, "VIBEACT_NB_FINETUNE_ROOT": str(labelled),
        "VIBEACT_NB_QUICK": "true", "VIBEACT_NB_VAL_FRACTION": "0.34", "VIBEACT_NB_TRAIN_FLAGS": TRAIN_FLAGS,
        "VIBEACT_NB_EVAL_FLAGS": "--frame_stride=4 --device=cpu", "VIBEACT_NB_OUT": str(out)}, monkeypatch)
    assert_kernel_is_ours(nb)
    for stage in ("pretrain", "finetune"):
        best = out / "estimator" / stage / "best"
        assert (best / "model.safetensors").is_file() and (best / "config.json").is_file(), stage
    text = text_of(nb)
    assert "stage pretrain, 1 epochs" in text and "stage finetune, 1 epochs" in text
    assert "onset" in text and "slip" in text and str(out / "estimator" / "finetune" / "best") in text
    assert (out / "02_predictions.png").read_bytes()[:4] == b"\x89PNG"


@pytest.mark.slow
def test_notebook_03_writes_an_rrd_with_the_episode_entities(labelled, jupyter_env, tmp_path, monkeypatch):
    from vibeact.estimator.model import TactileEstimator
    from vibeact.viz.rrd import rrd_entity_paths

    checkpoint = tmp_path / "estimator"
    TactileEstimator(variant="se_sh").save_pretrained(checkpoint)
    out = tmp_path / "out"
    nb = execute("03_rerun_episode.ipynb", tmp_path, {
        "VIBEACT_NB_REPO_ID": REPO_ID, "VIBEACT_NB_ROOT": str(labelled), "VIBEACT_NB_EPISODE": "0",
        "VIBEACT_NB_CHECKPOINT": str(checkpoint), "VIBEACT_NB_PREDICTION_STRIDE": "20",
        "VIBEACT_NB_SHOW_VIEWER": "false", "VIBEACT_NB_OUT": str(out)}, monkeypatch)
    assert_kernel_is_ours(nb)
    rrd = out / "episode.rrd"
    paths = set(rrd_entity_paths(rrd))
    expected = {f"/{p}" for group in ENTITY_PATHS.values() for p in group}
    assert expected <= paths, sorted(expected - paths)
    assert {f"/{audio_path(schema.MICROPHONES[0])}", f"/{label_path('slip', 'thumb')}",
            f"/{prediction_path('onset', 'index')}"} <= paths
    assert f"rerun {rrd}" in text_of(nb)
