"""Routing of the estimator, through its public API: finger i's outputs depend on finger i's two microphones
(schema.MICROPHONES order: index-1, index-2, middle-1, ...) and, where the variant has per-finger parts, on
finger i's encoder / heads only. Checked for every variant by perturbing one input or one part at a time, on
a narrow architecture (routing does not depend on the layer widths; the full widths take seconds per forward on
a shared CPU)."""

from __future__ import annotations

import pytest
import torch

from vibeact import schema
from vibeact.estimator import Architecture, TactileEstimator
from vibeact.estimator.model import OUTPUT_KEYS, VARIANTS

WINDOW = 9_600
PER = schema.MICS_PER_FINGER


def _model(variant: str) -> TactileEstimator:
    torch.manual_seed(0)
    arch = Architecture(conv_channels=(8, 16, 16), temporal_channels=(32, 16), fusion_dim=16)
    model = TactileEstimator(variant, architecture=arch).eval()
    with torch.no_grad():  # gates away from 0.5 and unequal, so a swapped gate shows
        model.gate_logits.copy_(torch.linspace(-1.0, 1.0, schema.NUM_MICROPHONES))
    return model


def _audio(seed: int) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    # each microphone with its own level and a tone of its own, so that no two channels look alike
    t = torch.arange(WINDOW) / schema.AUDIO_SAMPLE_RATE
    tones = torch.stack([0.02 * (k + 1) * torch.sin(2 * torch.pi * (300 + 450 * k) * t) for k in range(8)])
    return tones + 0.01 * torch.randn(1, 8, WINDOW, generator=g)


def _out(model: TactileEstimator, audio: torch.Tensor) -> torch.Tensor:
    with torch.no_grad():
        out = model(audio)
    return torch.stack([out[k] for k in OUTPUT_KEYS], dim=-1)  # (B, 4 fingers, 3 outputs)


def _changed(a: torch.Tensor, b: torch.Tensor) -> list[bool]:
    """Per finger: did any output move (relative to its size)?"""
    scale = a.abs().amax(dim=(0, 2)).clamp_min(1e-6)
    return ((a - b).abs().amax(dim=(0, 2)) / scale > 1e-4).tolist()


def _assert_only(a, b, finger: int | None, what: str) -> None:
    moved = _changed(a, b)
    expected = [True] * 4 if finger is None else [f == finger for f in range(4)]
    assert moved == expected, f"{what}: fingers whose outputs moved {moved}, expected {expected}"
    for f in range(4):
        if not expected[f]:
            torch.testing.assert_close(a[:, f], b[:, f], rtol=1e-5, atol=1e-7)


@pytest.mark.parametrize("variant", VARIANTS)
def test_each_finger_hears_its_own_microphones_only(variant):
    model = _model(variant)
    audio = _audio(0)
    other = _audio(1) * 3.0
    cases, owners = [audio], []
    for g in range(4):
        x = audio.clone()
        x[:, PER * g:PER * (g + 1)] = other[:, PER * g:PER * (g + 1)]
        cases.append(x)
        owners.append((g, f"new audio on {schema.FINGERS[g]}'s microphones"))
        for k in range(PER):  # either microphone of the finger alone moves it too
            y = audio.clone()
            y[:, PER * g + k] = other[:, PER * g + k]
            cases.append(y)
            owners.append((g, f"microphone {schema.MICROPHONES[PER * g + k]}"))
    out = _out(model, torch.cat(cases))  # one forward: eval-mode samples do not see each other
    for i, (g, what) in enumerate(owners):
        _assert_only(out[:1], out[i + 1:i + 2], g, f"{variant}: {what}")


@pytest.mark.parametrize("variant", VARIANTS)
def test_each_gate_belongs_to_its_microphone_s_finger(variant):
    model = _model(variant)
    audio = _audio(0)
    base = _out(model, audio)
    for mic in range(schema.NUM_MICROPHONES):
        with torch.no_grad():
            model.gate_logits[mic] += 2.0
        _assert_only(base, _out(model, audio), mic // PER, f"{variant}: gate of {schema.MICROPHONES[mic]}")
        with torch.no_grad():
            model.gate_logits[mic] -= 2.0


def _nudge(module: torch.nn.Module, sign: float = 1.0) -> None:
    with torch.no_grad():
        for p in module.parameters():
            p.add_(sign * 0.05 * torch.sign(p + 1e-3))


@pytest.mark.parametrize("variant", VARIANTS)
def test_per_finger_parts_move_their_finger_only(variant):
    """ie_ih: encoder i and heads i are finger i's; se_ih: heads i are finger i's, the encoder everyone's;
    se_sh: both shared."""
    model = _model(variant)
    audio = _audio(0)
    base = _out(model, audio)
    for name, parts in (("encoder", model.encoders), ("heads", model.heads)):
        expected_n = 4 if (name == "encoder" and variant == "ie_ih") or (name == "heads" and variant != "se_sh") else 1
        assert len(parts) == expected_n, name
        for i, part in enumerate(parts):
            _nudge(part)
            _assert_only(base, _out(model, audio), i if expected_n == 4 else None, f"{variant}: {name} {i}")
            _nudge(part, -1.0)
        torch.testing.assert_close(_out(model, audio), base, rtol=1e-5, atol=1e-6)  # undone
