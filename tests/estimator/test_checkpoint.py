"""Estimator checkpoints: safetensors + JSON config through huggingface_hub, never a pickle."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
import torch

from vibeact import schema
from vibeact.audio.features import compute_feature_stats
from vibeact.data.meta import VibeactMeta
from vibeact.errors import SchemaMismatchError, VibeactDataError
from vibeact.estimator import TactileEstimator
from vibeact.estimator import checkpoint as ckpt

WINDOW = 9_600


@pytest.fixture(autouse=True)
def _no_pickle(monkeypatch):
    """Loading a checkpoint must never unpickle: torch.load fails the test if called."""

    def refuse(*args, **kwargs):
        raise AssertionError("torch.load called")

    monkeypatch.setattr(torch, "load", refuse)


def _audio(n: int = 4, seed: int = 0) -> torch.Tensor:
    return torch.randn(n, 8, WINDOW, generator=torch.Generator().manual_seed(seed)) * 0.01


def _trained(variant: str = "se_sh") -> TactileEstimator:
    """A model whose weights, BatchNorm statistics, gates and feature statistics all differ from a fresh one."""
    torch.manual_seed(0)
    model = TactileEstimator(variant)
    model.set_feature_stats(compute_feature_stats([_audio(6, seed=1)]))
    opt = torch.optim.SGD(model.parameters(), lr=0.01)
    out = model(_audio(4, seed=2))
    (out["slip_logit"].sum() + out["magnitude"].sum()).backward()
    opt.step()
    return model.eval()


def test_round_trip_gives_identical_outputs(tmp_path):
    model = _trained("se_ih")
    model.save_pretrained(tmp_path / "ckpt")
    files = sorted(p.name for p in (tmp_path / "ckpt").iterdir())
    assert files == ["README.md", "config.json", "model.safetensors"]
    config = json.loads((tmp_path / "ckpt" / "config.json").read_text())
    assert config["format"] == ckpt.CHECKPOINT_FORMAT
    assert config["variant"] == "se_ih"
    assert config["schema_version"] == schema.SCHEMA_VERSION
    assert config["microphones"] == list(schema.MICROPHONES)
    assert config["features"]["n_fft"] == 2048 and config["features"]["f_min"] == 500.0
    assert config["stats"]["logmel_mean"] == pytest.approx(model.stats.logmel_mean)
    assert config["vibeact_version"]

    loaded = TactileEstimator.from_pretrained(tmp_path / "ckpt")
    assert not loaded.training and loaded.variant == "se_ih"
    assert loaded.checkpoint_file == str(tmp_path / "ckpt" / "config.json")
    assert loaded.stats == model.stats
    audio = _audio(3, seed=3)
    with torch.no_grad():
        a, b = model(audio), loaded(audio)
    for key in a:
        assert torch.equal(a[key], b[key]), key
    assert torch.equal(model.predict(audio)["tactile"], loaded.predict(audio)["tactile"])


def test_weights_are_safetensors_without_derived_buffers(tmp_path):
    from safetensors import safe_open

    TactileEstimator("se_sh").save_pretrained(tmp_path)
    with safe_open(str(tmp_path / "model.safetensors"), framework="pt") as f:
        keys = set(f.keys())
    assert "gate_logits" in keys
    assert not any(k.startswith("features.") for k in keys)  # window, filterbank, stats: from the config


def _tamper(src: Path, dst: Path, **changes) -> Path:
    shutil.copytree(src, dst)
    config = json.loads((dst / "config.json").read_text())
    config.update(changes)
    (dst / "config.json").write_text(json.dumps(config))
    return dst


def test_tampered_config_is_refused(tmp_path):
    TactileEstimator("se_sh").save_pretrained(tmp_path / "ok")
    swapped = list(schema.MICROPHONES)
    swapped[0], swapped[1] = swapped[1], swapped[0]
    bad_mics = _tamper(tmp_path / "ok", tmp_path / "mics", microphones=swapped)
    with pytest.raises(SchemaMismatchError, match="microphones") as err:
        TactileEstimator.from_pretrained(bad_mics)
    assert str(bad_mics / "config.json") in str(err.value) and "index-2" in str(err.value)

    bad_major = _tamper(tmp_path / "ok", tmp_path / "major", schema_version="2.0")
    with pytest.raises(SchemaMismatchError, match="schema_version") as err:
        TactileEstimator.from_pretrained(bad_major)
    assert str(bad_major / "config.json") in str(err.value) and "2.0" in str(err.value)

    minor = _tamper(tmp_path / "ok", tmp_path / "minor", schema_version="1.7")
    TactileEstimator.from_pretrained(minor)  # another minor version is compatible

    other = _tamper(tmp_path / "ok", tmp_path / "format", format="someone-elses-model")
    with pytest.raises(SchemaMismatchError, match="format"):
        TactileEstimator.from_pretrained(other)


def test_weights_that_do_not_fit_the_config_are_refused(tmp_path):
    TactileEstimator("se_sh").save_pretrained(tmp_path / "ok")
    wrong = _tamper(tmp_path / "ok", tmp_path / "variant", variant="ie_ih")
    with pytest.raises(SchemaMismatchError, match="weights"):
        TactileEstimator.from_pretrained(wrong)


def test_no_pickle_fallback(tmp_path):
    folder = tmp_path / "pickled"
    TactileEstimator("se_sh").save_pretrained(folder)
    (folder / "model.safetensors").rename(folder / "pytorch_model.bin")
    with pytest.raises(VibeactDataError, match="model.safetensors"):
        TactileEstimator.from_pretrained(folder)


def test_direct_construction_checks_the_schema():
    with pytest.raises(SchemaMismatchError, match="schema_version"):
        TactileEstimator("se_sh", schema_version="0.9")
    with pytest.raises(SchemaMismatchError, match="microphones"):
        TactileEstimator("se_sh", microphones=list(reversed(schema.MICROPHONES)))


def test_check_compatible_with_datasets(tmp_path):
    model = TactileEstimator("se_sh")
    model.save_pretrained(tmp_path / "ckpt")
    model = TactileEstimator.from_pretrained(tmp_path / "ckpt")
    model.check_compatible(schema.audio_info())

    root = tmp_path / "dataset"
    VibeactMeta(audio={**schema.audio_info(), "bit_depth": 24}).save(root)
    model.check_compatible(root)
    model.check_compatible(VibeactMeta.load(root))
    model.check_compatible(json.loads((root / schema.VIBEACT_META_PATH).read_text()))

    swapped = {**schema.audio_info(), "channel_names": list(reversed(schema.MICROPHONES))}
    with pytest.raises(SchemaMismatchError, match="microphone layouts differ") as err:
        model.check_compatible(swapped)
    assert str(tmp_path / "ckpt" / "config.json") in str(err.value) and "field 'microphones'" in str(err.value)

    meta = json.loads((root / schema.VIBEACT_META_PATH).read_text())
    meta["schema_version"] = "2.1"
    with pytest.raises(SchemaMismatchError, match="schema_version") as err:
        model.check_compatible(meta)
    assert "2.1" in str(err.value)

    with pytest.raises(SchemaMismatchError, match="sample rates differ"):
        model.check_compatible({**schema.audio_info(), "sample_rate": 44_100})


def test_check_compatible_with_an_ingested_dataset(ingested):
    from vibeact.data.dataset import open_dataset

    TactileEstimator("se_sh").check_compatible(open_dataset(ingested.repo_id, root=ingested.root))
    TactileEstimator("se_sh").check_compatible(ingested.root)


class _FakeHub:
    """Stands in for the Hub: push_to_hub uploads into a folder, hf_hub_download reads from it."""

    def __init__(self, store: Path) -> None:
        self.store = store

    def api(self, token=None):
        hub = self

        class Api:
            def create_repo(self, repo_id, private=None, exist_ok=False, **kw):
                return type("Url", (), {"repo_id": repo_id})()

            def upload_folder(self, repo_id, folder_path, **kw):
                shutil.copytree(folder_path, hub.store / repo_id, dirs_exist_ok=True)
                return f"fake://{repo_id}"

        return Api()

    def download(self, repo_id, filename, **kw):
        path = self.store / repo_id / filename
        if not path.exists():
            from huggingface_hub.errors import EntryNotFoundError

            raise EntryNotFoundError(filename)
        return str(path)


def test_push_to_hub_and_from_pretrained_by_repo_id(tmp_path, monkeypatch):
    import huggingface_hub
    import huggingface_hub.hub_mixin as hub_mixin

    hub = _FakeHub(tmp_path / "hub")
    monkeypatch.setattr(hub_mixin, "HfApi", hub.api)
    monkeypatch.setattr(hub_mixin, "hf_hub_download", hub.download)
    monkeypatch.setattr(huggingface_hub, "hf_hub_download", hub.download)

    model = _trained("se_sh")
    model.push_to_hub("vibeact-tests/estimator")
    assert (tmp_path / "hub" / "vibeact-tests/estimator" / "model.safetensors").exists()
    loaded = TactileEstimator.from_pretrained("vibeact-tests/estimator")
    audio = _audio(2, seed=5)
    with torch.no_grad():
        assert torch.equal(model(audio)["slip_logit"], loaded(audio)["slip_logit"])


def _old_layout_weights(model: TactileEstimator) -> dict[str, torch.Tensor]:
    """The weights as the format-1 layout stored them: flat temporal Sequential (conv, BN, ReLU per conv) and a
    two-layer magnitude head (Linear 136 → 32, ReLU, Linear 32 → 1)."""
    out = {}
    for key, value in model.state_dict().items():
        parts = key.split(".")
        if "temporal" in parts:  # encoders.E.temporal.J.K.* → encoders.E.temporal.(3J + K).*
            i = parts.index("temporal")
            parts[i + 1:i + 3] = [str(3 * int(parts[i + 1]) + int(parts[i + 2]))]
            out[".".join(parts)] = value
        elif "magnitude" in parts:
            i = parts.index("magnitude")
            stem, leaf = ".".join(parts[:i + 1]), parts[-1]
            out[f"{stem}.0.{leaf}"] = torch.zeros(32, 136) if leaf == "weight" else torch.zeros(32)
            out[f"{stem}.2.{leaf}"] = torch.zeros(1, 32) if leaf == "weight" else torch.zeros(1)
        else:
            out[key] = value
    return out


def test_old_layout_checkpoints_refuse_to_load(tmp_path):
    from safetensors.torch import save_file

    TactileEstimator("se_sh").save_pretrained(tmp_path / "ok")
    assert json.loads((tmp_path / "ok" / "config.json").read_text())["format_version"] == 2
    old = _tamper(tmp_path / "ok", tmp_path / "old", format_version=1)
    save_file(_old_layout_weights(TactileEstimator("se_sh")), str(old / "model.safetensors"))
    with pytest.raises(SchemaMismatchError, match="another estimator layout.*retrain") as err:
        TactileEstimator.from_pretrained(old)
    text = str(err.value)
    assert str(old / "config.json") in text and "format_version" in text and "found 1" in text
    # the same weights under a hand-edited version number still do not load
    relabelled = _tamper(old, tmp_path / "relabelled", format_version=2)
    with pytest.raises(SchemaMismatchError, match="weights"):
        TactileEstimator.from_pretrained(relabelled)
