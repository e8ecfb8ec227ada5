"""The tactile representation shared by labelling, simulation and deployment (pure numpy).

Inputs, per control step and per finger (schema.FINGERS order): whether the fingertip is in contact, the
maximum tangential (slip) speed over its contacts [m/s] and the summed normal force [N]. Raw contacts are
turned into these by :func:`aggregate_contacts` (the paper's rule: the tip is in contact, and a new contact
fires an onset, if any contact is there; the slip speed is the largest one).

Outputs, 12-D, finger-major (schema.TACTILE_NAMES)::

    legacy          [b, m, e]: b = slip presence (in contact and speed > 5 mm/s), m = clip(speed, 0, m_max)
                    [m/s], e = onset pulse: 1 for 3 control steps after contact begins; it can fire again
                    only after 2 consecutive steps without contact
    dense           [EMA_0.4(v), EMA_0.05(v), EMA_0.2(contact)] in the b, m, e slots, v the slip speed as
                    it is (the paper's formulas: no clip)
    dense+smoother  dense, with the speed first passed through the 4-stage causal smoother: hard cap
                    0.05 m/s (larger values are invalid) → fill invalid steps with the median of the last
                    5 valid values → causal 5-step median → one-pole IIR α 0.15

Where the paper is silent (docs/testing.md lists these choices): every EMA and the IIR start at their first
input (no start-up transient); before the first step the finger was out of contact for ever, so an episode
that starts in contact fires an onset at its first step; medians over fewer values than the window (the
first steps) take what there is, the mean of the middle two for an even count; a fill before any valid value
is 0; negative and non-finite speeds are invalid like capped ones.

Every form exists twice, as a batch function over an episode and as :class:`TactileStream` stepped once
per control step; the two give identical numbers (they share the per-step arithmetic).

Rates. The paper's constants are stated at the control rate 1000/15 Hz. They are held here as durations
(pulse 3 steps = 45 ms, refractory 2 steps = 30 ms, median windows 5 steps = 75 ms) and EMA factors at that
reference rate. At another rate ``f`` a duration becomes ``ceil(T·f)`` steps (the fewest steps that cover
it: 3 and 2 at 66.7 Hz, 5 and 3 at 100 Hz), and an EMA factor α becomes ``1 − (1 − α)^(f_ref / f)``, which
keeps the same decay per second. So a 100 Hz dataset and a 66.7 Hz environment describe the same signal.

Imports nothing of vibeact's but the schema.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from vibeact import schema

#: The stream forms (how the 12-D vector is computed from contact and slip speed).
VARIANTS = ("legacy", "dense", "dense+smoother")


@dataclass(frozen=True)
class TactileVariant:
    """A policy observation variant of the tactile vector: how it is computed and what of it is observed."""

    name: str
    form: str  # the stream form of VARIANTS that computes its 12-D vector
    observed: tuple[bool, bool, bool]  # which of the (b, m, e) slots of each finger the policy sees
    #: whether the tactile estimator's outputs can produce it (the estimator has no contact output, so it
    #: feeds only the legacy [b, m, e] forms; the dense variants observe an EMA of the contact flag)
    estimable: bool

    @property
    def width(self) -> int:
        """Number of observed tactile components (the policy's tactile input size)."""
        return schema.NUM_FINGERS * sum(self.observed)

    @property
    def mask(self) -> np.ndarray:
        """Boolean (12,) mask of the observed components."""
        return np.tile(np.asarray(self.observed), schema.NUM_FINGERS)


#: The one registry of observation variants (name -> variant); every other table of them is a view of this.
TACTILE_VARIANT_REGISTRY: dict[str, TactileVariant] = {v.name: v for v in (
    TactileVariant("none", "legacy", (False, False, False), estimable=True),
    TactileVariant("onset", "legacy", (False, False, True), estimable=True),
    TactileVariant("onset+slip", "legacy", (True, False, True), estimable=True),
    TactileVariant("full", "legacy", (True, True, True), estimable=True),
    TactileVariant("dense", "dense", (True, True, True), estimable=False),
    TactileVariant("dense+smoother", "dense+smoother", (True, True, True), estimable=False),
)}
#: Policy observation variants → which of (b, m, e) are observed ("none" observes no tactile channel).
OBSERVATION_VARIANTS = {name: v.observed for name, v in TACTILE_VARIANT_REGISTRY.items()}


def tactile_variant(name: str) -> TactileVariant:
    """The registry entry of an observation variant; a clear error naming the known ones otherwise."""
    try:
        return TACTILE_VARIANT_REGISTRY[name]
    except KeyError:
        raise ValueError(f"tactile variant {name!r}: expected one of {tuple(TACTILE_VARIANT_REGISTRY)}") from None


def estimable_variants() -> tuple[str, ...]:
    """The variants the tactile estimator can feed."""
    return tuple(n for n, v in TACTILE_VARIANT_REGISTRY.items() if v.estimable)


@dataclass(frozen=True)
class TactileParams:
    """Constants of the representation (SI units; durations in seconds, EMA factors at ``reference_hz``)."""

    slip_threshold: float = 0.005  # m/s: slip presence b
    m_max: float = 0.05  # m/s: slip magnitude clip
    onset_pulse_s: float = 3 * schema.CONTROL_DT
    onset_refractory_s: float = 2 * schema.CONTROL_DT
    ema_slip_fast: float = 0.4
    ema_slip_slow: float = 0.05
    ema_contact: float = 0.2
    smoother_cap: float = 0.05  # m/s
    smoother_fill_s: float = 5 * schema.CONTROL_DT  # how many recent valid values the fill takes the median of
    smoother_median_s: float = 5 * schema.CONTROL_DT
    smoother_alpha: float = 0.15
    reference_hz: float = schema.CONTROL_HZ


DEFAULT_PARAMS = TactileParams()


def steps_for(seconds: float, rate_hz: float) -> int:
    """The fewest whole steps at ``rate_hz`` that cover ``seconds`` (at least 1)."""
    return max(1, math.ceil(seconds * rate_hz - 1e-9))


def alpha_at(alpha: float, rate_hz: float, reference_hz: float = schema.CONTROL_HZ) -> float:
    """EMA factor at ``rate_hz`` with the same decay per second as ``alpha`` at ``reference_hz``."""
    return 1.0 - (1.0 - alpha) ** (reference_hz / rate_hz)


# ── aggregation of raw contacts ────────────────────────────────────────────────────────────────────


def aggregate_contacts(
    finger: np.ndarray, normal_force: np.ndarray, tangential_speed: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-finger ``(in_contact, normal_force, slip_speed)`` from K raw contacts of one step.

    ``finger`` (K,) is each contact's finger index (schema.FINGERS order). A tip is in contact if any contact
    is on it; its force is the sum and its slip speed the maximum over its contacts.
    """
    finger = np.asarray(finger, dtype=np.int64)
    contact = np.zeros(schema.NUM_FINGERS, dtype=bool)
    force = np.zeros(schema.NUM_FINGERS)
    speed = np.zeros(schema.NUM_FINGERS)
    if finger.size:
        contact[finger] = True
        np.add.at(force, finger, np.asarray(normal_force, dtype=np.float64))
        np.maximum.at(speed, finger, np.asarray(tangential_speed, dtype=np.float64))
    return contact, force, speed


# ── per-step state machines shared by both forms ───────────────────────────────────────────────────


class _Onset:
    """3-step onset pulse with a 2-off-step refractory, for one finger."""

    __slots__ = ("pulse", "refractory", "left", "off_run", "armed", "prev")

    def __init__(self, pulse: int, refractory: int) -> None:
        self.pulse, self.refractory = pulse, refractory
        self.left, self.off_run, self.armed, self.prev = 0, refractory, True, False

    def step(self, contact: bool) -> float:
        if contact:
            if not self.prev and self.armed:
                self.left, self.armed = self.pulse, False
            self.off_run = 0
        else:
            self.off_run += 1
            if self.off_run >= self.refractory:
                self.armed = True
        self.prev = contact
        if self.left > 0:
            self.left -= 1
            return 1.0
        return 0.0


def _median(values) -> float:
    s = sorted(values)
    n = len(s)
    return s[n // 2] if n % 2 else (s[n // 2 - 1] + s[n // 2]) / 2.0


class _Smoother:
    """The 4-stage causal slip-speed smoother, for one finger."""

    __slots__ = ("cap", "valid", "window", "alpha", "y")

    def __init__(self, cap: float, fill_n: int, median_n: int, alpha: float) -> None:
        self.cap, self.alpha = cap, alpha
        self.valid: deque[float] = deque(maxlen=fill_n)
        self.window: deque[float] = deque(maxlen=median_n)
        self.y: float | None = None

    def step(self, v: float) -> float:
        if math.isfinite(v) and 0.0 <= v <= self.cap:
            self.valid.append(v)
            x = v
        else:
            x = _median(self.valid) if self.valid else 0.0
        self.window.append(x)
        m = _median(self.window)
        self.y = m if self.y is None else self.y + self.alpha * (m - self.y)
        return self.y


class _Ema:
    __slots__ = ("alpha", "y")

    def __init__(self, alpha: float) -> None:
        self.alpha, self.y = alpha, None

    def step(self, x: float) -> float:
        self.y = x if self.y is None else self.y + self.alpha * (x - self.y)
        return self.y


# ── streaming form ─────────────────────────────────────────────────────────────────────────────────


class TactileStream:
    """The tactile vector one control step at a time (deployment and simulation).

    Parameters
    ----------
    variant
        One of VARIANTS.
    rate_hz
        Step rate (schema.CONTROL_HZ in the simulator, the dataset fps when labelling).
    """

    def __init__(self, variant: str = "legacy", rate_hz: float = schema.CONTROL_HZ,
                 params: TactileParams = DEFAULT_PARAMS) -> None:
        if variant not in VARIANTS:
            raise ValueError(f"tactile variant {variant!r}: expected one of {VARIANTS}")
        self.variant, self.rate_hz, self.params = variant, rate_hz, params
        self.reset()

    def reset(self) -> None:
        """Forget all history (start of an episode)."""
        p, f = self.params, self.rate_hz
        n = schema.NUM_FINGERS
        self._onset = [_Onset(steps_for(p.onset_pulse_s, f), steps_for(p.onset_refractory_s, f)) for _ in range(n)]
        a = lambda alpha: alpha_at(alpha, f, p.reference_hz)  # noqa: E731
        self._fast = [_Ema(a(p.ema_slip_fast)) for _ in range(n)]
        self._slow = [_Ema(a(p.ema_slip_slow)) for _ in range(n)]
        self._contact = [_Ema(a(p.ema_contact)) for _ in range(n)]
        self._smooth = [
            _Smoother(p.smoother_cap, steps_for(p.smoother_fill_s, f), steps_for(p.smoother_median_s, f),
                      a(p.smoother_alpha))
            for _ in range(n)
        ]

    def step(self, contact, slip_speed, normal_force=None) -> np.ndarray:
        """One step: per-finger contact flags (4,) and slip speeds (4,) [m/s] → the 12-D vector."""
        del normal_force  # part of the interface; no variant uses it yet
        p = self.params
        out = np.empty(schema.TACTILE_DIM)
        for i in range(schema.NUM_FINGERS):
            c = bool(contact[i])
            v = float(slip_speed[i])
            if self.variant == "legacy":
                out[3 * i] = 1.0 if c and v > p.slip_threshold else 0.0
                out[3 * i + 1] = min(max(v, 0.0), p.m_max)
                out[3 * i + 2] = self._onset[i].step(c)
            else:
                if self.variant == "dense+smoother":
                    v = self._smooth[i].step(v)
                out[3 * i] = self._fast[i].step(v)
                out[3 * i + 1] = self._slow[i].step(v)
                out[3 * i + 2] = self._contact[i].step(1.0 if c else 0.0)
        return out


# ── batch form ─────────────────────────────────────────────────────────────────────────────────────


def _as_steps(x, name: str) -> np.ndarray:
    x = np.asarray(x)
    if x.ndim != 2 or x.shape[1] != schema.NUM_FINGERS:
        raise ValueError(f"{name}: expected shape (steps, {schema.NUM_FINGERS}), got {x.shape}")
    return x


def onset_pulses(contact, rate_hz: float, params: TactileParams = DEFAULT_PARAMS) -> np.ndarray:
    """Onset pulse e (steps, 4) of an episode's contact flags (steps, 4)."""
    contact = _as_steps(contact, "contact").astype(bool)
    pulse, refractory = steps_for(params.onset_pulse_s, rate_hz), steps_for(params.onset_refractory_s, rate_hz)
    out = np.zeros(contact.shape)
    for i in range(schema.NUM_FINGERS):
        gen = _Onset(pulse, refractory)
        out[:, i] = [gen.step(c) for c in contact[:, i].tolist()]
    return out


def legacy_vector(contact, slip_speed, rate_hz: float, params: TactileParams = DEFAULT_PARAMS) -> np.ndarray:
    """The paper's ``[b, m, e] × 4`` for a whole episode: (steps, 12)."""
    speed = _as_steps(slip_speed, "slip_speed").astype(np.float64)
    contact = _as_steps(contact, "contact").astype(bool)
    e = onset_pulses(contact, rate_hz, params)
    if e.shape != speed.shape:
        raise ValueError(f"contact {e.shape} and slip_speed {speed.shape} differ in shape")
    out = np.empty((len(speed), schema.TACTILE_DIM))
    out[:, 0::3] = (contact & (speed > params.slip_threshold)).astype(np.float64)
    out[:, 1::3] = np.minimum(np.maximum(speed, 0.0), params.m_max)
    out[:, 2::3] = e
    return out


def tactile_vector(variant: str, contact, slip_speed, rate_hz: float,
                   params: TactileParams = DEFAULT_PARAMS) -> np.ndarray:
    """Any variant for a whole episode: (steps, 12), equal to stepping :class:`TactileStream`."""
    if variant == "legacy":
        return legacy_vector(contact, slip_speed, rate_hz, params)
    contact = _as_steps(contact, "contact")
    speed = _as_steps(slip_speed, "slip_speed")
    stream = TactileStream(variant, rate_hz, params)
    out = np.empty((len(speed), schema.TACTILE_DIM))
    for t in range(len(speed)):
        out[t] = stream.step(contact[t], speed[t])
    return out


def smooth_slip(slip_speed, rate_hz: float, params: TactileParams = DEFAULT_PARAMS) -> np.ndarray:
    """The 4-stage causal smoother alone over an episode's slip speeds (steps, 4)."""
    speed = _as_steps(slip_speed, "slip_speed").astype(np.float64)
    a = alpha_at(params.smoother_alpha, rate_hz, params.reference_hz)
    fill_n, median_n = steps_for(params.smoother_fill_s, rate_hz), steps_for(params.smoother_median_s, rate_hz)
    out = np.empty_like(speed)
    for i in range(schema.NUM_FINGERS):
        sm = _Smoother(params.smoother_cap, fill_n, median_n, a)
        out[:, i] = [sm.step(v) for v in speed[:, i].tolist()]
    return out


class SlipSmoother:
    """The 4-stage causal smoother on its own, one step at a time for all four fingers (deployment:
    smoothing an estimator's slip-speed output). Equals :func:`smooth_slip` over the same sequence."""

    def __init__(self, rate_hz: float = schema.CONTROL_HZ, params: TactileParams = DEFAULT_PARAMS) -> None:
        self.rate_hz, self.params = rate_hz, params
        self.reset()

    def reset(self) -> None:
        p, f = self.params, self.rate_hz
        args = (p.smoother_cap, steps_for(p.smoother_fill_s, f), steps_for(p.smoother_median_s, f),
                alpha_at(p.smoother_alpha, f, p.reference_hz))
        self._fingers = [_Smoother(*args) for _ in range(schema.NUM_FINGERS)]

    def step(self, slip_speed) -> np.ndarray:
        """Per-finger slip speeds (4,) [m/s] → smoothed (4,)."""
        return np.array([sm.step(float(v)) for sm, v in zip(self._fingers, slip_speed, strict=True)])


def observation_mask(variant: str) -> np.ndarray:
    """Boolean (12,) mask of the tactile components a policy observation variant keeps."""
    if variant not in TACTILE_VARIANT_REGISTRY:
        raise ValueError(f"observation variant {variant!r}: expected one of {tuple(OBSERVATION_VARIANTS)}")
    return TACTILE_VARIANT_REGISTRY[variant].mask
