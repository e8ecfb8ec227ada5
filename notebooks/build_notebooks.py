"""Write the quickstart notebooks of this folder (the ``.ipynb`` files are generated: edit this file, then run

    .venv/bin/python notebooks/build_notebooks.py

and commit them executed, with their outputs: ``build_notebooks.py --execute KEY=VALUE ...`` runs each with
those ``VIBEACT_NB_*`` settings first (``notebooks/README.md`` has the command). ``tests/test_notebooks.py``
executes them again.
"""

from __future__ import annotations

from pathlib import Path

import nbformat
from nbformat import v4

HERE = Path(__file__).resolve().parent

HOW_TO_RUN = """\
**How to run it.** `make demo` first (it writes the demo datasets{extra} under `outputs/demo/`). The
repository's `.venv` has no Jupyter front end (`.venv/bin/jupyter` is not installed): open the notebook in any
Jupyter (JupyterLab, VS Code, ...) with a kernel that runs `.venv/bin/python` (e.g.
`.venv/bin/python -m ipykernel install --user --name vibeact`), or execute it headless with nbclient, as
the tests do:

```bash
.venv/bin/python -c "import nbformat, nbclient; nb = nbformat.read('notebooks/{name}', 4); \\
nbclient.NotebookClient(nb, kernel_name='python3').execute(); nbformat.write(nb, '/tmp/{name}')"
```

Every parameter can be overridden by an environment variable (`VIBEACT_NB_<NAME>`, read in the parameters
cell); figures and other outputs go to `VIBEACT_NB_OUT` (default `outputs/notebooks/`)."""

# Shared first lines of every parameters cell: the repository root and the environment overrides.
PARAMS_PRELUDE = '''\
import os
import sys
from pathlib import Path

import vibeact


def find_repo() -> Path:
    """The vibeact checkout: the working directory or a parent of it, else where vibeact is installed from."""
    for d in (Path.cwd(), *Path.cwd().parents):
        if (d / "pyproject.toml").is_file() and (d / "vibeact").is_dir():
            return d
    return Path(vibeact.__file__).resolve().parents[1]


REPO = find_repo()


def env(name: str, default: str) -> str:
    """Parameter ``name``: the environment variable ``VIBEACT_NB_<name>`` when set, else ``default``."""
    return os.environ.get(f"VIBEACT_NB_{name}", default)


def env_path(name: str, default: str) -> Path | None:
    """A path parameter (relative paths are relative to the repository root; "" means none)."""
    value = env(name, default)
    if not value:
        return None
    path = Path(value).expanduser()
    return path if path.is_absolute() else REPO / path


def env_bool(name: str, default: bool) -> bool:
    return env(name, str(default)).strip().lower() in ("1", "true", "yes", "on")


OFFLINE = os.environ.get("HF_HUB_OFFLINE", "0").strip().lower() in ("1", "true", "yes", "on")
'''

PARAMS_FOOTER = '''\
OUT.mkdir(parents=True, exist_ok=True)
print(f"python: {sys.executable}")
print(f"Hugging Face Hub: {'offline (HF_HUB_OFFLINE=1)' if OFFLINE else 'online'}; outputs go to {OUT}")
'''

OPEN_HELPER = '''\
from vibeact.data.dataset import open_dataset


def open_published(repo_id: str, root: Path | None, revision: str | None = None, **kwargs):
    """The dataset at ``root``; from the Hub (``repo_id`` at ``revision``) when ``root`` is not a dataset."""
    if root is not None and (root / "meta" / "info.json").is_file():
        return open_dataset(repo_id, root, revision, **kwargs)
    if OFFLINE or repo_id.startswith("local/"):
        raise FileNotFoundError(
            f"{root}: no dataset here (no meta/info.json) and {repo_id!r} cannot come from the Hub "
            f"({'HF_HUB_OFFLINE=1' if OFFLINE else 'local/ ids are not on the Hub'}). "
            "Run `make demo` first: it writes the demo datasets under outputs/demo/. Or point "
            "VIBEACT_NB_ROOT at a dataset root, or (online) set VIBEACT_NB_ROOT='' and VIBEACT_NB_REPO_ID "
            "to a Hub dataset such as vibeact/vibeact_synth_fixed."
        )
    print(f"{root}: no local dataset; loading {repo_id} (revision {revision or 'default'}) from the Hub")
    return open_dataset(repo_id, None, revision, **kwargs)
'''


def md(text: str):
    return v4.new_markdown_cell(text.strip("\n"))


def code(text: str):
    return v4.new_code_cell(text.strip("\n"))


# ── 01: load a dataset, plot audio, spectrogram and labels ─────────────────────────────────────────

NB01 = [
    md("""
# 01 · Load a vibeact dataset and plot audio, spectrogram and labels

Opens a published vibeact dataset — by default the local demo dataset `local/vibeact_synth_fixed` that
`make demo` writes to `outputs/demo/vibeact_synth_fixed_labelled`; with the Hub reachable, a Hub repo id such
as `vibeact/vibeact_synth_fixed` (set `ROOT` to `""`) — and plots one episode with matplotlib:

1. the 8 fingertip microphone channels (two piezo microphones per finger: index, middle, ring, thumb),
2. a per-microphone log-mel spectrogram, exactly the estimator's input features (`vibeact.audio.features`),
3. the label channels of the clone: contact, contact onset, slip and slip magnitude per finger.

The figures are also saved as PNG files to `OUT`.

""" + HOW_TO_RUN.format(extra="", name="01_load_and_plot.ipynb")),
    md("## Parameters\n\n`REPO_ID`, `ROOT` (`\"\"`: from the Hub), `REVISION` (e.g. `vibeact-1.1`, a content "
       "version tag on the Hub), `EPISODE`, `OUT`; environment variables `VIBEACT_NB_REPO_ID`, "
       "`VIBEACT_NB_ROOT`, `VIBEACT_NB_REVISION`, `VIBEACT_NB_EPISODE`, `VIBEACT_NB_OUT` override them."),
    code(PARAMS_PRELUDE + '''
REPO_ID = env("REPO_ID", "local/vibeact_synth_fixed")
ROOT = env_path("ROOT", "outputs/demo/vibeact_synth_fixed_labelled")
REVISION = env("REVISION", "") or None
EPISODE = int(env("EPISODE", "0"))
OUT = env_path("OUT", "outputs/notebooks")
''' + PARAMS_FOOTER),
    md("## Open the dataset\n\nA stock `LeRobotDataset` underneath (`ds.lerobot`), plus the fingertip audio "
       "stored losslessly beside the parquet files (`ds.audio`) and vibeact's metadata (`ds.meta`)."),
    code(OPEN_HELPER + '''

ds = open_published(REPO_ID, ROOT, REVISION)
print(ds)
print(f"{ds.fps} fps; objects {ds.objects}; labelled: {ds.has_labels}")
print(f"history: {[h['op'] for h in ds.meta.history]}")
assert 0 <= EPISODE < ds.num_episodes, f"EPISODE {EPISODE}: the dataset has {ds.num_episodes} episodes"
print(f"episode {EPISODE}: {ds.episode_tasks()[EPISODE]!r}")
'''),
    md("## The 8 fingertip audio channels\n\n`ds.audio.episode_audio(e)` is the whole episode, `(8, samples)` "
       "float32 at 48 kHz; sample 0 is at the episode's first frame. For plotting, each block of samples is "
       "drawn as its min–max envelope."),
    code('''
import matplotlib.pyplot as plt
import numpy as np

from vibeact import schema

audio = ds.audio.episode_audio(EPISODE)
sr = ds.audio.sample_rate
clock_scale = ds.audio.episodes[EPISODE].clock_scale  # audio clock vs robot clock (drift)
print(f"audio {audio.shape} at {sr} Hz: {audio.shape[1] / sr:.2f} s")


def envelope(x: np.ndarray, block: int) -> tuple[np.ndarray, np.ndarray]:
    n = len(x) // block * block
    blocks = x[:n].reshape(-1, block)
    return blocks.min(axis=1), blocks.max(axis=1)


block = max(1, audio.shape[1] // 4000)
fig, axes = plt.subplots(schema.NUM_MICROPHONES, 1, figsize=(12, 10), sharex=True, sharey=True)
for ch, (ax, mic) in enumerate(zip(axes, schema.MICROPHONES, strict=True)):
    lo, hi = envelope(audio[ch], block)
    t = (np.arange(len(lo)) * block + block / 2) / (sr * clock_scale)
    ax.fill_between(t, lo, hi, lw=0.5, color=f"C{ch // schema.MICS_PER_FINGER}")
    ax.set_ylabel(mic, rotation=0, ha="right", va="center")
axes[-1].set_xlabel("time in episode [s]")
fig.suptitle(f"{ds.repo_id} episode {EPISODE}: fingertip audio (full scale = 1)")
fig.tight_layout()
fig.savefig(OUT / "01_audio.png", dpi=80)
plt.show()
'''),
    md("## Per-microphone log-mel spectrogram\n\nThe estimator's own features: `LogMel` with n_fft 2048, hop "
       "512, 64 HTK mel bands from 500 Hz, absolute dB re full scale (no per-window normalisation). Here over "
       "the whole episode instead of 200 ms windows."),
    code('''
import torch

from vibeact.audio.features import FeatureConfig, LogMel

cfg = FeatureConfig(sample_rate=sr)
with torch.no_grad():
    mel = LogMel(cfg)(torch.from_numpy(np.ascontiguousarray(audio))).numpy()  # (8, frames, 64) dB
hop_s = cfg.hop_length / sr
print(f"log-mel {mel.shape} (microphone, frame, mel band); one frame every {1000 * hop_s:.1f} ms")
vmin, vmax = np.percentile(mel, [1, 99.9])
extent = (0.0, mel.shape[1] * hop_s / clock_scale, 0, cfg.n_mels)
fig, axes = plt.subplots(4, 2, figsize=(12, 9), sharex=True, sharey=True)
for ch, (ax, mic) in enumerate(zip(axes.T.ravel(), schema.MICROPHONES, strict=True)):
    im = ax.imshow(mel[ch].T, origin="lower", aspect="auto", extent=extent, vmin=vmin, vmax=vmax, cmap="magma")
    ax.set_title(mic, fontsize=9)
for ax in axes[:, 0]:
    ax.set_ylabel(f"mel band\\n({cfg.f_min:.0f} Hz – {sr / 2000:.0f} kHz)")
for ax in axes[-1]:
    ax.set_xlabel("time in episode [s]")
fig.colorbar(im, ax=axes, label="dB re full scale", shrink=0.6)
fig.suptitle(f"{ds.repo_id} episode {EPISODE}: log-mel per microphone")
fig.savefig(OUT / "01_logmel.png", dpi=80)
plt.show()
'''),
    md("## Label channels per finger\n\nFrom the clone's labelling run: `label.contact`, the 3-step onset pulse "
       "`label.onset` (e), slip presence `label.slip` (b, slip speed above 5 mm/s) and the slip magnitude m "
       "(component 1 of each finger's `[b, m, e]` in the 12-D `label.tactile`). Synthetic datasets also hold "
       "the world's truth (`truth.*`), drawn dashed."),
    code('''
if not ds.has_labels:
    raise ValueError(f"{ds.root}: no label columns; label the dataset first (`vibeact label ...`)")
cols = ds.episode_columns(EPISODE)
t = ds.columns([schema.TIMESTAMP_KEY], [EPISODE])[schema.TIMESTAMP_KEY].reshape(-1)
tactile = cols[schema.LABEL_TACTILE_KEY].reshape(len(t), schema.NUM_FINGERS, len(schema.TACTILE_COMPONENTS))
magnitude = tactile[:, :, schema.TACTILE_COMPONENTS.index("slip_magnitude")]
channels = {
    "contact": (cols[schema.LABEL_CONTACT_KEY], cols.get(schema.TRUTH_CONTACT_KEY), 1.0),
    "onset": (cols[schema.LABEL_ONSET_KEY], None, 1.0),
    "slip": (cols[schema.LABEL_SLIP_KEY], None, 1.0),
    "slip magnitude [mm/s]": (1000 * magnitude, cols.get(schema.TRUTH_SLIP_SPEED_KEY), 1000.0),
}
fig, axes = plt.subplots(len(channels), schema.NUM_FINGERS, figsize=(13, 8), sharex=True, sharey="row")
for row, (name, (label, truth, scale)) in enumerate(channels.items()):
    for f, finger in enumerate(schema.FINGERS):
        ax = axes[row, f]
        ax.plot(t, label[:, f], color=f"C{f}", lw=1, label="label")
        if truth is not None:
            ax.plot(t, scale * truth[:, f], "k--", lw=0.7, alpha=0.6, label="truth")
        if row == 0:
            ax.set_title(finger)
        if f == 0:
            ax.set_ylabel(name)
    axes[row, -1].legend(loc="upper right", fontsize=7)
for ax in axes[-1]:
    ax.set_xlabel("timestamp [s]")
fig.suptitle(f"{ds.repo_id} episode {EPISODE}: labels per finger")
fig.tight_layout()
fig.savefig(OUT / "01_labels.png", dpi=80)
plt.show()
contact = cols[schema.LABEL_CONTACT_KEY].mean(axis=0).round(3)
print("contact fraction per finger:", dict(zip(schema.FINGERS, contact.tolist(), strict=True)))
print("figures:", sorted(p.name for p in OUT.glob("01_*.png")))
'''),
]

# ── 02: fine-tune an estimator with the recipes ────────────────────────────────────────────────────

NB02 = [
    md("""
# 02 · Fine-tune a tactile estimator with the recipes

Runs the estimator recipes the way the README does, in-process (their `main([...flags])` takes the same
draccus flags as the command line):

1. `recipes/train_estimator.py --stage=pretrain` on the fixed-object set,
2. `recipes/train_estimator.py --stage=finetune --init_from=<pretrain>/best` on the moving-object set,
3. `recipes/eval_estimator.py` on the held-out moving-object episodes: the paper-style table per finger,
4. loads the fine-tuned checkpoint with `TactileEstimator.from_pretrained` and plots its predictions against
   the labels for one episode.

`QUICK=True` (default) uses the recipes' `--quick` budget (2 epochs, 16 frames per episode: a smoke run of a
few minutes on a CPU, not a result). `QUICK=False` is the paper's budget (100 + 100 epochs on every frame):
GPU work, add `--device=cuda` to `TRAIN_FLAGS`.

""" + HOW_TO_RUN.format(extra=" `vibeact_synth_fixed` and `vibeact_synth_moving`",
                        name="02_finetune_estimator.ipynb")),
    md("## Parameters\n\nEnvironment overrides: `VIBEACT_NB_PRETRAIN_REPO_ID`, `VIBEACT_NB_PRETRAIN_ROOT`, "
       "`VIBEACT_NB_FINETUNE_REPO_ID`, `VIBEACT_NB_FINETUNE_ROOT` (the same dataset for both stages is fine for "
       "a smoke run), `VIBEACT_NB_QUICK`, `VIBEACT_NB_EPISODE` (`-1`: the first held-out episode), "
       "`VIBEACT_NB_VAL_FRACTION`, "
       "`VIBEACT_NB_OUT`, and extra recipe flags `VIBEACT_NB_TRAIN_FLAGS` / `VIBEACT_NB_EVAL_FLAGS` "
       "(space-separated, e.g. `--epochs=1 --frames_per_episode=8 --device=cuda`; they win over `--quick`'s "
       "values)."),
    code(PARAMS_PRELUDE.replace("import os\n", "import os\nimport shlex\n") + '''
PRETRAIN_REPO_ID = env("PRETRAIN_REPO_ID", "local/vibeact_synth_fixed")
PRETRAIN_ROOT = env_path("PRETRAIN_ROOT", "outputs/demo/vibeact_synth_fixed_labelled")
FINETUNE_REPO_ID = env("FINETUNE_REPO_ID", "local/vibeact_synth_moving")
FINETUNE_ROOT = env_path("FINETUNE_ROOT", "outputs/demo/vibeact_synth_moving_labelled")
QUICK = env_bool("QUICK", True)
EPISODE = int(env("EPISODE", "-1"))
VAL_FRACTION = float(env("VAL_FRACTION", "0.1"))  # held-out episodes (training and evaluation agree)
OUT = env_path("OUT", "outputs/notebooks")
TRAIN_FLAGS = shlex.split(env("TRAIN_FLAGS", ""))
EVAL_FLAGS = shlex.split(env("EVAL_FLAGS", ""))
ESTIMATOR_OUT = OUT / "estimator"
''' + PARAMS_FOOTER + '''print(f"quick budget: {QUICK}; extra train flags {TRAIN_FLAGS}, eval flags {EVAL_FLAGS}")
'''),
    md("## The recipes\n\n`recipes/` is a folder of scripts, not a package: load the two modules from their "
       "files. The datasets must be local roots here (`make demo` writes them); a Hub dataset works too "
       "when online: pass `--dataset.root=` empty and `--dataset.repo_id=<hub id>` yourself."),
    code('''
import importlib.util


def load_recipe(name: str):
    path = REPO / "recipes" / f"{name}.py"
    if not path.is_file():
        raise FileNotFoundError(f"{path}: recipe not found (run this notebook from a vibeact checkout)")
    spec = importlib.util.spec_from_file_location(f"vibeact_recipe_{name}", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


train_recipe = load_recipe("train_estimator")
eval_recipe = load_recipe("eval_estimator")

for stage, root in (("pretrain", PRETRAIN_ROOT), ("finetune", FINETUNE_ROOT)):
    if root is None or not (root / "meta" / "info.json").is_file():
        raise FileNotFoundError(f"{stage} dataset {root}: no dataset here. Run `make demo` first (it writes "
                                "outputs/demo/vibeact_synth_*_labelled), or set VIBEACT_NB_{stage.upper()}_ROOT.")
quick_flags = ["--quick=true"] if QUICK else []
cache = ESTIMATOR_OUT / "audio_cache"  # decoded audio, shared by both stages and the evaluation
'''),
    md("## 1 · Pretrain on the fixed-object set"),
    code('''
pretrain = train_recipe.main([
    "--stage=pretrain",
    f"--dataset.repo_id={PRETRAIN_REPO_ID}", f"--dataset.root={PRETRAIN_ROOT}",
    f"--output_dir={ESTIMATOR_OUT / 'pretrain'}", f"--audio_cache_dir={cache}", f"--val_fraction={VAL_FRACTION}",
    *quick_flags, *TRAIN_FLAGS,
])
'''),
    md("## 2 · Fine-tune on the moving-object set\n\nFrom the pretrained checkpoint (weights, variant and "
       "feature statistics), at the fine-tune learning rate 3e-5."),
    code('''
finetune = train_recipe.main([
    "--stage=finetune", f"--init_from={pretrain.best_dir}",
    f"--dataset.repo_id={FINETUNE_REPO_ID}", f"--dataset.root={FINETUNE_ROOT}",
    f"--output_dir={ESTIMATOR_OUT / 'finetune'}", f"--audio_cache_dir={cache}", f"--val_fraction={VAL_FRACTION}",
    *quick_flags, *TRAIN_FLAGS,
])
CHECKPOINT = finetune.best_dir
print(sorted(p.name for p in CHECKPOINT.iterdir()))
'''),
    md("## 3 · Evaluate: the paper-style table\n\nOnset / slip precision, recall and F1 and slip-magnitude error "
       "per finger and their mean, on the held-out episodes of the training split (`--episodes=val`), against "
       "the labels and, for synthetic data, the world truth."),
    code('''
evaluation = eval_recipe.main([
    f"--checkpoint={CHECKPOINT}",
    f"--dataset.repo_id={FINETUNE_REPO_ID}", f"--dataset.root={FINETUNE_ROOT}",
    f"--audio_cache_dir={cache}", f"--val_fraction={VAL_FRACTION}", *(["--quick=true"] if QUICK else []),
    *EVAL_FLAGS,
])
'''),
    md("## 4 · Predictions against the labels\n\n`TactileEstimator.from_pretrained` reads the safetensors + "
       "`config.json` checkpoint (a folder or a Hub id); `predict_episode` runs it on the 200 ms window ending at "
       "every frame of an episode."),
    code('''
import matplotlib.pyplot as plt

from vibeact import schema
from vibeact.data.dataset import open_dataset
from vibeact.data.training import split_episodes
from vibeact.estimator.model import TactileEstimator
from vibeact.viz.episode import predict_episode

model = TactileEstimator.from_pretrained(str(CHECKPOINT)).eval()
ds = open_dataset(FINETUNE_REPO_ID, FINETUNE_ROOT)
held_out = split_episodes(ds.num_episodes, VAL_FRACTION, 0)[1]  # the episodes training did not see
episode = EPISODE if EPISODE >= 0 else (held_out or [0])[0]
t = ds.columns([schema.TIMESTAMP_KEY], [episode])[schema.TIMESTAMP_KEY].reshape(-1)
cols = ds.episode_columns(episode)
pred = predict_episode(model, ds, episode, t)
n_comp = len(schema.TACTILE_COMPONENTS)
m_pred = pred["tactile"].reshape(len(t), schema.NUM_FINGERS, n_comp)[:, :, 1]
m_label = cols[schema.LABEL_TACTILE_KEY].reshape(len(t), schema.NUM_FINGERS, n_comp)[:, :, 1]
rows = {
    "onset": (cols[schema.LABEL_ONSET_KEY], pred["onset_prob"], "probability"),
    "slip": (cols[schema.LABEL_SLIP_KEY], pred["slip_prob"], "probability"),
    "slip magnitude [mm/s]": (1000 * m_label, 1000 * m_pred, "estimate"),
}
fig, axes = plt.subplots(len(rows), schema.NUM_FINGERS, figsize=(13, 7), sharex=True, sharey="row")
for r, (name, (label, estimate, what)) in enumerate(rows.items()):
    for f, finger in enumerate(schema.FINGERS):
        ax = axes[r, f]
        ax.plot(t, label[:, f], "k", lw=1, label="label")
        ax.plot(t, estimate[:, f], color=f"C{f}", lw=1, label=what)
        if r == 0:
            ax.set_title(finger)
        if f == 0:
            ax.set_ylabel(name)
    axes[r, -1].legend(loc="upper right", fontsize=7)
for ax in axes[-1]:
    ax.set_xlabel("timestamp [s]")
fig.suptitle(f"fine-tuned estimator on {ds.repo_id} episode {episode}" + (" (quick budget)" if QUICK else ""))
fig.tight_layout()
fig.savefig(OUT / "02_predictions.png", dpi=80)
plt.show()
print(f"checkpoint {CHECKPOINT} (variant {model.variant}); figure {OUT / '02_predictions.png'}")
'''),
]

# ── 03: an episode in rerun ────────────────────────────────────────────────────────────────────────

NB03 = [
    md("""
# 03 · View an episode in rerun

Logs one episode with `vibeact.viz.episode.visualize_episode` — the 8 audio waveforms, per-microphone log-mel
spectrograms, the label channels, estimator predictions when a checkpoint is given (by default the one
`make demo` trains, if present), joint states and the 3D clone scene with contact points and slip arrows —
to an `.rrd` file, reads its entity paths back with rerun's own reader (`vibeact.viz.rrd.rrd_entity_paths`)
and says how to open it. The CLI does the same: `vibeact viz --repo-id ID --root DIR --episode N --save out.rrd`.

""" + HOW_TO_RUN.format(extra=" and the quick estimator checkpoint", name="03_rerun_episode.ipynb")),
    md("## Parameters\n\nEnvironment overrides: `VIBEACT_NB_REPO_ID`, `VIBEACT_NB_ROOT` (`\"\"`: from the Hub), "
       "`VIBEACT_NB_REVISION`, `VIBEACT_NB_EPISODE`, `VIBEACT_NB_CHECKPOINT` (`\"\"`: no predictions), "
       "`VIBEACT_NB_PREDICTION_STRIDE`, `VIBEACT_NB_SHOW_VIEWER` (embed the viewer when rerun's notebook extra "
       "is installed), `VIBEACT_NB_OUT`."),
    code(PARAMS_PRELUDE + '''
REPO_ID = env("REPO_ID", "local/vibeact_synth_moving")
ROOT = env_path("ROOT", "outputs/demo/vibeact_synth_moving_labelled")
REVISION = env("REVISION", "") or None
EPISODE = int(env("EPISODE", "0"))
CHECKPOINT = env_path("CHECKPOINT", "outputs/demo/estimator/finetune/best")
PREDICTION_STRIDE = int(env("PREDICTION_STRIDE", "5"))  # the estimator on every 5th frame (CPU cost)
SHOW_VIEWER = env_bool("SHOW_VIEWER", True)
OUT = env_path("OUT", "outputs/notebooks")
if CHECKPOINT is not None and not (CHECKPOINT / "model.safetensors").is_file():
    print(f"{CHECKPOINT}: no checkpoint there, logging without estimator predictions")
    CHECKPOINT = None
''' + PARAMS_FOOTER),
    md("## Log the episode to an `.rrd`"),
    code(OPEN_HELPER),
    code('''
from vibeact.viz.episode import visualize_episode

ds = open_published(REPO_ID, ROOT, REVISION)  # checks the dataset is there (or fetches it from the Hub)
root = ROOT if ROOT is not None and (ROOT / "meta" / "info.json").is_file() else None  # None: the Hub copy
rrd = OUT / "episode.rrd"
report, _ = visualize_episode(REPO_ID, root, EPISODE, checkpoint=CHECKPOINT, save=rrd, revision=REVISION,
                              prediction_stride=PREDICTION_STRIDE)
print(report.table())
print(f"wrote {rrd} ({rrd.stat().st_size / 1e6:.1f} MB)")
'''),
    md("## Read it back with rerun's reader"),
    code('''
from collections import Counter

from vibeact.viz.episode import ENTITY_PATHS
from vibeact.viz.rrd import rrd_entity_paths

paths = rrd_entity_paths(rrd)
print(f"{len(paths)} entity paths; by top-level group:")
for group, count in sorted(Counter(p.strip("/").split("/")[0] for p in paths).items()):
    print(f"  {group:12s} {count}")
for kind, expected in ENTITY_PATHS.items():
    have = sum(f"/{p}" in paths for p in expected)
    print(f"  {kind:12s} {have}/{len(expected)} of the episode logger's paths")
print("\\n".join(["first paths:", *paths[:12], "..."]))
'''),
    md("## What the viewer shows\n\nThe default layout of such an `.rrd` in rerun's web viewer (screenshots "
       "taken by `make viewer-check`, described in `docs/viewer.md`): the clone with contacts and slip arrows, "
       "the episode panel, arm and hand joints, the fingertip audio, the log-mel spectrograms and one tab per "
       "tactile quantity with a plot per finger.\n\n![default layout](../docs/images/viewer_default.png)\n\n"
       "At the episode's fastest slip:\n\n![a slipping instant](../docs/images/viewer_slip.png)"),
    md("## Open it\n\nIn a terminal: `rerun <path>` (the `rerun` viewer comes with `rerun-sdk`, e.g. "
       "`.venv/bin/rerun`). Inside the notebook: with rerun's notebook extra installed (`pip install "
       "'rerun-sdk[notebook]'`) the cell below embeds the viewer; without it, it only prints the command."),
    code('''
import importlib.util

print(f"open it with:  rerun {rrd}")
if SHOW_VIEWER and importlib.util.find_spec("rerun_notebook") is not None:
    import rerun as rr

    viewer = rr.RecordingStream("vibeact/notebook_viewer")
    viewer.log_file_from_path(rrd)
    rr.notebook_show(recording=viewer, width=1100, height=700)
else:
    print("(rerun's notebook extra is not installed: `pip install 'rerun-sdk[notebook]'` to embed the viewer "
          "here with rr.notebook_show())")
'''),
]

NOTEBOOKS = {
    "01_load_and_plot.ipynb": NB01,
    "02_finetune_estimator.ipynb": NB02,
    "03_rerun_episode.ipynb": NB03,
}


def build(name: str) -> nbformat.NotebookNode:
    nb = v4.new_notebook(cells=NOTEBOOKS[name])
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3 (ipykernel)", "language": "python"}
    nb.metadata["language_info"] = {"name": "python", "version": "3.12"}
    for i, cell in enumerate(nb.cells):  # stable ids: regenerating gives the same bytes
        cell["id"] = f"{name[:2]}-{i:02d}"
    nbformat.validate(nb)
    return nb


def execute(nb: nbformat.NotebookNode, env: dict[str, str], timeout_s: int = 1200) -> nbformat.NotebookNode:
    """Run ``nb`` in a fresh kernel of this interpreter (a temporary kernelspec), working directory the
    repository root, with ``env`` set; its outputs are kept, its run times left out (stable bytes)."""
    import os
    import tempfile

    from ipykernel.kernelspec import install
    from nbclient import NotebookClient

    with tempfile.TemporaryDirectory() as tmp:
        install(prefix=tmp, kernel_name="python3")
        saved = dict(os.environ)
        os.environ.update(env)
        os.environ["JUPYTER_PATH"] = os.pathsep.join(filter(None, [f"{tmp}/share/jupyter", saved.get("JUPYTER_PATH")]))
        os.environ.pop("MPLBACKEND", None)  # the inline backend: figures become outputs
        try:
            NotebookClient(nb, timeout=timeout_s, kernel_name="python3",
                           resources={"metadata": {"path": str(HERE.parent)}}).execute()
        finally:
            os.environ.clear()
            os.environ.update(saved)
    for cell in nb.cells:
        cell.metadata.pop("execution", None)
        for out in cell.get("outputs", []):
            if "image/png" in out.get("data", {}):
                out["data"]["image/png"] = small_png(out["data"]["image/png"])
    return nb


def small_png(b64: str, width: int = 760, colors: int = 48) -> str:
    """A figure output re-encoded small (at most ``width`` pixels wide, a palette of ``colors``)."""
    import base64
    import io

    from PIL import Image

    img = Image.open(io.BytesIO(base64.b64decode(b64))).convert("RGB")
    if img.width > width:
        img = img.resize((width, round(img.height * width / img.width)), Image.LANCZOS)
    buf = io.BytesIO()
    img.quantize(colors=colors, method=Image.Quantize.MEDIANCUT).save(buf, format="PNG", optimize=True)
    return base64.b64encode(buf.getvalue()).decode("ascii")


def main(argv: list[str] | None = None) -> None:
    """Write the notebooks; ``--execute KEY=VALUE ...``: run them first (``VIBEACT_NB_*`` settings) and store
    them with their outputs, as they are committed."""
    import argparse

    p = argparse.ArgumentParser(description="write (and run) the quickstart notebooks")
    p.add_argument("--execute", nargs="*", metavar="KEY=VALUE", default=None,
                   help="run each notebook with these environment settings and keep its outputs")
    p.add_argument("--only", nargs="*", default=None, help="notebook names (default: all)")
    args = p.parse_args(argv)
    env = dict(kv.split("=", 1) for kv in (args.execute or []))
    for name in args.only or NOTEBOOKS:
        nb = build(name)
        if args.execute is not None:
            nb = execute(nb, env)
        nbformat.write(nb, HERE / name)
        print(f"wrote {HERE / name}" + (" (executed)" if args.execute is not None else ""))


if __name__ == "__main__":
    main()
