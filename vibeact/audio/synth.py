"""Vibro-acoustic synthesizer of the synthetic rig: eight fingertip piezo channels from the world's truth.

:class:`VibroSynth` is driven by the world simulation with the true per-finger contact state every physics step
(1 kHz) and returns 48 samples per step of 8 channels at 48 kHz (``schema.MICROPHONES`` order, full scale 1):
contact onsets, sliding noise, stick-slip clicks and texture tones, servo noise and gear tones, cross-talk and
the microphone chain. Every level is a field of :class:`SynthParams` with a documented range (:data:`RANGES`).
The same params, seed and inputs give the same bytes however the steps are split into calls. The physical
model, how it is computed, its levels and its known simplifications are in ``docs/audio_synth.md``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, Final

import numpy as np
from scipy import signal

from vibeact import schema

PHYSICS_HZ: Final = schema.SIM_PHYSICS_HZ
SAMPLES_PER_STEP: Final = schema.AUDIO_SAMPLE_RATE // PHYSICS_HZ

_F = schema.NUM_FINGERS  # 4
_C = schema.NUM_MICROPHONES  # 8
_J = schema.NUM_JOINTS  # 23
_NA = schema.NUM_ARM_JOINTS  # 7
#: Finger of each microphone channel.
MIC_FINGER: Final = np.repeat(np.arange(_F), schema.MICS_PER_FINGER)
#: Joint groups of the gear-mesh tones: the arm, then each finger's four hand joints.
GEAR_GROUPS: Final = ("arm", *schema.FINGERS)
_G = len(GEAR_GROUPS)
MAX_MODES: Final = 5
SLIDE_BANDS: Final = 4
TEXTURE_HARMONICS: Final = 6
GEAR_HARMONICS: Final = 3

#: Reference conditions of the level parameters.
SLIDE_REF_SPEED: Final = 0.02  # m/s
FORCE_REF: Final = 1.0  # N
APPROACH_REF_SPEED: Final = 0.1  # m/s
JOINT_REF_SPEED: Final = 1.0  # rad/s

#: Below these a quantity counts as zero (silent; also keeps float32 work clear of subnormal numbers).
SLIP_MIN: Final = 1e-6  # m/s
FORCE_MIN: Final = 1e-4  # N
JOINT_SPEED_MIN: Final = 1e-4  # rad/s

#: Uniform random numbers drawn per physics step, whatever happens in the step (chunk invariance).
PER_STEP_UNIFORMS: Final = _C + 5 * _F

_NOISE_TABLE_FRAMES = 2048
_TONE_BITS = 12
_TONE_LEN = 1 << _TONE_BITS
_GRID_DF = 20.0  # Hz, resolution of the oscillators' per-step gain lookup
_BAND_STEPS = 16  # friction band position resolution (steps per band)
_TONE_MAX_HZ = 20_000.0  # highest harmonic an oscillator may produce
_MAX_FREQ_FRACTION = 0.45  # filter corners and modes stay below this fraction of the sample rate
_MAX_RESPONSE_S = 0.2
_CLICK_STEPS = 2  # click response length in steps


# ── parameters ────────────────────────────────────────────────────────────────────────────────────


def _crosstalk_bounds() -> tuple[np.ndarray, np.ndarray]:
    """Per-element range of ``crosstalk_db`` (8 mics x 4 source fingers): by finger distance."""
    lo = np.zeros((_C, _F))
    hi = np.zeros((_C, _F))
    band = {1: (-18.0, -12.0), 2: (-26.0, -20.0)}  # by finger distance (index-middle-ring)
    for c in range(_C):
        rx = MIC_FINGER[c]
        for f in range(_F):
            if f == rx:
                continue
            if 3 in (f, rx):  # thumb: across the palm
                lo[c, f], hi[c, f] = -28.0, -20.0
            else:
                lo[c, f], hi[c, f] = band[abs(f - rx)]
    return lo, hi


def _servo_coupling_bounds() -> tuple[np.ndarray, np.ndarray]:
    """Per-element range of ``servo_coupling_db`` (8 mics x 23 joints)."""
    lo = np.empty((_C, _J))
    hi = np.empty((_C, _J))
    lo[:, :_NA], hi[:, :_NA] = -6.0, 0.0  # arm joints (their level is servo_arm_relative_db below the hand's)
    for c in range(_C):
        for j in range(_NA, _J):
            own = (j - _NA) // 4 == MIC_FINGER[c]
            lo[c, j], hi[c, j] = (-3.0, 3.0) if own else (-20.0, -10.0)
    return lo, hi


_XT_LO, _XT_HI = _crosstalk_bounds()
_SC_LO, _SC_HI = _servo_coupling_bounds()

#: name -> (low, high, shape, log-uniform). Bounds are scalars or arrays of the field's shape. These are the
#: ranges :meth:`SynthParams.sample` draws from; the defaults of :class:`SynthParams` lie inside them too.
RANGES: Final[dict[str, tuple[Any, Any, tuple[int, ...], bool]]] = {
    # microphone chain
    "mic_gain_db": (-3.0, 3.0, (_C,), False),
    "noise_floor_dbfs": (-73.0, -67.0, (_C,), False),
    "eq_highpass_hz": (60.0, 250.0, (_C,), True),
    "eq_peak_hz": (1500.0, 8000.0, (_C,), True),
    "eq_peak_db": (-4.0, 6.0, (_C,), False),
    "eq_peak_q": (0.7, 1.5, (_C,), False),
    "eq_lowpass_hz": (12_000.0, 20_000.0, (_C,), False),
    # finger modes
    "n_modes": (3, 5, (_F,), False),
    "mode_freq_hz": (500.0, 12_000.0, (_F, MAX_MODES), True),
    "mode_decay_s": (0.002, 0.030, (_F, MAX_MODES), True),
    "mode_gain": (0.2, 1.0, (_C, MAX_MODES), False),
    "mode_phase_rad": (0.0, 2 * math.pi, (_C, MAX_MODES), False),
    # onsets
    "onset_peak_dbfs": (-20.0, -14.0, (_F,), False),
    "onset_speed_exponent": (0.8, 1.2, (), False),
    "onset_max_peak": (0.3, 0.5, (), False),
    "onset_hard_speed": (0.1, 0.4, (), False),
    "impact_soft_duration_s": (3e-4, 1e-3, (), True),
    "impact_hard_duration_s": (3e-5, 1e-4, (), True),
    # sliding
    "slide_level_dbfs": (-30.0, -20.0, (_F,), False),
    "slide_speed_exponent": (0.6, 1.0, (), False),
    "slide_force_exponent": (0.4, 0.8, (), False),
    "slide_max_rms": (0.08, 0.15, (), False),
    "slide_band_hz": ((600.0, 1500.0, 3500.0, 7000.0), (1200.0, 3000.0, 6500.0, 12_000.0), (SLIDE_BANDS,), True),
    "slide_band_octaves": (0.6, 1.0, (), False),
    "slide_band_speed_lo": (5e-4, 2e-3, (), True),
    "slide_band_speed_hi": (0.1, 0.3, (), True),
    "texture_level_db": (-12.0, -3.0, (_F,), False),
    "texture_harmonic_decay": (0.3, 0.7, (_F,), False),
    "texture_harmonic_phase_rad": (0.0, 2 * math.pi, (_F, TEXTURE_HARMONICS), False),
    "stickslip_rate_hz": (60.0, 200.0, (), False),
    "stickslip_speed": (0.002, 0.005, (), True),
    "stickslip_width_decades": (0.3, 0.5, (), False),
    "stickslip_peak_db": (10.0, 18.0, (_F,), False),
    "stickslip_jitter_db": (3.0, 8.0, (), False),
    "stickslip_share": (0.6, 0.85, (), False),
    # cross-talk
    "crosstalk_db": (_XT_LO, _XT_HI, (_C, _F), False),
    "crosstalk_lowpass_hz": (2000.0, 6000.0, (), True),
    "crosstalk_delay_s": (1e-4, 5e-4, (), False),
    # servos and gears
    "servo_level_hand_dbfs": (-50.0, -40.0, (), False),
    "servo_arm_relative_db": (-16.0, -10.0, (), False),
    "servo_speed_exponent": (0.7, 1.2, (), False),
    "servo_coupling_db": (_SC_LO, _SC_HI, (_C, _J), False),
    "servo_center_hand_hz": (600.0, 2000.0, (), True),
    "servo_center_arm_hz": (300.0, 1200.0, (), True),
    "servo_octaves": (1.0, 1.6, (), False),
    "gear_level_dbfs": ((-70.0, -56.0, -56.0, -56.0, -56.0), (-62.0, -44.0, -44.0, -44.0, -44.0), (_G,), False),
    "gear_hz_per_rad_s": ((40.0, 150.0, 150.0, 150.0, 150.0), (250.0, 600.0, 600.0, 600.0, 600.0), (_G,), True),
    "gear_speed_exponent": (0.7, 1.2, (), False),
    "gear_harmonic_decay": (0.3, 0.6, (_G,), False),
}


def _nominal(name: str) -> Any:
    lo, hi, shape, log = RANGES[name]
    lo, hi = np.broadcast_to(np.asarray(lo, float), shape), np.broadcast_to(np.asarray(hi, float), shape)
    if name == "n_modes":
        return (4,) * _F
    if name == "mode_freq_hz":  # spread over the range, different per finger
        grid = np.exp(np.linspace(np.log(700.0), np.log(9000.0), MAX_MODES))
        return _tuple(grid[None, :] * (1.0 + 0.07 * np.arange(_F))[:, None])
    if name == "mode_decay_s":
        return _tuple(np.broadcast_to(np.exp(np.linspace(np.log(0.025), np.log(0.003), MAX_MODES)), shape))
    mid = np.sqrt(lo * hi) if log else 0.5 * (lo + hi)
    return _tuple(mid)


def _tuple(a: Any) -> Any:
    a = np.asarray(a)
    if a.ndim == 0:
        return a.item()
    return tuple(_tuple(x) for x in a)


def _default(name: str):
    return field(default_factory=lambda: _nominal(name))


@dataclass(frozen=True)
class SynthParams:
    """Every number of the synthesizer. Levels in dB re full scale (dBFS), frequencies in Hz, times in s.

    Ranges are in :data:`RANGES` (``sample`` draws from them, uniform or log-uniform); the defaults are
    mid-range values (the nominal rig). Per-microphone fields have 8 entries in ``schema.MICROPHONES`` order,
    per-finger fields 4 in ``schema.FINGERS`` order, per-joint fields 23 in ``schema.JOINTS`` order,
    per-gear-group fields 5 in :data:`GEAR_GROUPS` order.

    Microphone chain (per microphone)
        ``mic_gain_db`` [-3, 3]: gain of the piezo + preamp. ``noise_floor_dbfs`` [-73, -67]: RMS of the
        white noise floor (added after gain and EQ). Mounting transfer function: second-order Butterworth
        high-pass at ``eq_highpass_hz`` [60, 250], peaking EQ at the mounting resonance ``eq_peak_hz``
        [1500, 8000] with gain ``eq_peak_db`` [-4, 6] and quality ``eq_peak_q`` [0.7, 1.5], first-order
        low-pass at ``eq_lowpass_hz`` [12000, 20000].
    Finger modes
        ``n_modes`` [3, 5] per finger; ``mode_freq_hz`` [500, 12000] and ``mode_decay_s`` [0.002, 0.03]
        (amplitude e-folding time) per finger and mode, of which the first ``n_modes`` are used;
        ``mode_gain`` [0.2, 1] and ``mode_phase_rad`` [0, 2 pi] per microphone and mode (its own finger's).
    Onsets
        ``onset_peak_dbfs`` [-20, -14] per finger: peak on the finger's microphones at 0.1 m/s approach
        (before microphone gain); peak grows as ``speed ** onset_speed_exponent`` [0.8, 1.2] and saturates
        softly (``tanh``) at ``onset_max_peak`` [0.3, 0.5]. Impact duration (attack, and the low-pass of the
        impact's spectrum on the modes) goes from ``impact_soft_duration_s`` [0.3, 1] ms at zero speed to
        ``impact_hard_duration_s`` [0.03, 0.1] ms at ``onset_hard_speed`` [0.1, 0.4] m/s and above.
    Sliding
        ``slide_level_dbfs`` [-30, -20] per finger: friction noise RMS at 20 mm/s and 1 N; grows as
        ``speed ** slide_speed_exponent`` [0.6, 1] and ``force ** slide_force_exponent`` [0.4, 0.8], softly
        saturating at ``slide_max_rms`` [0.08, 0.15]. Four log-Gaussian bands centred at ``slide_band_hz``
        ([600, 1200], [1500, 3000], [3500, 6500], [7000, 12000]) of width ``slide_band_octaves`` [0.6, 1]
        (standard deviation in octaves); the speed picks the band by log-linear interpolation from band 0
        at ``slide_band_speed_lo`` [0.5, 2] mm/s to band 3 at ``slide_band_speed_hi`` [0.1, 0.3] m/s.
        Texture tone RMS ``texture_level_db`` [-12, -3] relative to the friction noise, harmonic ``h``
        amplitude ``texture_harmonic_decay ** (h-1)`` ([0.3, 0.7]) with phases ``texture_harmonic_phase_rad``.
        Stick-slip: clicks at a rate of ``stickslip_rate_hz`` [60, 200] at ``stickslip_speed`` [2, 5] mm/s,
        falling as a Gaussian in log10 speed of width ``stickslip_width_decades`` [0.3, 0.5]; click peak
        ``stickslip_peak_db`` [10, 18] per finger above the steady friction RMS at that speed and force, each
        click spread uniformly by +- ``stickslip_jitter_db`` [3, 8] / 2. Around the stick-slip speed the
        motion is intermittent, so the steady friction noise drops by the factor
        ``1 - stickslip_share * g`` (``stickslip_share`` [0.6, 0.85], ``g`` the same Gaussian, 1 at the centre).
    Cross-talk
        ``crosstalk_db`` (8 mics x 4 source fingers; own finger 0 = unused): neighbouring fingers
        [-18, -12], two apart [-26, -20], thumb and the others [-28, -20]; low-passed by a first-order filter
        at ``crosstalk_lowpass_hz`` [2000, 6000] and delayed by ``crosstalk_delay_s`` [0.1, 0.5] ms.
    Servos and gears
        Servo noise RMS of one hand joint at 1 rad/s and coupling 0 dB: ``servo_level_hand_dbfs`` [-50, -40],
        an arm joint's ``servo_arm_relative_db`` [-16, -10] lower; grows as ``speed ** servo_speed_exponent``
        [0.7, 1.2]; ``servo_coupling_db`` (8 mics x 23 joints): a finger's own joints [-3, 3], other fingers'
        joints [-20, -10], arm joints [-6, 0]. Spectra: log-Gaussian at ``servo_center_hand_hz`` [600, 2000] /
        ``servo_center_arm_hz`` [300, 1200], width ``servo_octaves`` [1, 1.6]. Gear-mesh tone per group: RMS
        ``gear_level_dbfs`` (arm [-70, -62], fingers [-56, -44]) at 1 rad/s of the group's fastest joint
        (coupled into each microphone like the group's servo noise), growing as ``speed **
        gear_speed_exponent`` [0.7, 1.2], at ``gear_hz_per_rad_s`` (arm [40, 250], fingers [150, 600]) with 3
        harmonics decaying by ``gear_harmonic_decay`` [0.3, 0.6].
    """

    mic_gain_db: tuple = _default("mic_gain_db")
    noise_floor_dbfs: tuple = _default("noise_floor_dbfs")
    eq_highpass_hz: tuple = _default("eq_highpass_hz")
    eq_peak_hz: tuple = _default("eq_peak_hz")
    eq_peak_db: tuple = _default("eq_peak_db")
    eq_peak_q: tuple = _default("eq_peak_q")
    eq_lowpass_hz: tuple = _default("eq_lowpass_hz")
    n_modes: tuple = _default("n_modes")
    mode_freq_hz: tuple = _default("mode_freq_hz")
    mode_decay_s: tuple = _default("mode_decay_s")
    mode_gain: tuple = _default("mode_gain")
    mode_phase_rad: tuple = _default("mode_phase_rad")
    onset_peak_dbfs: tuple = _default("onset_peak_dbfs")
    onset_speed_exponent: float = _default("onset_speed_exponent")
    onset_max_peak: float = _default("onset_max_peak")
    onset_hard_speed: float = _default("onset_hard_speed")
    impact_soft_duration_s: float = _default("impact_soft_duration_s")
    impact_hard_duration_s: float = _default("impact_hard_duration_s")
    slide_level_dbfs: tuple = _default("slide_level_dbfs")
    slide_speed_exponent: float = _default("slide_speed_exponent")
    slide_force_exponent: float = _default("slide_force_exponent")
    slide_max_rms: float = _default("slide_max_rms")
    slide_band_hz: tuple = _default("slide_band_hz")
    slide_band_octaves: float = _default("slide_band_octaves")
    slide_band_speed_lo: float = _default("slide_band_speed_lo")
    slide_band_speed_hi: float = _default("slide_band_speed_hi")
    texture_level_db: tuple = _default("texture_level_db")
    texture_harmonic_decay: tuple = _default("texture_harmonic_decay")
    texture_harmonic_phase_rad: tuple = _default("texture_harmonic_phase_rad")
    stickslip_rate_hz: float = _default("stickslip_rate_hz")
    stickslip_speed: float = _default("stickslip_speed")
    stickslip_width_decades: float = _default("stickslip_width_decades")
    stickslip_peak_db: tuple = _default("stickslip_peak_db")
    stickslip_jitter_db: float = _default("stickslip_jitter_db")
    stickslip_share: float = _default("stickslip_share")
    crosstalk_db: tuple = _default("crosstalk_db")
    crosstalk_lowpass_hz: float = _default("crosstalk_lowpass_hz")
    crosstalk_delay_s: float = _default("crosstalk_delay_s")
    servo_level_hand_dbfs: float = _default("servo_level_hand_dbfs")
    servo_arm_relative_db: float = _default("servo_arm_relative_db")
    servo_speed_exponent: float = _default("servo_speed_exponent")
    servo_coupling_db: tuple = _default("servo_coupling_db")
    servo_center_hand_hz: float = _default("servo_center_hand_hz")
    servo_center_arm_hz: float = _default("servo_center_arm_hz")
    servo_octaves: float = _default("servo_octaves")
    gear_level_dbfs: tuple = _default("gear_level_dbfs")
    gear_hz_per_rad_s: tuple = _default("gear_hz_per_rad_s")
    gear_speed_exponent: float = _default("gear_speed_exponent")
    gear_harmonic_decay: tuple = _default("gear_harmonic_decay")

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            shape = RANGES[f.name][2]
            if np.shape(value) != shape:
                raise ValueError(f"SynthParams.{f.name}: expected shape {shape}, got {np.shape(value)}")
            if not np.all(np.isfinite(value)):
                raise ValueError(f"SynthParams.{f.name}: expected finite numbers, got {value!r}")
            # normalise arrays/lists to (nested) tuples of Python numbers so equality and JSON are exact
            object.__setattr__(self, f.name, _tuple(value))

    @classmethod
    def sample(cls, rng: np.random.Generator) -> SynthParams:
        """A random setting for one session, every field drawn inside its :data:`RANGES` entry.

        Mode frequencies are stratified in log frequency over the range (one per stratum of the finger's
        ``n_modes``, so a finger's modes are spread out) and their decay times sorted longest first (lower
        modes ring longer).
        """
        values: dict[str, Any] = {}
        for name, (lo, hi, shape, log) in RANGES.items():
            if name == "n_modes":
                values[name] = rng.integers(lo, hi + 1, size=shape)
                continue
            lo_a = np.broadcast_to(np.asarray(lo, float), shape)
            hi_a = np.broadcast_to(np.asarray(hi, float), shape)
            if log:
                values[name] = np.exp(rng.uniform(np.log(lo_a), np.log(hi_a), size=shape))
            else:
                values[name] = rng.uniform(lo_a, hi_a, size=shape)
        lo, hi = np.log(RANGES["mode_freq_hz"][0]), np.log(RANGES["mode_freq_hz"][1])
        freq = values["mode_freq_hz"]
        decay = values["mode_decay_s"]
        for f in range(_F):
            n = int(values["n_modes"][f])
            edges = np.linspace(lo, hi, n + 1)
            freq[f, :n] = np.exp(rng.uniform(edges[:-1], edges[1:]))
            decay[f, :n] = np.sort(decay[f, :n])[::-1]
        return cls(**values)

    def to_json(self) -> dict:
        """Plain JSON types (lists of floats, ints) keyed by field name; :meth:`from_json` reads it back."""
        def plain(v: Any) -> Any:
            return [plain(x) for x in v] if isinstance(v, tuple) else v

        return {f.name: plain(getattr(self, f.name)) for f in dataclasses.fields(self)}

    @classmethod
    def from_json(cls, data: dict) -> SynthParams:
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - names)
        if unknown:
            raise ValueError(f"SynthParams: unknown fields {unknown}; expected a subset of {sorted(names)}")
        return cls(**data)


# ── helpers ───────────────────────────────────────────────────────────────────────────────────────


def _db(x: Any) -> np.ndarray:
    return 10.0 ** (np.asarray(x, float) / 20.0)


def _mount_sos(p: SynthParams, c: int, fs: float) -> np.ndarray:
    """Mounting transfer function of microphone ``c`` (without its gain) as second-order sections."""
    top = _MAX_FREQ_FRACTION * fs  # other sample rates than 48 kHz: keep every corner below Nyquist
    hp = signal.butter(2, min(p.eq_highpass_hz[c], top), "highpass", fs=fs, output="sos")
    lp = signal.butter(1, min(p.eq_lowpass_hz[c], top), "lowpass", fs=fs, output="sos")
    a_gain = 10.0 ** (p.eq_peak_db[c] / 40.0)  # RBJ peaking EQ
    w0 = 2 * math.pi * min(p.eq_peak_hz[c], top) / fs
    alpha = math.sin(w0) / (2 * p.eq_peak_q[c])
    b = np.array([1 + alpha * a_gain, -2 * math.cos(w0), 1 - alpha * a_gain])
    a = np.array([1 + alpha / a_gain, -2 * math.cos(w0), 1 - alpha / a_gain])
    peak = np.concatenate([b / a[0], a / a[0]])[None, :]
    return np.concatenate([hp, peak, lp])


def _log_gauss(freqs: np.ndarray, center: float, octaves: float) -> np.ndarray:
    with np.errstate(divide="ignore"):
        x = np.log2(np.maximum(freqs, 1e-9) / center) / octaves
    out = np.exp(-0.5 * x * x)
    out[freqs <= 0] = 0.0
    return out


def _impact_weight(freqs: np.ndarray, duration: float) -> np.ndarray:
    """Magnitude spectrum of a half-sine force pulse of ``duration``, 1 at DC."""
    u = 2.0 * freqs * duration
    den = 1.0 - u * u
    near = np.abs(den) < 1e-6
    out = np.abs(np.cos(0.5 * math.pi * u) / np.where(near, 1.0, den))
    return np.where(near, math.pi / 4, out)


def _flush(a: np.ndarray, rel: float = 1e-9) -> np.ndarray:
    """Zero the entries below ``rel`` times the largest magnitude (no subnormal float32 arithmetic later)."""
    a[np.abs(a) < rel * float(np.max(np.abs(a), initial=0.0))] = 0
    return a


def _wavetable(amps: np.ndarray, phases: np.ndarray) -> np.ndarray:
    """One period of each oscillator's waveform, ``sum_h amps[h] sin(h theta + phases[h])``, at unit RMS:
    (n_osc, _TONE_LEN)."""
    theta = 2 * math.pi * np.arange(_TONE_LEN) / _TONE_LEN
    h = np.arange(1, amps.shape[1] + 1)
    wave = np.sum(amps[:, :, None] * np.sin(h[None, :, None] * theta[None, None, :] + phases[:, :, None]), axis=1)
    return wave / np.sqrt(0.5 * np.sum(amps**2, axis=1))[:, None]


# ── the synthesizer ───────────────────────────────────────────────────────────────────────────────


class _Pending:
    """Future event contributions of 8 channels, indexed by absolute sample (row ``t % size`` holds ``t``)."""

    def __init__(self, size: int, dtype: type) -> None:
        self.buf = np.zeros((size, _C), dtype=dtype)
        self.until = 0  # absolute sample before which all pending contributions lie

    def ensure(self, now: int, rows: int) -> None:
        """Grow (keeping pending contributions) so ``rows`` samples from ``now`` fit."""
        size = self.buf.shape[0]
        if rows <= size:
            return
        new = np.zeros((max(2 * size, rows), _C), dtype=self.buf.dtype)
        if self.until > now:
            idx = np.arange(now, self.until)
            new[idx % new.shape[0]] = self.buf[idx % size]
        self.buf = new

    def add(self, t0: int, block: np.ndarray) -> None:
        size = self.buf.shape[0]
        r0, n = t0 % size, block.shape[0]
        first = min(n, size - r0)
        self.buf[r0:r0 + first] += block[:first]
        if first < n:
            self.buf[: n - first] += block[first:]
        self.until = max(self.until, t0 + n)

    def take(self, now: int, out: np.ndarray) -> None:
        """Add the contributions pending for the ``len(out)`` samples from ``now`` to ``out`` and clear them."""
        n = min(out.shape[0], self.until - now)
        if n <= 0:
            return
        size = self.buf.shape[0]
        r0 = now % size
        first = min(n, size - r0)
        out[:first] += self.buf[r0:r0 + first]
        self.buf[r0:r0 + first] = 0
        if first < n:
            out[first:n] += self.buf[: n - first]
            self.buf[: n - first] = 0


class VibroSynth:
    """Streaming 8-channel fingertip audio from per-physics-step contact truth.

    Parameters
    ----------
    params
        The session's :class:`SynthParams`.
    seed
        Seeds the session's white-noise table, the oscillators' start phases and the per-step random stream.
    physics_hz, sample_rate
        Physics step rate and audio rate; ``sample_rate`` must be a multiple of ``physics_hz``.

    Speed (``benchmarks/audio_synth.py``, one core, CPU time per simulated second, a shared 2-vCPU machine):
    at rest about 3 ms; two fingers sliding with the joints moving 5-10 ms; every finger making contact and
    sliding with all joints moving 9-12 ms when called with 150 steps or more, about twice as much with
    15-step calls (each call costs about 100 small numpy operations whatever its length). Call with as many
    steps as latency allows; calls longer than ``BLOCK_STEPS`` are split internally (same samples).
    """

    #: Longest stretch of steps computed at once (longer calls are split: same samples, better cache use).
    BLOCK_STEPS: Final = 256

    def __init__(self, params: SynthParams, seed: int, *, physics_hz: int = PHYSICS_HZ,
                 sample_rate: int = schema.AUDIO_SAMPLE_RATE) -> None:
        if physics_hz <= 0 or sample_rate <= 0 or sample_rate % physics_hz:
            raise ValueError(f"VibroSynth: sample_rate {sample_rate} must be a positive multiple of physics_hz "
                             f"{physics_hz}")
        self.params = params
        self.seed = int(seed)
        self.physics_hz = int(physics_hz)
        self.sample_rate = int(sample_rate)
        self.samples_per_step = sps = sample_rate // physics_hz
        if sps < 3:
            raise ValueError(f"VibroSynth: need at least 3 samples per step, got {sps}")
        fs = float(sample_rate)
        p = params
        table_seq, self._run_seq, self._phase_seq = np.random.SeedSequence(self.seed).spawn(3)

        # microphone chain
        self._mount = [_mount_sos(p, c, fs) for c in range(_C)]
        self._mic_gain = _db(p.mic_gain_db)
        self._floor_rms = _db(p.noise_floor_dbfs)

        # -- noise: frames of one step plus a third of a step of overlap; component power spectra per
        #    microphone (8, R, bins), R = 4 direct + 4 cross-talk friction bands + arm servo + hand servo, each
        #    times the microphone's |H(f)|^2 --
        ov = max(1, sps // 3)
        nfr = sps + ov
        self._ov, self._nfr = ov, nfr
        bins = nfr // 2 + 1
        freqs = np.fft.rfftfreq(nfr, 1.0 / fs)
        bin_weight = np.full(bins, 2.0)
        bin_weight[0] = 1.0
        if nfr % 2 == 0:
            bin_weight[-1] = 1.0
        bin_weight /= nfr  # variance of a synthesised frame = sum(bin_weight * power)

        def unit(shape: np.ndarray) -> np.ndarray:  # power shape with unit variance
            return shape / np.sum(bin_weight * shape)

        h2 = np.empty((_C, bins))
        for c in range(_C):
            _, h = signal.sosfreqz(self._mount[c], worN=freqs, fs=fs)
            h2[c] = np.abs(h) ** 2 * self._mic_gain[c] ** 2
        lp_b, lp_a = signal.butter(1, min(p.crosstalk_lowpass_hz, _MAX_FREQ_FRACTION * fs), fs=fs)
        self._xt_ba = (lp_b, lp_a)
        _, lp = signal.freqz(lp_b, lp_a, worN=freqs, fs=fs)
        bands = np.stack([unit(_log_gauss(freqs, fc, p.slide_band_octaves)) for fc in p.slide_band_hz])
        servo = np.stack([unit(_log_gauss(freqs, p.servo_center_arm_hz, p.servo_octaves)),
                          unit(_log_gauss(freqs, p.servo_center_hand_hz, p.servo_octaves))])
        comps = np.concatenate([bands, bands * np.abs(lp) ** 2, servo])  # (R, bins)
        self._spectra = _flush((comps[None, :, :] * h2[:, None, :]).astype(np.float32))  # (8, R, bins)
        self._floor_power = np.repeat((self._floor_rms**2)[:, None], bins, axis=1).astype(np.float32)
        self._floor_amp = np.sqrt(self._floor_power)
        self._xt_gain2 = _db(p.crosstalk_db) ** 2  # (8, 4); own-finger entries unused
        self._xt_gain2[np.arange(_C), MIC_FINGER] = 0.0
        coupling2 = _db(p.servo_coupling_db) ** 2  # (8, 23)
        lvl_hand = _db(p.servo_level_hand_dbfs) ** 2
        lvl_arm = lvl_hand * _db(p.servo_arm_relative_db) ** 2
        servo_map = np.zeros((_J, 2 * _C))  # joint power -> (arm servo weight per mic, hand servo weight per mic)
        servo_map[:_NA, :_C] = coupling2[:, :_NA].T * lvl_arm
        servo_map[_NA:, _C:] = coupling2[:, _NA:].T * lvl_hand
        self._servo_map = servo_map
        rise = np.sin(0.5 * math.pi * (np.arange(ov) + 0.5) / ov)  # power complementary with rise[::-1]
        self._window = np.concatenate([rise, np.ones(sps - ov), rise[::-1]]).astype(np.float32)
        tab_rng = np.random.Generator(np.random.PCG64(table_seq))
        table = np.fft.rfft(tab_rng.standard_normal((_NOISE_TABLE_FRAMES, nfr)), axis=1)
        self._noise_table = table.astype(np.complex64)

        # friction level, band and stick-slip constants
        self._slide_const = (np.log(_db(p.slide_level_dbfs)) - p.slide_speed_exponent * math.log(SLIDE_REF_SPEED)
                             - p.slide_force_exponent * math.log(FORCE_REF))
        band_lo = math.log(p.slide_band_speed_lo)
        band_scale = (SLIDE_BANDS - 1) / (math.log(p.slide_band_speed_hi) - band_lo)
        # band position (0..B-1) quantised to 1/_BAND_STEPS of a band -> linear-interpolation weights
        self._band_a, self._band_b = _BAND_STEPS * band_scale, -_BAND_STEPS * band_scale * band_lo
        self._band_top = float(_BAND_STEPS * (SLIDE_BANDS - 1))
        pos = np.arange(_BAND_STEPS * (SLIDE_BANDS - 1) + 1) / _BAND_STEPS
        self._band_hat = np.maximum(1.0 - np.abs(pos[:, None] - np.arange(SLIDE_BANDS)[None, :]), 0.0)
        self._click_level = _db(p.stickslip_peak_db)
        self._ss_center = math.log(p.stickslip_speed)
        self._ss_scale = 1.0 / (math.sqrt(2.0) * math.log(10.0) * p.stickslip_width_decades)
        self._ss_inv_rate = self.physics_hz / p.stickslip_rate_hz

        # -- tones: oscillators 0..3 texture (per finger), 4..8 gear mesh (arm, index, middle, ring, thumb) --
        tex_amp = np.asarray(p.texture_harmonic_decay)[:, None] ** np.arange(TEXTURE_HARMONICS)[None, :]
        tex_phase = np.asarray(p.texture_harmonic_phase_rad)
        gear_amp = np.zeros((_G, TEXTURE_HARMONICS))
        gear_amp[:, :GEAR_HARMONICS] = np.asarray(p.gear_harmonic_decay)[:, None] ** np.arange(GEAR_HARMONICS)
        gear_phase = np.zeros((_G, TEXTURE_HARMONICS))
        gear_phase[:, 1:GEAR_HARMONICS] = 0.5 * math.pi
        tables = _wavetable(np.concatenate([tex_amp, gear_amp]), np.concatenate([tex_phase, gear_phase]))
        self._n_osc = n_osc = _F + _G
        self._tone_table = tables.reshape(-1).astype(np.float32)
        self._tone_row = (np.arange(n_osc, dtype=np.uint32) * np.uint32(_TONE_LEN))[None, :, None]
        self._tone_n = np.arange(sps, dtype=np.uint32)
        # per-step gain lookup on a linear frequency grid: mounting response at the fundamental times direct
        # coupling or low-passed cross-talk; zero where the top harmonic would pass _TONE_MAX_HZ
        n_grid = int(0.5 * fs / _GRID_DF)
        gfreq = np.arange(n_grid) * _GRID_DF
        hgrid = np.empty((n_grid, _C))
        for c in range(_C):
            _, h = signal.sosfreqz(self._mount[c], worN=gfreq, fs=fs)
            hgrid[:, c] = np.abs(h) * self._mic_gain[c]
        _, lpg = signal.freqz(lp_b, lp_a, worN=gfreq, fs=fs)
        direct = np.zeros((n_osc, _C))
        cross = np.zeros((n_osc, _C))
        direct[MIC_FINGER, np.arange(_C)] = 1.0
        cross[:_F] = np.sqrt(self._xt_gain2).T
        group_of_joint = np.concatenate([np.zeros(_NA, int), 1 + (np.arange(_J - _NA) // 4)])
        for g in range(_G):
            direct[_F + g] = np.sqrt(np.mean(coupling2[:, group_of_joint == g], axis=1))
        gain = hgrid[:, None, :] * (direct[None] + cross[None] * np.abs(lpg)[:, None, None])  # (grid, osc, mic)
        harm = np.array([TEXTURE_HARMONICS] * _F + [GEAR_HARMONICS] * _G)
        gain[(gfreq[:, None] + _GRID_DF) * harm[None, :] > min(_TONE_MAX_HZ, _MAX_FREQ_FRACTION * fs)] = 0.0
        self._tone_gain = _flush(gain.astype(np.float32))
        self._grid_inv = 1.0 / _GRID_DF
        self._grid_top = (n_grid - 1) * _GRID_DF
        self._tone_osc = np.arange(n_osc)
        self._tex_level = _db(p.texture_level_db)
        self._gear_level = _db(p.gear_level_dbfs)
        self._gear_hz = np.asarray(p.gear_hz_per_rad_s)
        self._gear_groups = np.array([0, _NA, _NA + 4, _NA + 8, _NA + 12])
        self._inc_scale = float(1 << 32) / fs

        # -- events: per-finger 8-channel responses (soft impact and hard-minus-soft), clicks --
        self._build_responses()
        self._ev_min = 0.25 * float(np.min(self._floor_rms))
        self.reset()

    # ---- construction of the event responses ----
    def _build_responses(self) -> None:
        p, fs, sps = self.params, float(self.sample_rate), self.samples_per_step
        tau_max = max(max(p.mode_decay_s[f][: p.n_modes[f]]) for f in range(_F))
        n = int(min(math.ceil(7 * tau_max * fs), _MAX_RESPONSE_S * fs))
        n = max(n, 4 * sps)
        self._resp_len, self._tau_max = n, tau_max
        t = np.arange(n) / fs
        fade = np.ones(n)
        nf = n // 5
        fade[n - nf:] = 0.5 * (1 + np.cos(math.pi * np.arange(nf) / nf))
        delay = int(round(p.crosstalk_delay_s * fs))
        xt_b, xt_a = self._xt_ba
        xt_gain = np.sqrt(self._xt_gain2)
        resp = np.zeros((2, _F, n, _C))  # (soft/hard, source finger, sample, mic)
        for kind, dur in enumerate((p.impact_soft_duration_s, p.impact_hard_duration_s)):
            attack = np.clip(t / dur, 0.0, 1.0)
            attack = 0.5 - 0.5 * np.cos(math.pi * attack)
            for f in range(_F):
                m = p.n_modes[f]
                fr = np.asarray(p.mode_freq_hz[f][:m])
                tau = np.where(fr < _MAX_FREQ_FRACTION * fs, np.asarray(p.mode_decay_s[f][:m]), 1e-9)  # drop
                w = _impact_weight(fr, dur)
                env = np.exp(-t[:, None] / tau[None, :]) * attack[:, None]  # (n, m)
                mics = np.flatnonzero(f == MIC_FINGER)
                raw = np.zeros((n, _C))
                for c in mics:
                    g = np.asarray(p.mode_gain[c][:m]) * w
                    ph = np.asarray(p.mode_phase_rad[c][:m])
                    raw[:, c] = np.sum(g * env * np.sin(2 * math.pi * fr * t[:, None] + ph), axis=1)
                src = signal.lfilter(xt_b, xt_a, raw[:, mics].mean(axis=1))
                src = np.concatenate([np.zeros(delay), src[: n - delay]])
                for c in range(_C):
                    if MIC_FINGER[c] != f:
                        raw[:, c] = xt_gain[c, f] * src
                out = np.empty_like(raw)
                for c in range(_C):
                    out[:, c] = signal.sosfilt(self._mount[c], raw[:, c])
                out *= fade[:, None] / np.max(np.abs(out[:, mics]))
                resp[kind, f] = out * self._mic_gain[None, :]
        self._resp_soft = _flush(resp[0].astype(np.float32))
        diff = resp[1] - resp[0]  # the hard impact's extra (high modes, sharper attack): short-lived
        big = np.flatnonzero(np.abs(diff).max(axis=(0, 2)) > 1e-4 * np.abs(diff).max())
        self._diff_len = int(big[-1]) + 1 if big.size else 1
        self._resp_diff = _flush(np.ascontiguousarray(diff[:, : self._diff_len]).astype(np.float32))
        lc = _CLICK_STEPS * sps
        half = lc - lc // 2
        taper = np.ones(lc)
        taper[lc // 2:] = 0.5 * (1 + np.cos(math.pi * np.arange(half) / half))
        self._click = _flush((resp[1][:, :lc, :] * taper[None, :, None]).astype(np.float32))  # (4, lc, 8)
        self._click_len = lc

    # ---- state ----
    def reset(self) -> None:
        """Back to the state right after construction (same seed: the same output again)."""
        self._rng = np.random.Generator(np.random.PCG64(self._run_seq))
        self._ubuf = np.zeros((0, PER_STEP_UNIFORMS))
        self._upos = 0
        self._contact_prev = np.zeros(_F, dtype=bool)
        self._ola_tail = np.zeros((_C, self._ov), dtype=np.float32)
        phase_rng = np.random.Generator(np.random.PCG64(self._phase_seq))
        self._phase = (phase_rng.random(self._n_osc) * float(1 << 32)).astype(np.uint32)
        sps = self.samples_per_step
        self._onset_ring = _Pending(2 * self._resp_len + self.BLOCK_STEPS * sps, np.float32)
        self._click_ring = _Pending(self._click_len + self.BLOCK_STEPS * sps, np.float32)
        self._t = 0  # samples rendered so far (absolute time of the next output sample)

    def _uniforms(self, k: int) -> np.ndarray:
        """The next ``k`` steps' uniforms of the per-step stream (drawn ahead in blocks; same numbers)."""
        if self._upos + k > self._ubuf.shape[0]:
            rest = self._ubuf[self._upos:]
            more = self._rng.random((max(self.BLOCK_STEPS, k - rest.shape[0]), PER_STEP_UNIFORMS))
            self._ubuf, self._upos = np.concatenate([rest, more]), 0
        u = self._ubuf[self._upos:self._upos + k]
        self._upos += k
        return u

    # ---- rendering ----
    def render(self, contact: np.ndarray, normal_force: np.ndarray, slip_speed: np.ndarray,
               approach_speed: np.ndarray, texture_freq: np.ndarray, joint_speed: np.ndarray) -> np.ndarray:
        """K physics steps -> float64 (K*48, 8) in full-scale units (may exceed +-1 before quantize).

        Parameters
        ----------
        contact
            (K, 4) bool: the fingertip touches something.
        normal_force
            (K, 4) [N], summed over the fingertip's contacts (negative values count as 0).
        slip_speed
            (K, 4) [m/s], largest tangential speed over the contacts (negative values count as 0).
        approach_speed
            (K, 4) [m/s], normal closing speed; used at the steps where contact turns on.
        texture_freq
            (K, 4) [cycles/m], spatial frequency of the surface under each finger (0: no texture tone).
        joint_speed
            (K, 23) [rad/s] in ``schema.JOINTS`` order (sign ignored).

        State (overlap-add tail, oscillator phases, pending event tails, the random stream) is kept between
        calls, so a session can be rendered in chunks of any size with the same samples as in one call.
        Inputs must be finite.
        """
        contact = np.asarray(contact, dtype=bool)
        force = np.ascontiguousarray(normal_force, dtype=np.float64)
        slip = np.ascontiguousarray(slip_speed, dtype=np.float64)
        approach = np.ascontiguousarray(approach_speed, dtype=np.float64)
        tex = np.ascontiguousarray(texture_freq, dtype=np.float64)
        jspeed = np.ascontiguousarray(joint_speed, dtype=np.float64)
        k = contact.shape[0] if contact.ndim == 2 else -1
        if not (contact.shape == force.shape == slip.shape == approach.shape == tex.shape == (k, _F)
                and jspeed.shape == (k, _J)):
            _bad_shapes(contact=contact, normal_force=force, slip_speed=slip, approach_speed=approach,
                        texture_freq=tex, joint_speed=jspeed)
        sps, b = self.samples_per_step, self.BLOCK_STEPS
        if k <= b:
            return self._render(contact, force, slip, approach, tex, jspeed).reshape(k * sps, _C)
        out = np.empty((k * sps, _C))
        for s in range(0, k, b):
            e = min(k, s + b)
            out[s * sps:e * sps] = self._render(contact[s:e], force[s:e], slip[s:e], approach[s:e], tex[s:e],
                                                jspeed[s:e]).reshape(-1, _C)
        return out

    def _render(self, contact, force, slip, approach, tex, jspeed) -> np.ndarray:
        """One block of steps -> (K, sps, 8)."""
        k = contact.shape[0]
        if k == 0:
            return np.zeros((0, self.samples_per_step, _C))
        p, sps = self.params, self.samples_per_step
        u = self._uniforms(k)

        # -- per-step levels: friction (K, 4) and servo noise weights --
        sc = slip * (contact & (slip >= SLIP_MIN))
        any_slide = bool(sc.any())
        if any_slide:
            with np.errstate(divide="ignore"):  # log(0) = -inf: no contact, slip or force -> level 0
                lv = np.log(sc)
                lf = np.log(force * ((force >= FORCE_MIN) * (1.0 / FORCE_REF)))
            amp = np.exp(p.slide_speed_exponent * lv + p.slide_force_exponent * lf + self._slide_const)
            amp *= 1.0 / p.slide_max_rms
            np.tanh(amp, out=amp)
            amp *= p.slide_max_rms  # (K, 4) friction RMS, 0 where not sliding
            z = (lv - self._ss_center) * self._ss_scale
            stickslip = np.exp(-(z * z))  # (K, 4) 1 at the stick-slip speed: click rate and share of the motion
            steady = amp.copy()  # friction RMS without stick-slip: the clicks' reference
            amp *= 1.0 - p.stickslip_share * stickslip
            pidx = np.minimum(np.maximum(lv * self._band_a + self._band_b, 0.0), self._band_top).astype(np.intp)
            q = (amp * amp)[:, :, None] * self._band_hat[pidx]  # (K, 4, B) friction power per band
        js = np.abs(jspeed)
        js *= js >= JOINT_SPEED_MIN
        moving = bool(js.any())

        # -- noise: per step and microphone power spectrum -> shaped white frame -> window -> overlap-add --
        spec = self._noise_table[(u[:, :_C] * _NOISE_TABLE_FRAMES).astype(np.intp)]  # (K, 8, bins)
        if any_slide or moving:
            if any_slide:
                w_slide = [q[:, MIC_FINGER, :], np.matmul(self._xt_gain2, q)]  # direct, cross-talk: (K, 8, B)
            else:
                w_slide = [np.zeros((k, _C, 2 * SLIDE_BANDS))]
            if moving:
                jpow = (js * (1.0 / JOINT_REF_SPEED)) ** (2.0 * p.servo_speed_exponent)
                w_servo = np.matmul(jpow[:, None, :], self._servo_map).reshape(k, 2, _C).transpose(0, 2, 1)
            else:
                w_servo = np.zeros((k, _C, 2))
            w_all = np.concatenate([*w_slide, w_servo], axis=2, dtype=np.float32)  # (K, 8, R)
            power = np.matmul(w_all[:, :, None, :], self._spectra)[:, :, 0, :]  # (K, 8, bins)
            power += self._floor_power
            np.sqrt(power, out=power)
            spec *= power
        else:  # floor only: the same numbers as the general path gives with zero weights
            spec *= self._floor_amp
        frames = np.fft.irfft(spec, n=self._nfr, axis=-1)
        frames *= self._window
        ov = self._ov
        tail = frames[-1, :, sps:].copy()
        frames[1:, :, :ov] += frames[:-1, :, sps:]
        frames[0, :, :ov] += self._ola_tail
        self._ola_tail = tail
        out = np.ascontiguousarray(frames[:, :, :sps].transpose(0, 2, 1), dtype=np.float64)  # (K, sps, 8)

        # -- tones: texture (per finger) and gear mesh (per joint group), amplitude held per step --
        if any_slide or moving:
            f_osc = np.zeros((k, self._n_osc))
            a_osc = np.zeros((k, self._n_osc), dtype=np.float32)
            if any_slide:
                np.multiply(sc, tex, out=f_osc[:, :_F])
                np.multiply(amp, self._tex_level, out=a_osc[:, :_F])
            if moving:
                dom = np.maximum.reduceat(js, self._gear_groups, axis=1) * (1.0 / JOINT_REF_SPEED)  # (K, 5)
                np.multiply(dom, JOINT_REF_SPEED * self._gear_hz, out=f_osc[:, _F:])
                np.multiply(dom**p.gear_speed_exponent, self._gear_level, out=a_osc[:, _F:])
            np.minimum(f_osc, self._grid_top, out=f_osc)
            inc = (f_osc * self._inc_scale).astype(np.uint32)  # phase increment per sample, 2**32 = one cycle
            start = np.add.accumulate(inc, axis=0, dtype=np.uint32)  # uint32 wraps: exact modulo 2**32
            start -= inc
            start *= np.uint32(sps)
            start += self._phase
            self._phase = start[-1] + inc[-1] * np.uint32(sps)
            ph = inc[:, :, None] * self._tone_n  # (K, 9, sps)
            ph += start[:, :, None]
            ph >>= np.uint32(32 - _TONE_BITS)
            ph += self._tone_row
            wave = np.take(self._tone_table, ph)
            gain = self._tone_gain[(f_osc * self._grid_inv).astype(np.intp), self._tone_osc]  # (K, 9, 8)
            gain *= a_osc[:, :, None]
            out += np.matmul(wave.transpose(0, 2, 1), gain)

        # -- events: onsets and stick-slip clicks, into their pending buffers --
        n_out = k * sps
        onset = contact > np.concatenate([self._contact_prev[None], contact[:-1]])
        self._contact_prev = contact[-1].copy()
        if onset.any():
            self._onsets(u, onset, approach, n_out)
        if any_slide:
            clicks = u[:, 16:20] * self._ss_inv_rate < stickslip
            if clicks.any():
                self._clicks(u, clicks, steady, n_out)
        flat = out.reshape(n_out, _C)
        self._onset_ring.take(self._t, flat)
        self._click_ring.take(self._t, flat)
        self._t += n_out
        return out

    def _onsets(self, u: np.ndarray, onset: np.ndarray, approach: np.ndarray, n_out: int) -> None:
        """Add each onset's response, in time order (so the pending sums never depend on chunking)."""
        p, sps, ring = self.params, self.samples_per_step, self._onset_ring
        ring.ensure(self._t, n_out + self._resp_len + sps)
        va = np.maximum(approach, 0.0)
        a_on = self._onset_level(va) * 10.0 ** ((u[:, 12:16] - 0.5) * (1.5 / 10.0))
        hard = np.minimum(va * (1.0 / p.onset_hard_speed), 1.0)
        for ks, f in zip(*np.nonzero(onset & (a_on > self._ev_min)), strict=True):
            a = float(a_on[ks, f])
            length = int(min(self._resp_len, max(2 * sps, math.ceil(
                self._tau_max * math.log(a / self._ev_min) * self.sample_rate))))
            contrib = self._resp_soft[f, :length] * np.float32(a)
            nd = min(length, self._diff_len)
            contrib[:nd] += self._resp_diff[f, :nd] * np.float32(a * hard[ks, f])
            ring.add(self._t + ks * sps + int(u[ks, 8 + f] * sps), contrib)

    def _clicks(self, u: np.ndarray, clicks: np.ndarray, steady: np.ndarray, n_out: int) -> None:
        """Add the block's stick-slip clicks one after the other, in time order (like the onsets)."""
        p, sps, ring = self.params, self.samples_per_step, self._click_ring
        ring.ensure(self._t, n_out + self._click_len + sps)
        ks, fc = np.nonzero(clicks)
        jitter = 10.0 ** ((u[ks, 24 + fc] - 0.5) * (p.stickslip_jitter_db / 20.0))
        a = self._click_level[fc] * steady[ks, fc] * jitter
        a = (0.5 * p.onset_max_peak) * np.tanh(a * (2.0 / p.onset_max_peak))
        starts = self._t + ks * sps + (u[ks, 20 + fc] * sps).astype(np.intp)
        vals = self._click[fc] * a.astype(np.float32)[:, None, None]  # (E, lc, 8)
        if len(ks) <= 8:
            for t0, block in zip(starts.tolist(), vals, strict=True):
                ring.add(t0, block)
        else:  # the same additions in the same order, vectorised (np.add.at is unbuffered and sequential)
            size = ring.buf.shape[0]
            rows = (starts[:, None] + np.arange(self._click_len)[None, :]) % size
            idx = rows[:, :, None] * _C + np.arange(_C)
            np.add.at(ring.buf.reshape(-1), idx.reshape(-1), vals.reshape(-1))
            ring.until = max(ring.until, int(starts.max()) + self._click_len)

    def _onset_level(self, va: np.ndarray) -> np.ndarray:
        p = self.params
        lvl = _db(p.onset_peak_dbfs) * (va * (1.0 / APPROACH_REF_SPEED)) ** p.onset_speed_exponent
        return p.onset_max_peak * np.tanh(lvl * (1.0 / p.onset_max_peak))


def _bad_shapes(**arrays: np.ndarray) -> None:
    contact = arrays["contact"]
    k = contact.shape[0] if contact.ndim == 2 else None
    for name, a in arrays.items():
        width = _J if name == "joint_speed" else _F
        if a.ndim != 2 or a.shape[1] != width or (k is not None and a.shape[0] != k):
            what = "joints" if name == "joint_speed" else "fingers"
            raise ValueError(f"VibroSynth.render: {name} has shape {a.shape}, expected (steps, {width}) ({what}) "
                             f"with the same steps as contact {contact.shape}")
    raise ValueError("VibroSynth.render: inconsistent input shapes")


def quantize(x: np.ndarray, bits: int = 24) -> tuple[np.ndarray, float]:
    """Full-scale float samples -> int32 samples at full scale of ``bits`` (clipped), and the clipped fraction.

    ``x = 1.0`` maps to ``2**(bits-1)``, which is clipped to ``2**(bits-1) - 1``; the clipped fraction counts
    the samples whose rounded value fell outside ``[-2**(bits-1), 2**(bits-1) - 1]`` (NaN counts as clipped
    and becomes 0). Values are not shifted into the high bits (soundfile's ``int32`` convention wants
    ``q << (32 - bits)``).
    """
    if not 2 <= bits <= 32:
        raise ValueError(f"quantize: bits {bits}: expected 2..32")
    x = np.asarray(x, dtype=np.float64)
    full = float(1 << (bits - 1))
    q = np.rint(x * full)
    lo, hi = -full, full - 1.0
    bad = ~((q >= lo) & (q <= hi))
    frac = float(np.count_nonzero(bad)) / q.size if q.size else 0.0
    q = np.clip(np.nan_to_num(q, nan=0.0), lo, hi)
    return q.astype(np.int32), frac
