"""The vibro-acoustic synthesizer of the synthetic rig (vibeact.audio.synth)."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from vibeact import schema
from vibeact.audio.synth import (
    PHYSICS_HZ,
    RANGES,
    SAMPLES_PER_STEP,
    SynthParams,
    VibroSynth,
    quantize,
)

SPS = 48  # samples per 1 ms physics step at 48 kHz
FINGERS = 4
JOINTS = 23
#: hand joints of each finger in schema.JOINTS (arm joints 0..6 first)
FINGER_JOINTS = {f: list(range(7 + 4 * f, 11 + 4 * f)) for f in range(FINGERS)}
ARM_JOINTS = list(range(7))


def _inputs(steps: int) -> dict[str, np.ndarray]:
    return {
        "contact": np.zeros((steps, FINGERS), dtype=bool),
        "normal_force": np.zeros((steps, FINGERS)),
        "slip_speed": np.zeros((steps, FINGERS)),
        "approach_speed": np.zeros((steps, FINGERS)),
        "texture_freq": np.zeros((steps, FINGERS)),
        "joint_speed": np.zeros((steps, JOINTS)),
    }


def _sliding(steps: int, finger: int, speed: float, force: float, texture: float = 0.0) -> dict[str, np.ndarray]:
    """``finger`` touching from the first step (no approach, so no onset transient) and sliding steadily."""
    x = _inputs(steps)
    x["contact"][:, finger] = True
    x["normal_force"][:, finger] = force
    x["slip_speed"][:, finger] = speed
    x["texture_freq"][:, finger] = texture
    return x


def _rms(y: np.ndarray) -> np.ndarray:
    return np.sqrt(np.mean(y**2, axis=0))


def _finger_rms(y: np.ndarray) -> np.ndarray:
    """RMS of each finger's two microphones together: (4,)."""
    return np.sqrt(np.mean(y.reshape(len(y), FINGERS, 2) ** 2, axis=(0, 2)))


def _busy(steps: int, seed: int = 0) -> dict[str, np.ndarray]:
    """Everything at once: toggling contacts with onsets, slow and fast sliding, moving joints."""
    rng = np.random.default_rng(seed)
    t = np.arange(steps) / PHYSICS_HZ
    x = _inputs(steps)
    x["contact"][:] = np.sin(2 * np.pi * 3.0 * t[:, None] + rng.uniform(0, 6, FINGERS)) > -0.2
    x["normal_force"][:] = np.where(x["contact"], rng.uniform(0.3, 4.0, FINGERS), 0.0)
    x["slip_speed"][:] = np.where(x["contact"], 0.04 * (1.05 + np.sin(2 * np.pi * 1.3 * t[:, None])), 0.0)
    x["approach_speed"][:] = rng.uniform(0.0, 0.4, (steps, FINGERS))
    x["texture_freq"][:] = rng.choice([0.0, 300.0, 2000.0], FINGERS)
    x["joint_speed"][:] = 1.5 * np.sin(2 * np.pi * 0.8 * t[:, None] + rng.uniform(0, 6, JOINTS))
    return x


@pytest.fixture(scope="module")
def params() -> list[SynthParams]:
    """The nominal setting and two random session settings."""
    return [SynthParams(), SynthParams.sample(np.random.default_rng(11)), SynthParams.sample(np.random.default_rng(12))]


@pytest.fixture(scope="module")
def synths(params) -> list[VibroSynth]:
    return [VibroSynth(p, seed=i) for i, p in enumerate(params)]


def _render(synth: VibroSynth, x: dict[str, np.ndarray]) -> np.ndarray:
    synth.reset()
    return synth.render(**x)


# ── shapes and constants ────────────────────────────────────────────────────────────────────────────


def test_rates_and_output_layout(synths):
    assert (PHYSICS_HZ, SAMPLES_PER_STEP) == (1000, SPS)
    assert schema.NUM_MICROPHONES == 8
    s = synths[0]
    y = _render(s, _inputs(15))
    assert y.shape == (15 * SPS, 8) and y.dtype == np.float64 and y.flags.c_contiguous
    assert s.render(**_inputs(0)).shape == (0, 8)


def test_bad_input_shape_names_the_field(synths):
    x = _inputs(10)
    x["joint_speed"] = np.zeros((10, 22))
    with pytest.raises(ValueError, match="joint_speed"):
        synths[0].render(**x)
    x = _inputs(10)
    x["slip_speed"] = np.zeros((9, 4))
    with pytest.raises(ValueError, match="slip_speed"):
        synths[0].render(**x)


# ── sliding ────────────────────────────────────────────────────────────────────────────────────────


@pytest.mark.parametrize("finger", range(FINGERS))
def test_slip_speed_raises_that_fingers_energy_above_crosstalk(synths, finger):
    for s in synths:
        levels = []
        for speed in (0.003, 0.02, 0.1):
            r = _finger_rms(_render(s, _sliding(300, finger, speed, 1.0))[50 * SPS:])
            levels.append(r[finger])
            others = np.delete(r, finger)
            # cross-talk into the other fingers is at least 6 dB below the direct sound
            assert r[finger] > 2.0 * others.max(), (speed, r)
        assert levels[0] < levels[1] < levels[2], levels
        assert levels[2] > 2.0 * levels[0]


@pytest.mark.parametrize("finger", [0, 3])
def test_normal_force_raises_that_fingers_energy(synths, finger):
    for s in synths:
        levels = [_finger_rms(_render(s, _sliding(300, finger, 0.02, f))[50 * SPS:])[finger] for f in (0.3, 1.0, 3.0)]
        assert levels[0] < levels[1] < levels[2], levels
        assert levels[2] > 1.5 * levels[0]


def test_friction_band_moves_up_with_slip_speed(synths):
    for s in synths:
        centroids = []
        for speed in (0.012, 0.04, 0.15):
            y = _render(s, _sliding(600, 1, speed, 1.0))[100 * SPS:, 2]
            power = np.abs(np.fft.rfft(y)) ** 2
            centroids.append(np.sum(power * np.fft.rfftfreq(len(y), 1 / 48_000)) / np.sum(power))
        assert centroids[0] < centroids[1] < centroids[2], centroids
        assert centroids[2] > 1.25 * centroids[0]


def _kurtosis(y: np.ndarray) -> float:
    return float(np.mean(y**4) / np.mean(y**2) ** 2)


@pytest.mark.parametrize("finger", range(FINGERS))
def test_stick_slip_makes_slow_sliding_impulsive(synths, finger):
    """At the stick-slip speed (a few mm/s) the sound comes in clicks; fast sliding is Gaussian noise."""
    for s in synths:
        slow = _render(s, _sliding(1000, finger, s.params.stickslip_speed, 1.0))[100 * SPS:, 2 * finger]
        fast = _render(s, _sliding(1000, finger, 0.1, 1.0))[100 * SPS:, 2 * finger]
        assert _kurtosis(fast) < 3.3  # Gaussian: 3
        assert _kurtosis(slow) > _kurtosis(fast) + 0.5


def test_sliding_level_is_realistic(synths):
    """20 mm/s at 1 N: about -30..-20 dBFS RMS on the finger's microphones (mic gain and EQ add a few dB)."""
    for s in synths:
        for finger in range(FINGERS):
            r = _finger_rms(_render(s, _sliding(300, finger, 0.02, 1.0))[50 * SPS:])[finger]
            assert -34.0 < 20 * np.log10(r) < -16.0


def test_texture_tone_at_slip_speed_times_spatial_frequency(synths):
    s = synths[0]
    speed, texture = 0.05, 20_000.0  # 1 kHz
    with_tone = _render(s, _sliding(1000, 1, speed, 1.0, texture))[100 * SPS:, 2]
    without = _render(s, _sliding(1000, 1, speed, 1.0, 0.0))[100 * SPS:, 2]
    freqs = np.fft.rfftfreq(len(with_tone), 1 / 48_000)
    pw, p0 = np.abs(np.fft.rfft(with_tone)) ** 2, np.abs(np.fft.rfft(without)) ** 2
    at = np.abs(freqs - speed * texture) < 3.0
    assert pw[at].max() > 30 * p0[at].max()  # a line at 1 kHz that the texture-less surface does not have
    off = (np.abs(freqs - 1500.0) < 100.0)  # no line between the fundamental and its second harmonic
    assert pw[off].max() < 30 * np.median(p0[off])


# ── onsets ─────────────────────────────────────────────────────────────────────────────────────────


@pytest.mark.parametrize("finger", range(FINGERS))
def test_onset_transient_follows_each_true_onset_and_grows_with_approach_speed(synths, finger):
    speeds = (0.02, 0.08, 0.3)
    onsets = (100, 300, 500)
    x = _inputs(700)
    for step, v in zip(onsets, speeds, strict=True):
        x["contact"][step:step + 60, finger] = True
        x["normal_force"][step:step + 60, finger] = 1.0
        x["approach_speed"][step, finger] = v
    for s, p in zip(synths, (s.params for s in synths), strict=True):
        y = np.abs(_render(s, x)[:, 2 * finger:2 * finger + 2]).max(axis=1)
        floor = 10 ** (max(p.noise_floor_dbfs[2 * finger:2 * finger + 2]) / 20)
        threshold = 12 * floor
        peaks = []
        for step in onsets:
            t0 = step * SPS
            assert y[t0 - 20 * SPS:t0].max() < threshold  # quiet before (previous transient has decayed)
            first = t0 + int(np.argmax(y[t0:] > threshold))
            assert y[first] > threshold and first - t0 <= 3 * SPS  # within 3 ms of the true onset
            peaks.append(y[t0:t0 + 30 * SPS].max())
        assert peaks[0] < peaks[1] < peaks[2], peaks


def test_fast_onsets_reach_about_minus_6_dbfs_and_rarely_clip(synths):
    for s in synths:
        x = _inputs(400)
        x["contact"][100:, :] = True
        x["approach_speed"][100, :] = 0.5
        peak_db = 20 * np.log10(np.abs(_render(s, x)).max())
        assert -14.0 < peak_db < -1.0
        busy = _render(s, _busy(3000))
        _, clipped = quantize(busy)
        assert clipped < 1e-4


def test_contact_without_approach_speed_and_release_are_silent(synths):
    s = synths[0]
    x = _inputs(300)
    x["contact"][100:200, 0] = True  # touches and lets go without moving: no impact, no sliding
    y = _render(s, x)
    floor = 10 ** (np.array(s.params.noise_floor_dbfs) / 20)
    assert np.all(_rms(y) < 1.3 * floor)


# ── noise floor, servos ────────────────────────────────────────────────────────────────────────────


def test_rest_is_the_noise_floor(synths):
    for s in synths:
        y = _render(s, _inputs(500))
        floor = 10 ** (np.array(s.params.noise_floor_dbfs) / 20)
        ratio = _rms(y) / floor
        assert np.all((ratio > 0.8) & (ratio < 1.25)), ratio
        assert np.all(np.abs(y.mean(axis=0)) < 0.1 * floor)
        assert -75 < 20 * np.log10(_rms(y).mean()) < -65


def test_joint_speed_raises_all_channels(synths):
    for s in synths:
        x = _inputs(300)
        x["joint_speed"][:] = 1.0
        floor = 10 ** (np.array(s.params.noise_floor_dbfs) / 20)
        moving = _rms(_render(s, x)[20 * SPS:])
        assert np.all(moving > 2.0 * floor), moving / floor
        faster = x.copy()
        faster["joint_speed"] = 3.0 * x["joint_speed"]
        assert np.all(_rms(_render(s, faster)[20 * SPS:]) > 1.5 * moving)


def test_a_fingers_own_joints_couple_more_than_other_joints(synths):
    for s in synths:
        own, arm = _inputs(300), _inputs(300)
        own["joint_speed"][:, FINGER_JOINTS[0]] = 2.0
        arm["joint_speed"][:, ARM_JOINTS[:4]] = 2.0  # as many arm joints at the same speed
        r_own = _finger_rms(_render(s, own)[20 * SPS:])
        r_arm = _finger_rms(_render(s, arm)[20 * SPS:])
        assert r_own[0] > 2.0 * r_own[2]  # index joints: index microphones hear them more than ring's
        assert r_own[0] > 2.0 * r_arm[0]  # the arm couples more weakly than the finger's own joints


def test_gear_mesh_tone_follows_joint_speed(synths):
    s = synths[0]
    omega = 2.0
    x = _inputs(1000)
    x["joint_speed"][:, FINGER_JOINTS[2]] = omega  # ring finger's joints
    y = _render(s, x)[100 * SPS:, 4]
    freqs = np.fft.rfftfreq(len(y), 1 / 48_000)
    pw = np.abs(np.fft.rfft(y)) ** 2
    f0 = s.params.gear_hz_per_rad_s[3] * omega  # gear group 3 = ring
    at = np.abs(freqs - f0) < 3.0
    near = (np.abs(freqs - f0) > 50.0) & (np.abs(freqs - f0) < 150.0)
    assert pw[at].max() > 10 * np.median(pw[near])


# ── determinism, chunking ──────────────────────────────────────────────────────────────────────────


def test_same_seed_same_bytes_other_seed_other_bytes(params):
    x = _busy(600)
    a = VibroSynth(params[1], seed=5).render(**x)
    b = VibroSynth(params[1], seed=5).render(**x)
    c = VibroSynth(params[1], seed=6).render(**x)
    assert a.tobytes() == b.tobytes()
    assert a.tobytes() != c.tobytes()
    assert np.mean(a != c) > 0.9
    s = VibroSynth(params[1], seed=5)
    s.render(**_busy(100, seed=3))
    s.reset()
    assert s.render(**x).tobytes() == a.tobytes()


@pytest.mark.parametrize("seed", [0, 1])
def test_chunked_rendering_equals_one_shot(params, seed):
    steps = 1500
    x = _busy(steps, seed)
    x["slip_speed"][:, 2] = np.where(x["contact"][:, 2], 0.004, 0.0)  # stick-slip clicks across chunk edges
    whole = VibroSynth(params[seed], seed=seed).render(**x)
    rng = np.random.default_rng(seed)
    s = VibroSynth(params[seed], seed=seed)
    parts, i = [], 0
    while i < steps:
        n = int(rng.choice([1, 2, 7, 15, 15, 15, 64, 300]))
        parts.append(s.render(**{k: v[i:i + n] for k, v in x.items()}))
        i += n
    chunked = np.concatenate(parts)
    assert chunked.shape == whole.shape
    assert chunked.tobytes() == whole.tobytes()


# ── quantize ───────────────────────────────────────────────────────────────────────────────────────


def test_quantize_scales_clips_and_counts():
    x = np.array([[0.0, 0.5], [-0.5, -1.0], [0.999, 1.0], [2.0, -3.0]])
    q, clipped = quantize(x, bits=24)
    full = 2**23
    assert q.dtype == np.int32
    assert q.tolist() == [[0, full // 2], [-full // 2, -full], [round(0.999 * full), full - 1], [full - 1, -full]]
    assert clipped == pytest.approx(3 / 8)  # 1.0, 2.0 and -3.0 fall outside; -1.0 is exactly representable
    q16, clipped16 = quantize(np.array([0.25, -0.25, 1.5]), bits=16)
    assert q16.tolist() == [8192, -8192, 32767] and clipped16 == pytest.approx(1 / 3)
    _, none = quantize(np.full((10, 8), 0.1))
    assert none == 0.0


# ── parameters ─────────────────────────────────────────────────────────────────────────────────────


def _within(params: SynthParams) -> list[str]:
    bad = []
    for name, (lo, hi, shape, _) in RANGES.items():
        v = np.asarray(getattr(params, name), float)
        lo_a, hi_a = np.broadcast_to(np.asarray(lo, float), shape), np.broadcast_to(np.asarray(hi, float), shape)
        if v.shape != shape or np.any(v < lo_a - 1e-12) or np.any(v > hi_a + 1e-12):
            bad.append(name)
    return bad


def test_sampled_params_vary_and_stay_within_documented_ranges():
    samples = [SynthParams.sample(np.random.default_rng(seed)) for seed in range(20)]
    for p in samples:
        assert _within(p) == []
        assert all(isinstance(n, int) and 3 <= n <= 5 for n in p.n_modes)
        for f in range(FINGERS):
            used = np.asarray(p.mode_freq_hz[f][: p.n_modes[f]])
            assert np.all(np.diff(used) > 0)  # spread over the range, lowest first
            assert used[-1] / used[0] > 3
    assert _within(SynthParams()) == []
    a, b = samples[0], samples[1]
    differing = [f.name for f in dataclasses.fields(SynthParams) if getattr(a, f.name) != getattr(b, f.name)]
    assert len(differing) >= len(RANGES) - 1  # everything is randomized (n_modes may coincide)
    assert SynthParams.sample(np.random.default_rng(3)) == SynthParams.sample(np.random.default_rng(3))
    spread = np.std([p.slide_level_dbfs[0] for p in samples])
    assert spread > 1.5  # draws cover the range, not one corner of it


def test_params_json_round_trip_and_validation():
    p = SynthParams.sample(np.random.default_rng(7))
    text = json.dumps(p.to_json())
    assert SynthParams.from_json(json.loads(text)) == p
    assert set(p.to_json()) == set(RANGES)
    with pytest.raises(ValueError, match="mic_gain_db"):
        SynthParams(mic_gain_db=(0.0,) * 7)
    with pytest.raises(ValueError, match="unknown"):
        SynthParams.from_json({"nonsense": 1})


def test_different_params_sound_different():
    """Two sessions' fingers ring at different modes: the same impact gives uncorrelated transients."""
    x = _inputs(100)
    x["contact"][20:, 0] = True
    x["approach_speed"][20, 0] = 0.2
    a = VibroSynth(SynthParams.sample(np.random.default_rng(1)), seed=0).render(**x)[20 * SPS:40 * SPS, 0]
    b = VibroSynth(SynthParams.sample(np.random.default_rng(2)), seed=0).render(**x)[20 * SPS:40 * SPS, 0]
    assert abs(np.dot(a, b)) / np.sqrt(np.dot(a, a) * np.dot(b, b)) < 0.5
