"""Estimator checkpoints: safetensors weights + a JSON config, and the compatibility rules around them.

A checkpoint folder (or Hub model repo) holds::

    model.safetensors   the weights (no pickle: loading never calls torch.load)
    config.json         format, variant, feature settings, normalisation statistics, architecture,
                        schema.SCHEMA_VERSION, schema.MICROPHONES, schema.FINGERS, vibeact version
    README.md           model card written by huggingface_hub

:class:`~vibeact.estimator.model.TactileEstimator` saves and loads them through huggingface_hub's
``PyTorchModelHubMixin`` (``save_pretrained``, ``from_pretrained``, ``push_to_hub``); this module holds the
parts that are not the model: the config's identity fields, their validation, strict safetensors loading and
:func:`check_compatible` against a dataset.

A checkpoint is refused when its layout (``format_version``), its schema **major** version or its microphone
(or finger) order differs from this vibeact's, and :func:`check_compatible` refuses a dataset whose schema
major version, microphone layout or sample rate differs from the checkpoint's.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from vibeact import schema
from vibeact.data.meta import code_version
from vibeact.errors import SchemaMismatchError, VibeactDataError

#: ``format`` field of every estimator config.json.
CHECKPOINT_FORMAT = "vibeact-tactile-estimator"
#: Version of the config layout itself (bumped when fields or the weights' layout change meaning). 2: the
#: network of Table S.1 to the letter (gates on the spectrograms, dropout in the temporal block, Linear 136 → 1
#: magnitude head in mm/s); version-1 checkpoints are refused, their weights mean something else.
CHECKPOINT_FORMAT_VERSION = 2
#: What each older layout was, for the refusal message.
OLD_LAYOUTS = {1: "microphone gates on the embeddings, no dropout after the temporal convs, a two-layer softplus "
                  "magnitude head in m/s"}
CONFIG_FILE = "config.json"
WEIGHTS_FILE = "model.safetensors"


def schema_major(version: str) -> str:
    return str(version).split(".")[0]


def identity_fields() -> dict[str, Any]:
    """The fields that tie a checkpoint to this vibeact's schema."""
    return {
        "format": CHECKPOINT_FORMAT,
        "format_version": CHECKPOINT_FORMAT_VERSION,
        "schema_version": schema.SCHEMA_VERSION,
        "microphones": list(schema.MICROPHONES),
        "fingers": list(schema.FINGERS),
        "vibeact_version": code_version(),
    }


def validate_config(config: Mapping, file: str | Path | None = None) -> None:
    """Refuse a config written for another schema major version or microphone / finger order.

    Raises
    ------
    SchemaMismatchError
        Naming ``file`` and the offending field.
    """
    fmt = config.get("format", CHECKPOINT_FORMAT)
    if fmt != CHECKPOINT_FORMAT:
        raise SchemaMismatchError("not a vibeact tactile-estimator checkpoint", file=file, field="format",
                                  expected=CHECKPOINT_FORMAT, found=str(fmt))
    layout = config.get("format_version", CHECKPOINT_FORMAT_VERSION)
    if layout != CHECKPOINT_FORMAT_VERSION:
        what = OLD_LAYOUTS.get(layout, "an unknown layout")
        raise SchemaMismatchError(
            f"checkpoint of another estimator layout ({what}); retrain it with this vibeact "
            "(recipes/train_estimator.py)", file=file, field="format_version",
            expected=str(CHECKPOINT_FORMAT_VERSION), found=str(layout))
    version = str(config.get("schema_version", ""))
    if schema_major(version) != schema_major(schema.SCHEMA_VERSION):
        raise SchemaMismatchError(
            "checkpoint written with an incompatible schema", file=file, field="schema_version",
            expected=f"{schema_major(schema.SCHEMA_VERSION)}.x", found=version or "none",
        )
    mics = config.get("microphones")
    if mics is None or list(mics) != list(schema.MICROPHONES):
        raise SchemaMismatchError("checkpoint microphone layout differs from this vibeact's", file=file,
                                  field="microphones", expected=str(list(schema.MICROPHONES)), found=str(mics))
    fingers = config.get("fingers", list(schema.FINGERS))
    if list(fingers) != list(schema.FINGERS):
        raise SchemaMismatchError("checkpoint finger order differs from this vibeact's", file=file,
                                  field="fingers", expected=str(list(schema.FINGERS)), found=str(fingers))


def read_config(path: str | Path) -> dict:
    """Read and validate a checkpoint's config.json."""
    path = Path(path)
    try:
        config = json.loads(path.read_text())
    except FileNotFoundError as exc:
        raise VibeactDataError("checkpoint has no config", file=path, field="config",
                               expected=f"{CONFIG_FILE} beside {WEIGHTS_FILE}") from exc
    except json.JSONDecodeError as exc:
        raise VibeactDataError(f"invalid JSON ({exc})", file=path, field="config") from exc
    if not isinstance(config, dict):
        raise VibeactDataError("config is not a JSON object", file=path, field="config")
    validate_config(config, path)
    return config


def write_config(path: str | Path, config: Mapping) -> None:
    Path(path).write_text(json.dumps(dict(config), indent=2, sort_keys=False) + "\n")


def resolve_file(model_id: str, filename: str, **hub_kwargs) -> Path:
    """A checkpoint file from a local folder or a Hub model repo (downloaded through the HF cache)."""
    if os.path.isdir(model_id):
        path = Path(model_id) / filename
        if not path.exists():
            raise VibeactDataError("checkpoint file missing", file=path, field=filename,
                                   expected=f"{CONFIG_FILE} and {WEIGHTS_FILE}")
        return path
    from huggingface_hub import hf_hub_download

    return Path(hf_hub_download(repo_id=model_id, filename=filename, **hub_kwargs))


def load_weights(model, path: str | Path, map_location: str = "cpu") -> None:
    """Strictly load safetensors weights into ``model`` (never a pickle)."""
    from safetensors.torch import load_model

    try:
        load_model(model, str(path), strict=True, device=map_location)
    except RuntimeError as exc:
        raise SchemaMismatchError(f"weights do not fit the config's architecture ({exc})", file=path,
                                  field="weights") from exc


# ── compatibility with a dataset ──────────────────────────────────────────────────────────────────────


def _dataset_layout(obj: Any) -> tuple[str | None, dict, str]:
    """``(schema_version or None, audio layout dict, where)`` of a dataset, its meta, its root or a layout."""
    from vibeact.data.meta import VibeactMeta

    if isinstance(obj, str | os.PathLike):
        root = Path(obj)
        meta = VibeactMeta.load(root)
        return meta.schema_version, dict(meta.audio), str(root / schema.VIBEACT_META_PATH)
    if hasattr(obj, "meta") and isinstance(obj.meta, VibeactMeta):  # a VibeactDataset
        return obj.meta.schema_version, dict(obj.meta.audio), str(Path(obj.root) / schema.VIBEACT_META_PATH)
    if isinstance(obj, VibeactMeta):
        return obj.schema_version, dict(obj.audio), schema.VIBEACT_META_PATH
    if isinstance(obj, Mapping):
        if "audio" in obj and isinstance(obj["audio"], Mapping):  # meta/vibeact.json contents
            audio = obj["audio"].get(schema.AUDIO_KEY, obj["audio"])
            return obj.get("schema_version"), dict(audio), schema.VIBEACT_META_PATH
        return obj.get("schema_version"), dict(obj), "audio layout"  # schema.audio_info()-style dict
    raise TypeError(f"check_compatible: expected a dataset, its root, its VibeactMeta or an audio layout dict, "
                    f"got {type(obj).__name__}")


def check_compatible(config: Mapping, dataset_meta_or_audio_layout: Any, *,
                     checkpoint_file: str | Path | None = None) -> None:
    """Refuse to run a checkpoint on a dataset it was not made for.

    Compares the checkpoint's schema major version, microphone order and sample rate with the dataset's
    (``meta/vibeact.json``: ``schema_version`` and ``audio.channel_names`` / ``audio.sample_rate``).

    Raises
    ------
    SchemaMismatchError
        Naming the checkpoint's config file, the dataset's metadata file and the field.
    """
    version, audio, where = _dataset_layout(dataset_meta_or_audio_layout)
    ckpt = str(checkpoint_file) if checkpoint_file is not None else f"checkpoint {CONFIG_FILE}"

    def fail(what: str, field: str, expected: Any, found: Any) -> None:
        raise SchemaMismatchError(f"{what} (dataset: {where})", file=ckpt, field=field,
                                  expected=str(expected), found=str(found))

    ck_version = str(config.get("schema_version", ""))
    if version is not None and schema_major(version) != schema_major(ck_version):
        fail("checkpoint and dataset schema major versions differ", "schema_version",
             f"{schema_major(ck_version)}.x (checkpoint)", f"{version} (dataset)")
    names = audio.get("channel_names")
    if names is None:
        fail("dataset has no microphone layout", "microphones", config.get("microphones"), None)
    if list(names) != list(config.get("microphones", [])):
        fail("checkpoint and dataset microphone layouts differ", "microphones",
             f"{list(config.get('microphones', []))} (checkpoint)", f"{list(names)} (dataset)")
    channels = audio.get("channels")
    if channels is not None and int(channels) != len(config.get("microphones", [])):
        fail("checkpoint and dataset channel counts differ", "microphones",
             len(config.get("microphones", [])), channels)
    rate = audio.get("sample_rate")
    ck_rate = config.get("features", {}).get("sample_rate", schema.AUDIO_SAMPLE_RATE)
    if rate is not None and int(rate) != int(ck_rate):
        fail("checkpoint and dataset sample rates differ", "features.sample_rate", ck_rate, rate)
