"""Streaming tactile estimation: audio blocks in, one 12-D tactile vector per control step out.

:class:`StreamingEstimator` wraps a trained :class:`~vibeact.estimator.model.TactileEstimator`. Audio arrives in
blocks of any length (``push``); at every control step ``step`` returns the tactile vector of the last 200 ms
(schema.TACTILE_NAMES layout, ``[b, m, e]`` per finger, threshold 0.5), optionally with the slip magnitude
passed through :mod:`vibeact.tactile`'s 4-stage causal smoother. Log-mel frames and every layer's time
columns are cached on a fixed hop grid so a step recomputes only what new audio changed; with
``left_edge="batch"`` it matches the batch model within :data:`ALIGNED_TOLERANCE` on aligned steps and within
:data:`PROB_BOUND` on the others. How, what was measured and not kept, and the agreement bound:
``docs/streaming_estimator.md``.
"""

from __future__ import annotations

import math

import numpy as np
import torch
import torch.nn.functional as F

from vibeact import schema, tactile
from vibeact.estimator.model import MAGNITUDE_UNIT, TactileEstimator

try:
    from scipy.fft import rfft as _rfft
except ImportError:  # pragma: no cover - scipy is a dependency of the synthesizer; torch's FFT otherwise
    _rfft = None

PRECISIONS = ("auto", "float32", "bfloat16")
LEFT_EDGES = ("batch", "stream")


def bf16_matmul_is_fast() -> bool:
    """True on CPUs with native bfloat16 matmul (AMX or AVX512-BF16), where oneDNN runs bf16 GEMMs 3-5x faster."""
    try:
        with open("/proc/cpuinfo") as f:
            flags = f.read()
    except OSError:
        return False
    return ("amx_bf16" in flags or "avx512_bf16" in flags) and torch.backends.mkldnn.is_available()


#: The stated bound on |p_stream - p_batch| (slip and onset probabilities) over all steps of a stream: its
#: median, 95th percentile and maximum, and the least fraction of identical decisions (threshold 0.5).
PROB_BOUND = {"median": 0.03, "p95": 0.15, "max": 0.5, "agreement": 0.93}
#: Largest difference of the slip-speed head output [m/s] (before gating by the slip decision).
MAGNITUDE_TOLERANCE = 0.003
#: Bound on every output on steps where the frame grids coincide (``s - 9600`` a multiple of 512), where the
#: stream computes the batch model itself: float32 rounding, or bfloat16 matmul rounding.
ALIGNED_TOLERANCE = {"float32": 1e-3, "bfloat16": 0.1}


def _fold_bn(weight: torch.Tensor, bias: torch.Tensor | None, bn: torch.nn.modules.batchnorm._BatchNorm):
    """Conv weight (Cout, ...) and bias with an eval-mode BatchNorm folded in."""
    scale = bn.weight / torch.sqrt(bn.running_var + bn.eps)
    w = weight * scale.view(-1, *([1] * (weight.dim() - 1)))
    b0 = bias if bias is not None else torch.zeros_like(bn.running_mean)
    return w, (b0 - bn.running_mean) * scale + bn.bias


def _mel_blocks(fb: torch.Tensor, n_blocks: int = 3) -> list[tuple[int, int, int, int]]:
    """Split the mel filters (columns of the banded filterbank ``fb`` (n_freqs, n_mels)) into ``n_blocks``
    contiguous groups, each with the frequency bins its filters touch, at the least total matmul work:
    ``(first bin, end bin, first filter, end filter)`` per block."""
    nz = fb != 0
    n_mels = fb.shape[1]
    lo = [int(nz[:, i].nonzero()[0]) if nz[:, i].any() else 0 for i in range(n_mels)]
    hi = [int(nz[:, i].nonzero()[-1]) + 1 if nz[:, i].any() else 1 for i in range(n_mels)]
    lo = [min(lo[i:]) for i in range(n_mels)]  # a block's bins: from the least first bin of its filters
    hi = [max(hi[:i + 1]) for i in range(n_mels)]

    def cost(cuts):
        return sum((hi[b - 1] - lo[a]) * (b - a) for a, b in zip(cuts[:-1], cuts[1:], strict=True))

    best = [0, n_mels]
    if n_blocks >= 3 and n_mels >= 3:
        best = min(([0, i, j, n_mels] for i in range(1, n_mels - 1) for j in range(i + 1, n_mels)), key=cost)
    return [(lo[a], hi[b - 1], a, b) for a, b in zip(best[:-1], best[1:], strict=True)]


class _Conv:
    """A grouped conv2d (groups = fingers, BN folded, no padding along time) with ReLU: oneDNN's convolution with
    the ReLU fused and the weights reordered once into its blocked layout (the ops inductor uses), or, where
    this torch build lacks them or they disagree with ``conv2d + relu`` on a probe, plain ``conv2d``."""

    def __init__(self, w: torch.Tensor, b: torch.Tensor, pad_f: int, probe: torch.Tensor,
                 fuse_bias: bool = True) -> None:
        self.w, self.b, self.pad = w.contiguous(memory_format=torch.channels_last), b, [0, pad_f]
        #: without fuse_bias the conv output is rounded (to bfloat16) before the bias is added, as a bfloat16
        #: matmul followed by a bias add would round it
        self.bias = b.view(1, -1, 1, 1) if not fuse_bias else None
        self.packed = None
        mkldnn = getattr(torch.ops, "mkldnn", None)
        op = getattr(mkldnn, "_convolution_pointwise", None)
        reorder = getattr(mkldnn, "_reorder_convolution_weight", None)
        if op is None or reorder is None or not torch.backends.mkldnn.is_available():
            return
        g = schema.NUM_FINGERS
        try:
            with torch.inference_mode():
                packed = reorder(self.w, self.pad, [1, 1], [1, 1], g, list(probe.shape))
                x = torch.randn(probe.shape).to(probe.dtype).contiguous(memory_format=torch.channels_last)
                got = self._fused(op, packed, x)
                ref = self._plain(x)
                if got.shape == ref.shape and torch.allclose(got.float(), ref.float(), atol=0.05, rtol=0.02):
                    self.op, self.packed = op, packed
        except (RuntimeError, NotImplementedError):
            pass

    def _fused(self, op, packed, x: torch.Tensor) -> torch.Tensor:
        if self.bias is None:
            return op(x, packed, self.b, self.pad, [1, 1], [1, 1], schema.NUM_FINGERS, "relu", [], "")
        return op(x, packed, None, self.pad, [1, 1], [1, 1], schema.NUM_FINGERS, "none", [], "").add_(
            self.bias).relu_()

    def _plain(self, x: torch.Tensor) -> torch.Tensor:
        if self.bias is None:
            return F.conv2d(x, self.w, self.b, padding=self.pad, groups=schema.NUM_FINGERS).relu_()
        return F.conv2d(x, self.w, None, padding=self.pad, groups=schema.NUM_FINGERS).add_(self.bias).relu_()

    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        if self.packed is None:
            return self._plain(x)
        return self._fused(self.op, self.packed, x)


class StreamingEstimator:
    """Incremental inference of a :class:`TactileEstimator` at the control rate.

    Parameters
    ----------
    model
        The estimator (any variant); its weights are copied (folded) at construction, so later changes to
        the model are not seen.
    smoother
        Pass each finger's slip magnitude ``m`` through the 4-stage causal smoother of
        :class:`vibeact.tactile.TactileStream` (``dense+smoother``'s first stage); ``b`` and ``e`` unchanged.
    control_hz
        Step rate (sets the smoother's window lengths and EMA factor).
    threshold
        Decision threshold of slip presence and onset.
    incremental
        False: recompute every column at every step (same numbers; for tests and benchmarks).
    precision
        ``"auto"`` (bfloat16 matmuls where the CPU has native bf16, else float32), ``"float32"``, ``"bfloat16"``.
    left_edge
        ``"batch"``: the window's left edge as the batch model pads it (see the module docstring);
        ``"stream"``: real older audio there (cheaper, further from the batch model).

    ``step()`` also leaves the unthresholded outputs of the step in ``last_output`` (``onset_prob``,
    ``slip_prob``, ``magnitude`` [m/s], (4,) each, finger order).
    """

    def __init__(self, model: TactileEstimator, *, smoother: bool = False, control_hz: float = schema.CONTROL_HZ,
                 threshold: float = 0.5, incremental: bool = True, precision: str = "auto",
                 left_edge: str = "batch") -> None:
        if left_edge not in LEFT_EDGES:
            raise ValueError(f"left_edge {left_edge!r}: expected one of {LEFT_EDGES}")
        self.left_edge = left_edge
        if precision not in PRECISIONS:
            raise ValueError(f"precision {precision!r}: expected one of {PRECISIONS}")
        if precision == "auto":
            precision = "bfloat16" if bf16_matmul_is_fast() else "float32"
        self.precision = precision
        self.mm_dtype = torch.bfloat16 if precision == "bfloat16" else torch.float32
        self.smoother, self.control_hz, self.threshold, self.incremental = smoother, control_hz, threshold, incremental
        cfg = model.feature_config
        self.config = cfg
        self.window = cfg.window_samples
        self.hop, self.n_fft = cfg.hop_length, cfg.n_fft
        self.frames = cfg.frames  # 19
        #: the batch window's last frame is centred this many samples before its end (384)
        self.end_offset = self.window - (self.frames - 1) * self.hop
        self.ring_len = self.window + self.hop
        #: frames at a window's left edge that the batch transform reflect-pads (centre < n_fft / 2)
        self.left_reflect = -(-(self.n_fft // 2) // self.hop)
        #: left-edge frame j, reflected about the first frame's centre c, reads samples c + |j hop + t| (t from
        #: -n_fft/2): the first left_split[j] of them mirrored (c + L, ..., c + 1), then c, c + 1, ...
        self.left_split = [max(0, self.n_fft // 2 - j * self.hop) for j in range(self.left_reflect)]
        self.m_max = model.m_max
        #: the first grid frame that contains a stream sample (earlier ones are frames of silence)
        self.first_frame = -((self.n_fft // 2 - 1) // self.hop)
        self._load(model)
        self.reset()

    # ── weights ──
    @torch.no_grad()
    def _load(self, model: TactileEstimator) -> None:
        was_training = model.training
        model.eval()
        feats = model.features
        cfg = model.feature_config
        mel = feats.logmel.mel
        self.hann = mel.spectrogram.window.detach().clone().float()  # (n_fft,)
        self.hann_np = self.hann.numpy()
        fb = mel.mel_scale.fb.detach().clone().float()  # (n_freqs, n_mels)
        # power @ fb as (re^2, im^2 interleaved) @ fb2
        self.fb2 = fb.repeat_interleave(2, dim=0).contiguous()
        self.mel_blocks = _mel_blocks(fb)
        #: (first interleaved row, rows, filterbank block) per block of mel filters: the filterbank is banded, so
        #: three matmuls over each block's bin range do about a third of the dense matmul's work
        self.fb2_blocks = [(2 * k0, 2 * (k1 - k0), self.fb2[2 * k0:2 * k1, f0:f1].contiguous())
                           for k0, k1, f0, f1 in self.mel_blocks]
        mel_mean = feats.logmel_mean.detach().clone().view(1, -1, 1)  # (1, 8, 1)
        mel_std = feats.logmel_std.detach().clone().view(1, -1, 1)
        # gated normalised dB = log10(power) * mel_scale + mel_shift: the microphone gates scale the normalised
        # spectrograms before the encoder, so they fold into the affine map
        gates = model.gates().detach().clone().view(1, -1, 1)
        self.mel_scale = 10.0 / mel_std * gates
        self.mel_shift = (-10.0 * math.log10(max(cfg.amin, cfg.ref)) - mel_mean) / mel_std * gates
        self.amp_mean = feats.amplitude_mean.detach().numpy().astype(np.float64)
        self.amp_std = feats.amplitude_std.detach().numpy().astype(np.float64)
        n = cfg.window_samples
        freqs = torch.fft.rfftfreq(n, d=1.0 / cfg.sample_rate)
        # Parseval over the band above high_band_hz: 2 |X_k|^2 / n^2 for its bins k >= high_bin, the Nyquist bin
        # (n even) once
        self.high_bin = int(torch.nonzero(freqs > cfg.high_band_hz)[0]) if freqs[-1] > cfg.high_band_hz else len(freqs)
        self.nyquist_once = n % 2 == 0 and freqs[-1] > cfg.high_band_hz
        self.parseval = 1.0 / (n * n)
        self.recent_n = min(cfg.recent_samples, n)
        self.db_ref = 10.0 * math.log10(max(cfg.amin, cfg.ref))
        encs = [model.finger_modules(i)[0] for i in range(schema.NUM_FINGERS)]
        heads = [model.finger_modules(i)[1] for i in range(schema.NUM_FINGERS)]
        arch = model.architecture
        if arch.conv_kernel != 3 or arch.temporal_kernel % 2 != 1:
            raise ValueError("streaming needs 3x3 conv kernels and odd temporal kernels")
        # conv blocks and temporal convs as grouped convolutions over the four fingers (groups = fingers)
        dt = self.mm_dtype
        self.mels_left = cfg.n_mels // 2 ** len(arch.conv_channels)  # mel columns after the conv blocks (8)
        self.n_mel_convs = len(arch.conv_channels)
        self.conv_w, self.conv_b = [], []
        for j in range(len(arch.conv_channels)):
            folded = [_fold_bn(enc.conv[j][0].weight, enc.conv[j][0].bias, enc.conv[j][1]) for enc in encs]
            self.conv_w.append(torch.cat([f[0] for f in folded]).to(dt))
            self.conv_b.append(torch.cat([f[1] for f in folded]).to(dt))
        self.temporal_kernel = arch.temporal_kernel
        for j in range(len(arch.temporal_channels)):
            folded = [_fold_bn(enc.temporal[j][0].weight, enc.temporal[j][0].bias, enc.temporal[j][1])
                      for enc in encs]
            # temporal convs as (k, 1) convs over (M, G*C, T, 1); the first one also takes the mean over the
            # last conv block's mel columns (which _layer sums)
            scale = 1.0 / self.mels_left if j == 0 else 1.0
            self.conv_w.append((torch.cat([f[0] for f in folded]) * scale).unsqueeze(-1).to(dt))
            self.conv_b.append(torch.cat([f[1] for f in folded]).to(dt))
        st = lambda get: torch.stack([get(h) for h in heads]).detach().numpy().astype(np.float32)  # noqa: E731
        sc = [e.attention.score for e in encs]
        self.att_w = np.stack([a.weight.detach().numpy().reshape(1, -1, 1) for a in sc]).astype(np.float32)  # (G,1,C,1)
        self.att_b = np.stack([a.bias.detach().numpy().reshape(1, 1) for a in sc]).astype(np.float32)  # (G, 1, 1)
        self.fus_w = st(lambda h: h.fusion[0].weight.t())  # (G, 256, 128)
        self.fus_b = st(lambda h: h.fusion[0].bias.view(1, -1))
        # onset and slip logits in one matmul: (G, 128, 2)
        self.cls_w = st(lambda h: torch.cat([h.onset.weight, h.slip.weight]).t())
        self.cls_b = st(lambda h: torch.cat([h.onset.bias, h.slip.bias]).view(1, -1))
        # the magnitude head (136 → 1, mm/s) with the unit conversion to m/s folded in
        self.mag_w = st(lambda h: h.magnitude.weight.t() * MAGNITUDE_UNIT)  # (G, 136, 1)
        self.mag_b = st(lambda h: h.magnitude.bias.view(1, -1) * MAGNITUDE_UNIT)
        # receptive field bookkeeping: cumulative right halo per layer output, and buffer lengths
        halos = [1] * len(arch.conv_channels) + [arch.temporal_kernel // 2] * len(arch.temporal_channels)
        self.halo = halos
        self.reach = list(np.cumsum(halos))  # columns of layer l depending on the right-edge padding
        total = int(self.reach[-1])
        self.context = total  # 7 extra frames of left context
        self.n_in = self.frames + total  # 26 input frames
        # buffer length of layer l's output: 19 + halos of the layers above it
        self.lengths = [self.frames + total - int(r) for r in self.reach]
        #: window columns of each layer's output that the batch model's left edge (reflect + zero padding) touches
        self.left_cols = [self.left_reflect + int(r) for r in self.reach]
        # every layer's input as channels-last (M, G*Cin, T, F) (F = 1 for the temporal convs), its right-edge
        # zero padding, and the convs with their weights packed for that input
        g, m, n_conv = schema.NUM_FINGERS, schema.MICS_PER_FINGER, len(arch.conv_channels)
        fs = [cfg.n_mels // 2 ** j for j in range(n_conv)] + [1] * len(arch.temporal_channels)
        cl = torch.channels_last
        self._zeros = [torch.zeros(m, w.shape[1] * g, h, f, dtype=w.dtype).contiguous(memory_format=cl)
                       for w, h, f in zip(self.conv_w, halos, fs, strict=True)]
        self.convs = [_Conv(w, b, 1 if li < n_conv else 0, torch.zeros(m, w.shape[1] * g, 20, f, dtype=w.dtype),
                            fuse_bias=li < n_conv)
                      for li, (w, b, f) in enumerate(zip(self.conv_w, self.conv_b, fs, strict=True))]
        model.train(was_training)

    # ── state ──
    def reset(self) -> None:
        """Forget all audio (start of an episode): the stream restarts at sample 0 with silence before it."""
        n_mic = schema.NUM_MICROPHONES
        # audio as a linear buffer: the last ring_len samples end at self.end (zeros before the stream start),
        # room after it for pushes and the reflected tail of the tentative frames; compacted when full
        self.buf = np.zeros((4 * self.ring_len + self.n_fft, n_mic), dtype=np.float32)
        self._buf_t = torch.from_numpy(self.buf)
        self.end = self.ring_len
        self.samples = 0  # samples received since reset
        self.next_final = self.first_frame  # next grid frame index not yet finalised
        # normalised log-mel frames on the grid, frame k in row k - hist_base: final ones below next_final, the
        # tentative ones of the last step above; silence before the stream start
        self.hist = self.silence().expand(256, -1, -1).clone()
        self.hist_base = self.first_frame - self.n_in - 4
        self.buffers: list[torch.Tensor] | None = None
        self._stores: list[torch.Tensor | None] = [None] * len(self.lengths)
        self._starts = [0] * len(self.lengths)
        self.last_frame: int | None = None  # newest grid frame of the previous step
        self.last_final: int = -1  # newest final frame at the previous step
        self._smooth = tactile.SlipSmoother(self.control_hz) if self.smoother else None
        self.last_output: dict[str, np.ndarray] | None = None

    # ── audio in ──
    def _recent(self, n: int) -> np.ndarray:
        """The last ``n`` (<= ring_len) samples, oldest first, (n, 8) (a view)."""
        return self.buf[self.end - n:self.end]

    def push(self, block) -> None:
        """Append audio ``(n, 8)`` float32 (any ``n``, also 0). Log-mel frames whose support would leave the ring
        buffer are computed here; in steady operation they are computed at the next ``step``."""
        block = np.asarray(block, dtype=np.float32)
        if block.ndim != 2 or block.shape[1] != schema.NUM_MICROPHONES:
            raise ValueError(f"audio block: expected shape (n, {schema.NUM_MICROPHONES}), got {block.shape}")
        half = self.n_fft // 2
        start = 0
        while start < len(block):
            # samples after which the oldest pending frame's support would leave the ring
            limit = self.next_final * self.hop - half + self.ring_len
            if self.samples >= limit:
                self._finalise()
                continue
            take = min(len(block) - start, limit - self.samples)
            if self.end + take + half > len(self.buf):  # compact: keep the last ring_len samples
                self.buf[:self.ring_len] = self.buf[self.end - self.ring_len:self.end]
                self.end = self.ring_len
            self.buf[self.end:self.end + take] = block[start:start + take]
            self.end += take
            self.samples += take
            start += take

    def _ready(self) -> int:
        """One past the newest grid frame whose whole support has arrived."""
        return (self.samples - self.n_fft // 2) // self.hop + 1

    def _windowed(self, first: int, n: int, left_first: int | None) -> torch.Tensor:
        """Hann-windowed raw frames (n [+ 2], 8, n_fft): grid frames ``first .. first + n - 1`` (beyond the last
        sample torch's reflect padding, before the stream start zeros), then with ``left_first`` the window's
        first two frames (grid frames ``left_first``, ``left_first + 1``) reflect-padded about the centre of the
        first, as the batch transform pads a window's left edge."""
        half = self.n_fft // 2
        origin = self.end - self.samples  # buffer row of absolute sample 0
        n_left = 0 if left_first is None else self.left_reflect
        out = torch.empty(n + n_left, schema.NUM_MICROPHONES, self.n_fft)
        if n:
            if (first + n - 1) * self.hop + half > self.samples:  # reflect about the last sample
                self.buf[self.end:self.end + half] = self.buf[self.end - half - 1:self.end - 1][::-1]
            i0 = origin + first * self.hop - half
            frames = self._buf_t.as_strided((n, schema.NUM_MICROPHONES, self.n_fft),
                                            (self.hop * schema.NUM_MICROPHONES, 1, schema.NUM_MICROPHONES),
                                            i0 * schema.NUM_MICROPHONES)
            torch.mul(frames, self.hann, out=out[:n])
        if n_left:  # reflected frames from two slices each (cheaper than an index gather)
            c = origin + left_first * self.hop
            out_np, hann = out.numpy(), self.hann_np
            for j, split in enumerate(self.left_split):
                if split:
                    np.multiply(self.buf[c + split:c:-1].T, hann[:split], out=out_np[n + j, :, :split])
                np.multiply(self.buf[c:c + self.n_fft - split].T, hann[split:], out=out_np[n + j, :, split:])
        return out

    def _logmel(self, frames: torch.Tensor) -> torch.Tensor:
        """(n, 8, n_fft) windowed frames → normalised log-mel (n, 8, n_mels)."""
        spec = torch.view_as_real(torch.fft.rfft(frames, dim=-1)).square_()  # (n, 8, n_freqs, 2)
        flat = spec.view(-1, spec.shape[-2] * 2)
        mel = torch.cat([torch.mm(flat.narrow(1, k0, k), fb) for k0, k, fb in self.fb2_blocks], dim=1)
        mel = mel.clamp_(min=self.config.amin).log10_()
        return torch.addcmul(self.mel_shift, mel.view(len(frames), schema.NUM_MICROPHONES, -1), self.mel_scale)

    def _finalise(self, tentative_to: int | None = None, left_first: int | None = None) -> torch.Tensor | None:
        """Compute the pending final frames and, in the same call, the tentative ones up to ``tentative_to``
        (all into ``hist``) and the window's two left-edge frames of ``left_first`` (returned, (2, 8, n_mels))."""
        ready = self._ready()
        stop = max(ready, tentative_to + 1) if tentative_to is not None else ready
        first = self.next_final
        n = max(0, stop - first)
        if n == 0 and left_first is None:
            return None
        if n and stop - self.hist_base > len(self.hist):  # compact: keep the frames a step can still need
            keep = first - self.n_in - 2 - self.hist_base
            if stop - (first - self.n_in - 2) > len(self.hist):
                self.hist = torch.cat([self.hist, self.hist.new_empty(self.hist.shape)])
            kept = self.hist[keep:first - self.hist_base].clone()
            self.hist[:len(kept)] = kept
            self.hist_base += keep
        mel = self._logmel(self._windowed(first, n, left_first))
        if n:
            self.hist[first - self.hist_base:stop - self.hist_base] = mel[:n]
        self.next_final = max(self.next_final, ready)
        return mel[n:] if left_first is not None else None

    def silence(self) -> torch.Tensor:
        """Normalised log-mel of a frame of zeros (8, n_mels)."""
        return self._logmel(torch.zeros(1, schema.NUM_MICROPHONES, self.n_fft))[0]

    # ── network ──
    def _layer(self, li: int, x: torch.Tensor) -> torch.Tensor:
        """Layer ``li`` (BN folded, ReLU) on channels-last input columns (M, G*Cin, R+2h, F) whose last h columns
        are the right-edge zero padding → its R output columns (M, G*Cout, R, F'), channels-last: the conv
        blocks max-pool over mels (1, 2), the last one then sums over the remaining mels (F' = 1; the 1/F is
        folded into the next weights)."""
        y = self.convs[li](x)
        n_conv = self.n_mel_convs
        if li < n_conv - 1:  # frequency max-pool (1, 2): the max of the even and odd mel columns
            return torch.maximum(y[..., 0::2], y[..., 1::2])
        if li == n_conv - 1:
            yv = y.permute(0, 2, 3, 1)  # (M, R, F, G*C), contiguous
            z = torch.maximum(yv[:, :, 0::2], yv[:, :, 1::2]).sum(2)  # (M, R, G*C)
            return z.unsqueeze(2).permute(0, 3, 1, 2)  # (M, G*C, R, 1), channels-last
        return y

    def _run(self, inputs: torch.Tensor, shift: int, changed: int,
             left_mel: torch.Tensor | None = None) -> tuple[list[torch.Tensor], torch.Tensor | None]:
        """Update the layer buffers for input frames (26, 8, n_mels); the grid moved by ``shift`` frames since
        the previous step and its last ``changed`` frames are new or differ from the previous step.

        With ``left_mel`` (the window's reflect-padded first frames) also the last layer's first columns of the
        19-frame window as the batch model computes them (zero padding left of every layer), from the cached
        columns to their right. Both edges go through one conv call per layer: ``[0, left, 0, right, 0]``
        along time, the outputs that straddle the two parts dropped."""
        g, m = schema.NUM_FINGERS, schema.MICS_PER_FINGER
        cl = torch.channels_last
        full = self.buffers is None or changed >= self.n_in
        # (T, 8, F) → (M, G, T, F): the two microphones of a finger are the batch, fingers the conv groups
        r0 = self.lengths[0] if full else min(self.lengths[0], changed + int(self.reach[0]))
        h0 = self.halo[0]
        src0 = inputs.narrow(0, self.n_in - (r0 + h0), r0 + h0)
        parts = [src0]
        if left_mel is not None:
            a0 = self.left_cols[0] + h0
            ext = inputs.narrow(0, self.n_in - self.frames + len(left_mel), a0 - len(left_mel))
            parts = [left_mel, ext, src0]
        x0 = torch.cat(parts).view(-1, g, m, inputs.shape[-1]).permute(2, 1, 0, 3).to(self.mm_dtype, memory_format=cl)
        left = None
        if left_mel is not None:
            left = x0.narrow(2, 0, a0)
        prev = x0.narrow(2, x0.shape[2] - (r0 + h0), r0 + h0)  # only its last r0 + h0 columns are read
        new_buffers = []
        for li, length in enumerate(self.lengths):
            h = self.halo[li]
            tdim = odim = 2  # time axis of this layer's input and output
            # the output columns that see a changed input frame or the right-edge zero padding
            r = length if full else min(length, changed + int(self.reach[li]))
            # output column i needs input columns i-h..i+h; beyond the newest frame they are zeros
            src = prev.narrow(tdim, prev.shape[tdim] - (r + h), r + h)
            zeros = self._zeros[li]
            if left is None:
                y = self._layer(li, torch.cat([src, zeros], dim=tdim))
            else:
                a = self.left_cols[li]
                need, have = a + h, left.shape[tdim]
                parts = [zeros, left.narrow(tdim, 0, min(need, have))]
                if have < need:  # right of the previous layer's edge columns: the cached (batch-equal) ones
                    off = prev.shape[tdim] - self.frames
                    parts.append(prev.narrow(tdim, off + have, need - have))
                both = self._layer(li, torch.cat(parts + [src, zeros], dim=tdim))
                left = both.narrow(odim, 0, a)
                y = both.narrow(odim, a + 2 * h, r)
            # the layer's columns live in a longer store: the unchanged ones of the previous step stay where they
            # are (the view moves by `shift`), the r new ones are written after them
            store = self._stores[li]
            if store is None or store.shape[odim] < 2 * length or store.dtype != y.dtype:
                shape = list(y.shape)
                shape[odim] = 4 * length
                store = self._stores[li] = y.new_empty(shape).contiguous(memory_format=cl)
            start = self._starts[li] + shift if r < length else 0
            if start + length > store.shape[odim]:  # compact
                store.narrow(odim, 0, length - r).copy_(store.narrow(odim, start, length - r))
                start = 0
            store.narrow(odim, start + length - r, r).copy_(y)
            self._starts[li] = start
            y = store.narrow(odim, start, length)
            new_buffers.append(y)
            prev = y
        return new_buffers, left

    def _network(self, inputs: torch.Tensor, shift: int, changed: int,
                 left_mel: torch.Tensor | None = None) -> dict[str, np.ndarray]:
        buffers, left = self._run(inputs, shift, changed, left_mel)
        self.buffers = buffers
        seq = buffers[-1]  # (M, G*C, 19, 1), channels-last
        if left is not None:
            seq = torch.cat([left, seq[:, :, left.shape[2]:]], dim=2)
        # attention pooling and heads: a few small matmuls, cheaper in numpy than as torch ops
        g, m = schema.NUM_FINGERS, schema.MICS_PER_FINGER
        seq = seq.permute(0, 2, 3, 1).float().numpy().reshape(m, self.frames, g, -1).transpose(2, 0, 1, 3)  # (G,M,T,C)
        score = (seq @ self.att_w)[..., 0] + self.att_b  # (G, M, 19)
        w = np.exp(score - score.max(-1, keepdims=True))
        w /= w.sum(-1, keepdims=True)
        emb = (w[:, :, None, :] @ seq)[:, :, 0]  # (G, M, C)
        hfeat = np.maximum(emb.reshape(len(emb), 1, -1) @ self.fus_w + self.fus_b, 0.0)  # (G, 1, 128)
        logits = (hfeat @ self.cls_w + self.cls_b).reshape(-1, 2)
        amp = self._amp.reshape(schema.NUM_FINGERS, 1, -1)
        mag = (np.concatenate([hfeat, amp], axis=-1) @ self.mag_w + self.mag_b).reshape(-1)
        return {"onset_prob": 1.0 / (1.0 + np.exp(-logits[:, 0])), "slip_prob": 1.0 / (1.0 + np.exp(-logits[:, 1])),
                "magnitude": mag}

    def _amplitude(self) -> np.ndarray:
        """Normalised amplitude scalars (8, 4) of the last 200 ms: the arithmetic of
        :func:`vibeact.audio.features.amplitude_scalars` (tested equal), with its constant parts precomputed."""
        x = np.ascontiguousarray(self.buf[self.end - self.window:self.end].T)  # (8, window)
        power = x * x
        # scipy's pocketfft where available: the same transform in about half of torch's time at length 9600
        spec = _rfft(x) if _rfft is not None else torch.fft.rfft(torch.from_numpy(x)).numpy()
        band = spec[:, self.high_bin:].view(np.float32)  # (8, 2 * bins): re, im interleaved
        high = np.einsum("ij,ij->i", band, band) * 2.0
        if self.nyquist_once:
            high -= np.square(band[:, -2:]).sum(-1)
        high *= self.parseval
        p = np.stack([power.mean(-1), power[:, -self.recent_n:].mean(-1), power.max(-1), high], axis=-1)
        db = 10.0 * np.log10(np.maximum(p, self.config.amin)) - self.db_ref
        return ((db - self.amp_mean) / self.amp_std).astype(np.float32)

    # ── control step ──
    @torch.inference_mode()
    def step(self) -> np.ndarray:
        """The tactile vector (12,) of the audio received so far (schema.TACTILE_NAMES layout)."""
        s = self.samples
        newest = (s - self.end_offset) // self.hop  # newest grid frame: centre <= s - 384
        first = newest - self.n_in + 1
        left_first = newest - self.frames + 1 if self.left_edge == "batch" else None
        # pending final frames, the tentative ones and the left-edge ones in one log-mel call
        left = self._finalise(tentative_to=newest, left_first=left_first)
        self._amp = self._amplitude()
        inputs = self.hist[first - self.hist_base:newest + 1 - self.hist_base]  # (26, 8, n_mels)
        if self.last_frame is None or not self.incremental:
            shift, changed = 0, self.n_in
            self.buffers = None
        else:
            shift = newest - self.last_frame
            # columns that changed: frames newer than the previous step's newest final frame
            changed = min(self.n_in, newest - self.last_final)
        out = self._network(inputs, shift, changed, left)
        self.last_frame, self.last_final = newest, self.next_final - 1
        onset = out["onset_prob"].astype(np.float64)
        slip = out["slip_prob"].astype(np.float64)
        speed = out["magnitude"].astype(np.float64)
        b = (slip > self.threshold).astype(np.float64)
        e = (onset > self.threshold).astype(np.float64)
        m = b * np.clip(speed, 0.0, self.m_max)
        if self._smooth is not None:
            m = self._smooth.step(m)
        self.last_output = {"onset_prob": onset, "slip_prob": slip, "magnitude": speed}
        return np.stack([b, m, e], axis=-1).reshape(schema.TACTILE_DIM)
