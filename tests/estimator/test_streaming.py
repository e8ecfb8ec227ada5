"""Streaming inference: agreement with the batch model, block-size invariance, reset, smoother, layout."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from vibeact import schema, tactile
from vibeact.audio.features import amplitude_scalars, compute_feature_stats
from vibeact.estimator import TactileEstimator
from vibeact.estimator.streaming import ALIGNED_TOLERANCE, MAGNITUDE_TOLERANCE, PROB_BOUND, StreamingEstimator

WINDOW = schema.AUDIO_WINDOW_SAMPLES
STEP = round(schema.AUDIO_SAMPLE_RATE * schema.CONTROL_DT)  # 720


def _audio(seconds: float, seed: int = 0) -> np.ndarray:
    """(samples, 8): noise with a slowly varying level per microphone, a tone, and two impacts."""
    rng = np.random.default_rng(seed)
    n = int(seconds * schema.AUDIO_SAMPLE_RATE)
    t = np.arange(n) / schema.AUDIO_SAMPLE_RATE
    env = (0.5 + 0.5 * np.sin(2 * np.pi * 1.7 * t + rng.uniform(0, 6, (8, 1)))) ** 3
    x = rng.standard_normal((8, n)) * 0.03 * env + 0.004 * np.sin(2 * np.pi * 2500 * t)
    for at in (0.35, 0.8):
        i = int(at * schema.AUDIO_SAMPLE_RATE)
        x[:, i:i + 600] += 0.3 * np.exp(-np.arange(600) / 80.0) * rng.standard_normal((8, 600))
    return x.T.astype(np.float32)


def _batch_windows(audio: np.ndarray, ends) -> torch.Tensor:
    padded = np.concatenate([np.zeros((WINDOW, 8), np.float32), audio])
    return torch.stack([torch.from_numpy(padded[s:s + WINDOW].T.copy()) for s in ends])


@pytest.fixture(scope="module")
def audio() -> np.ndarray:
    return _audio(1.3)


@pytest.fixture(scope="module")
def model(audio, randomize_batchnorm) -> TactileEstimator:
    """Random model with non-trivial BatchNorm statistics, fitted feature statistics, unequal microphone gates,
    and heads rescaled so the probabilities spread over (0, 1) (a fresh model's sit at 0.5 ± 0.02, which would
    make any bound vacuous)."""
    torch.manual_seed(0)
    m = TactileEstimator("ie_ih").eval()
    g = torch.Generator().manual_seed(1)
    randomize_batchnorm(m, g)
    ends = range(STEP, len(audio), STEP)
    wins = _batch_windows(audio, ends)
    m.set_feature_stats(compute_feature_stats([wins]))
    with torch.no_grad():
        m.gate_logits.copy_(torch.linspace(-1.0, 1.0, schema.NUM_MICROPHONES))  # gates that differ per mic
        out = m(wins)
        for i, head in enumerate(m.heads):
            for key, lin in (("onset_logit", head.onset), ("slip_logit", head.slip)):
                z = out[key][:, i]
                a = 2.0 / float(z.std())
                lin.weight.mul_(a)
                lin.bias.copy_(a * (lin.bias - z.mean()))
    return m


def _run(model, audio, step_every=STEP, chunk=STEP, **kw) -> tuple[list[int], np.ndarray, list[dict]]:
    """Push ``audio`` in blocks of ``chunk`` samples (split at step boundaries), stepping every ``step_every``."""
    se = StreamingEstimator(model, **kw)
    ends, outs, raws = [], [], []
    pos = 0
    for end in range(step_every, len(audio) + 1, step_every):
        while pos < end:
            n = min(chunk, end - pos)
            se.push(audio[pos:pos + n])
            pos += n
        outs.append(se.step())
        raws.append(se.last_output)
        ends.append(end)
    return ends, np.array(outs), raws


@pytest.mark.parametrize("precision", ["float32", "bfloat16"])
def test_streaming_matches_batch_within_the_stated_bound(model, audio, precision):
    ends, outs, raws = _run(model, audio, precision=precision)
    pred = model.predict(_batch_windows(audio, ends))
    for key in ("slip_prob", "onset_prob"):
        stream = np.array([r[key] for r in raws])
        batch = pred[key].numpy()
        assert batch.std() > 0.2  # the comparison is not vacuous
        diff = np.abs(stream - batch)
        assert np.median(diff) <= PROB_BOUND["median"], key
        assert np.percentile(diff, 95) <= PROB_BOUND["p95"], key
        assert diff.max() <= PROB_BOUND["max"], key
        assert ((stream > 0.5) == (batch > 0.5)).mean() >= PROB_BOUND["agreement"], key
    mag = np.array([r["magnitude"] for r in raws])
    assert np.abs(mag - pred["magnitude"].numpy()).max() <= MAGNITUDE_TOLERANCE
    # on steps where the frame grids coincide (s - 9600 a multiple of 512) the stream is the batch model
    aligned = np.array([(s - WINDOW) % 512 == 0 for s in ends])
    assert aligned.sum() >= 2
    tol = ALIGNED_TOLERANCE[precision]
    for key in ("slip_prob", "onset_prob", "magnitude"):
        stream = np.array([r[key] for r in raws])[aligned]
        assert np.abs(stream - pred[key].numpy()[aligned]).max() <= tol, key


@pytest.mark.parametrize("left_edge", ["batch", "stream"])
def test_incremental_equals_full_recompute(model, audio, left_edge):
    _, a, ra = _run(model, audio, precision="float32", left_edge=left_edge)
    _, b, rb = _run(model, audio, precision="float32", incremental=False, left_edge=left_edge)
    for key in ("slip_prob", "onset_prob", "magnitude"):
        np.testing.assert_allclose([r[key] for r in ra], [r[key] for r in rb], atol=1e-5, rtol=1e-5)
    np.testing.assert_array_equal(a[:, 0::3], b[:, 0::3])


def test_plain_conv_fallback_gives_the_same_numbers(model, audio):
    _, _, ra = _run(model, audio[:WINDOW + 20 * STEP], precision="float32")
    se = StreamingEstimator(model, precision="float32")
    for conv in se.convs:  # as on a torch build without oneDNN's fused, prepacked convolution
        conv.packed = None
    raws = []
    for end in range(STEP, WINDOW + 20 * STEP + 1, STEP):
        se.push(audio[end - STEP:end])
        se.step()
        raws.append(se.last_output)
    for key in ("slip_prob", "onset_prob", "magnitude"):
        np.testing.assert_allclose([r[key] for r in raws], [r[key] for r in ra], atol=1e-5, rtol=1e-5)


@pytest.mark.parametrize("step_every", [STEP, 20_000])
def test_block_size_does_not_change_results(model, audio, step_every):
    runs = [_run(model, audio, step_every=step_every, chunk=c, precision="float32") for c in (1, 700, 20_000)]
    ref = runs[0][2]
    for _, _, raws in runs[1:]:
        for key in ("slip_prob", "onset_prob", "magnitude"):
            np.testing.assert_allclose([r[key] for r in raws], [r[key] for r in ref], atol=1e-5, rtol=1e-5)


def test_reset_forgets_the_stream(model, audio):
    se = StreamingEstimator(model, precision="float32", smoother=True)
    first = []
    for i in range(40):
        se.push(audio[i * STEP:(i + 1) * STEP])
        first.append(se.step())
    se.reset()
    assert se.samples == 0
    again = []
    for i in range(40):
        se.push(audio[i * STEP:(i + 1) * STEP])
        again.append(se.step())
    np.testing.assert_allclose(again, first, atol=1e-6)


def test_smoother_changes_only_the_magnitudes(model, audio):
    _, raw, _ = _run(model, audio, precision="float32")
    _, smooth, _ = _run(model, audio, precision="float32", smoother=True)
    m_slots = [schema.tactile_index(f, "slip_magnitude") for f in schema.FINGERS]
    others = [i for i in range(schema.TACTILE_DIM) if i not in m_slots]
    np.testing.assert_array_equal(smooth[:, others], raw[:, others])
    expected = tactile.smooth_slip(raw[:, m_slots], schema.CONTROL_HZ)
    np.testing.assert_allclose(smooth[:, m_slots], expected, atol=1e-12)
    assert raw[:, m_slots].any()  # something was slipping, so the smoother had work


def test_output_layout_follows_schema(model, audio):
    se = StreamingEstimator(model, precision="float32")
    se.push(audio[:WINDOW + 3 * STEP])
    z = se.step()
    assert z.shape == (schema.TACTILE_DIM,) == (len(schema.TACTILE_NAMES),)
    out = se.last_output
    for i, finger in enumerate(schema.FINGERS):
        b = float(out["slip_prob"][i] > 0.5)
        assert z[schema.tactile_index(finger, "slip")] == b
        assert z[schema.tactile_index(finger, "onset")] == float(out["onset_prob"][i] > 0.5)
        assert z[schema.tactile_index(finger, "slip_magnitude")] == pytest.approx(
            b * min(max(out["magnitude"][i], 0.0), model.m_max))


def test_amplitude_scalars_match_the_feature_module(model, audio):
    se = StreamingEstimator(model, precision="float32")
    se.push(audio[:WINDOW + 1234])
    window = torch.from_numpy(audio[1234:WINDOW + 1234].T.copy())
    ref = (amplitude_scalars(window, model.feature_config) - model.features.amplitude_mean) \
        / model.features.amplitude_std
    torch.testing.assert_close(torch.from_numpy(se._amplitude()), ref, atol=1e-3, rtol=1e-4)


def test_amplitude_scalars_without_scipy_use_torchs_fft(model, audio, monkeypatch):
    from vibeact.estimator import streaming

    se = StreamingEstimator(model, precision="float32")
    se.push(audio[:WINDOW + 1234])
    ref = se._amplitude()
    monkeypatch.setattr(streaming, "_rfft", None)
    np.testing.assert_allclose(se._amplitude(), ref, atol=1e-4, rtol=1e-5)


def test_banded_mel_matmul_equals_the_dense_filterbank(model):
    se = StreamingEstimator(model, precision="float32")
    work = sum((k1 - k0) * (f1 - f0) for k0, k1, f0, f1 in se.mel_blocks)
    assert len(se.mel_blocks) == 3 and work < 0.5 * se.fb2.numel() / 2  # a third of the dense matmul's work
    starts, ends = [b[2] for b in se.mel_blocks], [b[3] for b in se.mel_blocks]
    assert starts == [0, *ends[:-1]] and ends[-1] == se.fb2.shape[1]  # every filter in exactly one block
    frames = torch.randn(5, schema.NUM_MICROPHONES, se.n_fft, generator=torch.Generator().manual_seed(0)) * 0.05
    spec = torch.view_as_real(torch.fft.rfft(frames, dim=-1)).square()
    dense = torch.mm(spec.view(-1, se.fb2.shape[0]), se.fb2).clamp(min=se.config.amin).log10()
    ref = torch.addcmul(se.mel_shift, dense.view(5, schema.NUM_MICROPHONES, -1), se.mel_scale)
    torch.testing.assert_close(se._logmel(frames), ref, atol=1e-5, rtol=1e-5)


def test_before_200_ms_the_missing_audio_is_silence(model, audio):
    se = StreamingEstimator(model, precision="float32")
    se.push(audio[:3 * STEP])
    se.step()
    pred = model.predict(_batch_windows(audio, [3 * STEP]))
    assert np.abs(se.last_output["slip_prob"] - pred["slip_prob"].numpy()[0]).max() <= PROB_BOUND["p95"]


def test_rejects_bad_blocks(model):
    se = StreamingEstimator(model, precision="float32")
    with pytest.raises(ValueError, match="audio block"):
        se.push(np.zeros((10, 4), np.float32))
    se.push(np.zeros((0, 8), np.float32))
    assert se.step().shape == (schema.TACTILE_DIM,)


def _reference(model, audio: np.ndarray, s: int) -> dict:
    """The streaming definition computed with the model's own modules: torchaudio log-mel on the absolute frame
    grid (reflect-padded about the last sample), the encoders on the last 26 frames with their own padding, of
    which the last 19 columns are exactly the left-valid ones (the gates scaling the spectrograms first), then
    attention and heads."""
    hop, n_in = 512, 26
    newest = (s - 384) // hop
    first = newest - n_in + 1
    a = (first - 2) * hop  # two extra frames so torchaudio's left reflect padding falls on dropped frames
    padded = np.concatenate([np.zeros((max(0, -a), 8), np.float32), audio[max(a, 0):s]])
    seg = torch.from_numpy(padded.T.copy())[None]  # (1, 8, s - a)
    with torch.no_grad():
        mel, _ = model.features(seg)
        mel = mel[:, :, 2:2 + n_in]  # (1, 8, 26, 64)
        amp = model.features(torch.from_numpy(
            np.concatenate([np.zeros((WINDOW, 8), np.float32), audio[:s]])[-WINDOW:].T.copy())[None])[1]
        embs = []
        gated = mel[0] * model.gates()[:, None, None]
        for i in range(schema.NUM_FINGERS):
            enc = model.finger_modules(i)[0]
            seq = enc.sequence(gated[2 * i:2 * i + 2, None])[:, :, -19:]
            embs.append(enc.attention(seq))
        emb = torch.cat(embs)
        outs = [model.finger_modules(i)[1](emb[None, 2 * i:2 * i + 2], amp[:, 2 * i:2 * i + 2])
                for i in range(schema.NUM_FINGERS)]
    onset, slip, mag = (torch.cat(o).numpy() for o in zip(*outs, strict=True))
    return {"onset_prob": 1 / (1 + np.exp(-onset)), "slip_prob": 1 / (1 + np.exp(-slip)), "magnitude": mag}


def test_cached_stream_equals_its_definition(model, audio):
    ends, _, raws = _run(model, audio, precision="float32", left_edge="stream")
    for s, raw in list(zip(ends, raws, strict=True))[::7]:
        ref = _reference(model, audio, s)
        for key in ("slip_prob", "onset_prob", "magnitude"):
            np.testing.assert_allclose(raw[key], ref[key], atol=2e-4, rtol=1e-3, err_msg=f"{key} at sample {s}")
