"""vibeact.tactile against values worked by hand and a naive second implementation of the paper's formulas.

The paper ("Tactile Encoding"): legacy b = 1[c ∧ v > 5 mm/s], m = clip(v, 0, m_max), e = 3-step TTL pulse on a
rising edge that needs 2 off-steps before it can fire again; dense = EMA_0.4(v), EMA_0.05(v), EMA_0.2(c);
dense+smoother = dense over v after: hard cap 0.05 m/s → fill capped samples with the median of the last 5 valid
→ causal 5-step median → one-pole IIR α 0.15. The reference below is written from those sentences with plain
lists at the reference rate (66.7 Hz, where the constants are stated); its choices where the paper is silent
(first value seeds each filter, medians over what there is at the start) are the ones docs/testing.md names.

Every input is checked to *separate* the alternatives it is meant to catch: the reference with the wrong
constant / rule gives a different answer on it, so a test passing is informative.
"""

from __future__ import annotations

import math
import statistics

import numpy as np
import pytest

from vibeact import schema, tactile

HZ = schema.CONTROL_HZ


# ── the naive reference, one finger, lists ────────────────────────────────────────────────────────────


def ref_onset(c: list[bool], pulse: int = 3, refractory: int = 2) -> list[float]:
    """A rising edge fires if the run of off-steps right before it is >= refractory (before the episode:
    off for ever); e_t = 1 while a pulse fired at t - pulse + 1 .. t."""
    fired = []
    off = math.inf
    for t, ct in enumerate(c):
        rising = ct and (t == 0 or not c[t - 1])
        fired.append(rising and off >= refractory)
        off = 0 if ct else off + 1
    return [1.0 if any(fired[max(0, t - pulse + 1):t + 1]) else 0.0 for t in range(len(c))]


def ref_ema(x: list[float], alpha: float) -> list[float]:
    out = []
    for t, xt in enumerate(x):
        out.append(xt if t == 0 else alpha * xt + (1 - alpha) * out[-1])
    return out


def ref_smoother(v: list[float], cap: float = 0.05, fill_n: int = 5, median_n: int = 5,
                 alpha: float = 0.15, fill: str = "median") -> list[float]:
    valid, filled = [], []
    for x in v:
        if math.isfinite(x) and 0.0 <= x <= cap:
            valid.append(x)
            filled.append(x)
        elif not valid:
            filled.append(0.0)
        elif fill == "median":
            filled.append(statistics.median(valid[-fill_n:]))
        else:  # the wrong rule, to show the inputs separate: the last valid value
            filled.append(valid[-1])
    med = [statistics.median(filled[max(0, t - median_n + 1):t + 1]) for t in range(len(filled))]
    return ref_ema(med, alpha)


def ref_vector(variant: str, c: np.ndarray, v: np.ndarray, **kw) -> np.ndarray:
    """(steps, 12) from (steps, 4) contact flags and slip speeds, finger by finger."""
    out = np.zeros((len(v), 12))
    for f in range(4):
        cf, vf = [bool(x) for x in c[:, f]], [float(x) for x in v[:, f]]
        if variant == "legacy":
            out[:, 3 * f] = [1.0 if ci and vi > 0.005 else 0.0 for ci, vi in zip(cf, vf, strict=True)]
            out[:, 3 * f + 1] = [min(max(vi, 0.0), 0.05) for vi in vf]
            out[:, 3 * f + 2] = ref_onset(cf)
            continue
        if variant == "dense+smoother":
            vf = ref_smoother(vf, **kw)
        out[:, 3 * f] = ref_ema(vf, kw.get("fast", 0.4))
        out[:, 3 * f + 1] = ref_ema(vf, kw.get("slow", 0.05))
        out[:, 3 * f + 2] = ref_ema([float(x) for x in cf], kw.get("contact", 0.2))
    return out


def _episode(seed: int, steps: int = 240) -> tuple[np.ndarray, np.ndarray]:
    """Contact runs with 1..4-step gaps (the refractory matters), speeds spread across the threshold and the
    cap, outliers beyond it, an episode that starts in contact on one finger."""
    rng = np.random.default_rng(seed)
    c = np.zeros((steps, 4), dtype=bool)
    for f in range(4):
        t = 0 if f == 0 else int(rng.integers(1, 8))
        while t < steps:
            on = int(rng.integers(1, 15))
            c[t:t + on, f] = True
            t += on + int(rng.integers(1, 5))
    v = rng.uniform(0.0, 0.03, (steps, 4)) * rng.integers(0, 2, (steps, 4))
    v[rng.random((steps, 4)) < 0.05] = 0.3
    v[rng.random((steps, 4)) < 0.03] = 0.05  # exactly at the cap: still valid
    v[rng.random((steps, 4)) < 0.03] = 0.055  # just above it: invalid
    v[5, 2] = 0.004  # a slow slip out of contact on finger 2 at some point
    return c, v


# ── hand-worked values ────────────────────────────────────────────────────────────────────────────────


def test_dense_emas_worked_by_hand():
    c = np.zeros((4, 4), dtype=bool)
    c[1:, 0] = True
    v = np.zeros((4, 4))
    v[1:, 0] = 0.01
    v[2, 1] = 0.3  # far above m_max: the paper's EMA takes v as it is
    z = tactile.tactile_vector("dense", c, v, HZ)
    # fast α 0.4: 0, 0.4·0.01, 0.4·0.01 + 0.6·0.004, ...
    np.testing.assert_allclose(z[:, 0], [0.0, 0.004, 0.0064, 0.00784], rtol=1e-12)
    # slow α 0.05: 0, 0.0005, 0.0005 + 0.95·0.0005 ...
    np.testing.assert_allclose(z[:, 1], [0.0, 0.0005, 0.000975, 0.00142625], rtol=1e-12)
    # contact α 0.2: 0, 0.2, 0.36, 0.488
    np.testing.assert_allclose(z[:, 2], [0.0, 0.2, 0.36, 0.488], rtol=1e-12)
    # the outlier on finger 1: 0.4·0.3 = 0.12 (not 0.4·m_max = 0.02), then 0.6·0.12
    np.testing.assert_allclose(z[:, 3], [0.0, 0.0, 0.12, 0.072], rtol=1e-12)
    np.testing.assert_allclose(z[:, 4], [0.0, 0.0, 0.015, 0.01425], rtol=1e-12)


def test_fill_is_the_median_of_the_last_five_valid_worked_by_hand():
    # valid 1 2 10 3 4 20 [mm/s], then an invalid 0.3 m/s: fill = median(2, 10, 3, 4, 20) = 4 mm/s
    # (last valid: 20; median of all six valid: 3.5; of the last 3: 4 but of the last 4: 7)
    v = [0.001, 0.002, 0.010, 0.003, 0.004, 0.020, 0.3]
    x = np.zeros((len(v), 4))
    x[:, 0] = v
    out = tactile.smooth_slip(x, HZ)[:, 0]
    # the 5-step medians of the filled stream: 1, 1.5, 2, 2.5, 3, 4, 4 mm/s; IIR α 0.15 seeded at 1
    med = [0.001, 0.0015, 0.002, 0.0025, 0.003, 0.004, 0.004]
    y = [med[0]]
    for m in med[1:]:
        y.append(y[-1] + 0.15 * (m - y[-1]))
    np.testing.assert_allclose(out, y, rtol=1e-12)
    # a fill with the last valid value (20 mm/s) would give median(10, 3, 4, 20, 20) = 10 at the last step
    assert ref_smoother(v, fill="last")[-1] != pytest.approx(y[-1], rel=1e-3)


def test_cap_keeps_exactly_005_and_drops_above_it():
    v = np.zeros((8, 4))
    v[:, 0] = [0.01, 0.01, 0.01, 0.05, 0.05, 0.05, 0.05, 0.05]  # at the cap: valid, the median follows it
    v[:, 1] = [0.01, 0.01, 0.01, 0.051, 0.051, 0.051, 0.051, 0.051]  # above: filled with 0.01
    v[:, 2] = [0.01, 0.01, 0.01, -0.02, np.nan, np.inf, 0.01, 0.01]  # negative / non-finite: invalid too
    out = tactile.smooth_slip(v, HZ)
    assert out[-1, 0] > 0.02
    np.testing.assert_allclose(out[:, 1], 0.01, rtol=1e-12)
    np.testing.assert_allclose(out[:, 2], 0.01, rtol=1e-12)


def test_sliding_median_removes_two_step_spikes_not_three():
    v = np.full((12, 4), 0.01)
    v[4:6, 0] = 0.04  # 2 of 5: the median stays at 0.01
    v[4:7, 1] = 0.04  # 3 of 5: the median becomes 0.04 for a while
    out = tactile.smooth_slip(v, HZ)
    np.testing.assert_allclose(out[:, 0], 0.01, rtol=1e-12)
    assert out[6:9, 1].max() > 0.01 + 0.15 * 0.03 - 1e-12


def test_onset_pulse_and_refractory_worked_by_hand():
    c = np.zeros((16, 4), dtype=bool)
    c[0:2, 0] = True  # starts in contact: fires at 0 (before the episode: no contact)
    c[3:5, 0] = True  # after one off step: no new pulse
    c[7:8, 0] = True  # after two off steps: fires at 7
    c[10:16, 0] = True  # two off steps again: fires at 10, pulse 10-12 only although contact lasts
    e = tactile.onset_pulses(c, HZ)[:, 0]
    assert e.tolist() == [1, 1, 1, 0, 0, 0, 0, 1, 1, 1, 1, 1, 1, 0, 0, 0]
    assert e.tolist() == ref_onset(c[:, 0].tolist())


def test_rates_convert_durations_and_factors():
    # 45 ms pulse, 30 ms refractory, 75 ms windows at 100 Hz: ceil(4.5) = 5, ceil(3) = 3, ceil(7.5) = 8 steps
    p = tactile.DEFAULT_PARAMS
    assert [tactile.steps_for(s, 100.0) for s in (p.onset_pulse_s, p.onset_refractory_s, p.smoother_fill_s)] == \
        [5, 3, 8]
    c = np.zeros((20, 4), dtype=bool)
    c[0:3, 0] = True
    c[5:7, 0] = True  # 2 off steps = 20 ms < 30 ms: no pulse at 100 Hz (one would fire at 66.7 Hz)
    c[10:12, 0] = True  # 3 off steps: fires
    e100 = tactile.onset_pulses(c, 100.0)[:, 0]
    assert e100.tolist() == ref_onset(c[:, 0].tolist(), pulse=5, refractory=3)
    assert tactile.onset_pulses(c, HZ)[:, 0].tolist() == ref_onset(c[:, 0].tolist())
    assert e100.tolist() != tactile.onset_pulses(c, HZ)[:, 0].tolist()
    # same decay per second: (1 - α100)^100 = (1 - α)^66.7
    assert (1 - tactile.alpha_at(0.4, 100.0)) ** 100 == pytest.approx(0.6 ** HZ, rel=1e-9)


# ── against the naive reference on inputs that separate the alternatives ──────────────────────────────


@pytest.mark.parametrize("seed", [0, 1])
@pytest.mark.parametrize("variant", tactile.VARIANTS)
def test_every_variant_equals_the_reference(variant, seed):
    c, v = _episode(seed)
    ref = ref_vector(variant, c, v)
    np.testing.assert_allclose(tactile.tactile_vector(variant, c, v, HZ), ref, rtol=1e-9, atol=1e-15)
    stream = tactile.TactileStream(variant, HZ)
    np.testing.assert_allclose(np.stack([stream.step(a, b) for a, b in zip(c, v, strict=True)]), ref,
                               rtol=1e-9, atol=1e-15)


def test_the_episode_separates_the_alternatives():
    """A wrong constant or rule in the reference changes its output on the inputs used above."""
    c, v = _episode(0)
    dense, smooth = ref_vector("dense", c, v), ref_vector("dense+smoother", c, v)
    assert not np.allclose(dense, smooth)  # dense+smoother skipping the smoother is visible
    variants = [dict(fast=0.5), dict(slow=0.1), dict(contact=0.25)]
    for kw in variants:
        assert not np.allclose(ref_vector("dense", c, v, **kw), dense), kw
    for kw in [dict(alpha=0.2), dict(fill="last"), dict(fill_n=3), dict(median_n=3), dict(cap=0.06), dict(cap=0.04)]:
        assert not np.allclose(ref_vector("dense+smoother", c, v, **kw), smooth), kw
    clipped = v.clip(0, 0.05)
    assert not np.allclose(ref_vector("dense", c, clipped), dense)  # EMA of clip(v) instead of v
    legacy = ref_vector("legacy", c, v)
    no_contact_factor = legacy.copy()
    no_contact_factor[:, 0::3] = v > 0.005
    assert not np.array_equal(no_contact_factor, legacy)
    onset_no_refractory = np.array([ref_onset(c[:, f].tolist(), refractory=1) for f in range(4)]).T
    assert not np.array_equal(onset_no_refractory, legacy[:, 2::3])


def test_smoother_alone_equals_the_reference():
    _, v = _episode(2)
    ref = np.stack([ref_smoother(v[:, f].tolist()) for f in range(4)], axis=1)
    np.testing.assert_allclose(tactile.smooth_slip(v, HZ), ref, rtol=1e-12)
    sm = tactile.SlipSmoother(HZ)
    np.testing.assert_allclose(np.stack([sm.step(x) for x in v]), ref, rtol=1e-12)
    sm.reset()  # a reset forgets the history
    np.testing.assert_allclose(np.stack([sm.step(x) for x in v[100:]]),
                               np.stack([ref_smoother(v[100:, f].tolist()) for f in range(4)], axis=1), rtol=1e-12)


@pytest.mark.parametrize("variant", tactile.VARIANTS)
def test_stream_reset_forgets_everything(variant):
    """Episode 2 on a reset stream equals episode 2 on a fresh one (it starts in contact, after an episode
    that ended in contact and slipping: any carried state would show)."""
    c, v = _episode(3)
    c[-20:], v[-20:] = True, 0.02
    c2, v2 = _episode(4, steps=40)
    c2[0] = True
    stream = tactile.TactileStream(variant, HZ)
    for a, b in zip(c, v, strict=True):
        stream.step(a, b)
    stream.reset()
    again = np.stack([stream.step(a, b) for a, b in zip(c2, v2, strict=True)])
    np.testing.assert_allclose(again, ref_vector(variant, c2, v2), rtol=1e-9, atol=1e-15)
