"""Streaming tactile estimation: audio blocks in, one 12-D tactile vector per control step out.

:class:`StreamingEstimator` wraps a trained :class:`~vibeact.estimator.model.TactileEstimator`. Audio arrives in
blocks of any length (``push``); at every control step ``step`` returns the tactile vector of the last 200 ms
(schema.TACTILE_NAMES layout, ``[b, m, e]`` per finger, threshold 0.5), optionally with the slip magnitude
passed through :mod:`vibeact.tactile`'s 4-stage causal smoother.

How it stays cheap
------------------
A batch forward recomputes 19 STFT frames and all 19 time columns of every layer each step, although only
one or two STFT frames (hop 512 = 10.7 ms, step 15 ms) are new. Here

* log-mel frames live on a **fixed hop grid of the absolute sample clock** (frame ``k`` centred on stream
  sample ``512 k``; samples before the stream start are zeros, like the training pad). A frame is computed
  once its 2048-sample support has arrived ("final"; at the next ``step``, or in ``push`` when a large block
  would push its samples out of the ring buffer). The newest frames, whose support reaches past the last
  sample, are recomputed at each step with torchaudio's reflect padding about the last sample, exactly as the
  batch transform pads a window's right edge ("tentative"). A step uses the 19 grid frames whose centres are
  ``<= s - 384`` (``s`` = samples received): the batch window ending at ``s`` has its last frame there.
* every layer's time columns are cached as **left-valid, right-zero-padded** convolutions over the last 26
  grid frames (19 + the 7 frames of left context of the three 3×3 convs and the two k5 temporal convs). A
  column is recomputed only while a frame it depends on is tentative or new, or while it is within reach of
  the right-edge zero padding (1, 2, 3, 5, 7 columns for the five layers): about 4–7 of the 19 columns of
  each expensive layer per step.
* ``left_edge="batch"`` (default) also recomputes, each step, the window's left-edge columns the way the
  batch model sees them (first two frames reflect-padded about the window start, zero padding left of every
  layer: 3, 4, 5, 7, 9 columns), from the cached columns to their right, in the same conv call as the right
  edge. ``left_edge="stream"`` skips that (the first ~9 columns then see real older audio instead of the
  batch padding): about a third faster, but further from what the model was trained on.
* eval BatchNorm is folded into the convs, dropout is gone; the four fingers' subnetworks run as one
  grouped conv (groups = fingers, the two microphones as the batch) per conv block and one ``bmm`` (strided
  im2col view) per temporal conv; matmuls in bfloat16 where the CPU has native bf16 (AMX / AVX512-BF16,
  ``precision="auto"``), otherwise float32. Attention pooling, gates and heads are small batched matmuls.
  The ring buffer holds the last 200 ms plus one hop (the left-edge frames may start up to 511 samples
  before the 200 ms window).

Agreement with the batch model (the stated bound)
-------------------------------------------------
With ``left_edge="batch"`` the stream *is* the batch model on steps where ``s - 9600`` is a multiple of 512
(the two frame grids coincide): every output within :data:`ALIGNED_TOLERANCE` (float32: 1e-3, measured ~2e-5;
bfloat16: 0.1, measured 0.044 on the test model, the bf16 matmul rounding). On other steps the frame grid is
up to 511 samples (10.7 ms, less than one control step) earlier than the batch window's, and the outputs
differ as much as the batch model's own output changes over such a shift. :data:`PROB_BOUND` states, and the
tests enforce, the distribution of |p_stream - p_batch| over all steps of a stream for slip and onset
probabilities: median <= 0.03, 95th percentile <= 0.15, max <= 0.5, identical decisions on >= 93 % of (step,
finger) pairs — measured on a random model with non-trivial BatchNorm statistics, fitted feature statistics
and heads rescaled so probabilities spread over (0, 1): median 0.01/0.01, p95 0.09/0.10, max 0.17/0.38,
agreement 97.7/96.8 % (slip/onset, float32); over the same audio the batch model itself moves by a median
0.034 and at most 0.31 per control step. The bound is not a guarantee for every trained model (sharply
impulse-driven outputs such as onset move most with the grid phase). Block sizes given to ``push`` do not
change the results beyond float32 rounding (~1e-6).
"""

from __future__ import annotations

import math

import numpy as np
import torch
import torch.nn.functional as F

from vibeact import schema, tactile
from vibeact.estimator.model import TactileEstimator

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
        offsets = np.arange(self.left_reflect)[:, None] * self.hop + np.arange(-self.n_fft // 2, self.n_fft // 2)
        self.left_offsets = np.abs(offsets)  # reflection about the first frame's centre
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
        self.fb = mel.mel_scale.fb.detach().clone().float()  # (n_freqs, n_mels)
        self.mel_mean = feats.logmel_mean.detach().clone().view(-1, 1)  # (8, 1)
        self.mel_std = feats.logmel_std.detach().clone().view(-1, 1)
        self.amp_mean = feats.amplitude_mean.detach().clone()
        self.amp_std = feats.amplitude_std.detach().clone()
        n = cfg.window_samples
        freqs = torch.fft.rfftfreq(n, d=1.0 / cfg.sample_rate)
        weight = torch.where(freqs > cfg.high_band_hz, 2.0, 0.0)
        if n % 2 == 0 and freqs[-1] > cfg.high_band_hz:
            weight[-1] = 1.0
        # Parseval weights of the band above high_band_hz, for interleaved (re, im) spectra
        self.high_weight = (weight / (n * n)).repeat_interleave(2)
        self.recent_n = min(cfg.recent_samples, n)
        self.db_ref = 10.0 * math.log10(max(cfg.amin, cfg.ref))
        self.gates = model.gates().detach().clone().view(schema.NUM_FINGERS, schema.MICS_PER_FINGER, 1)
        encs = [model.finger_modules(i)[0] for i in range(schema.NUM_FINGERS)]
        heads = [model.finger_modules(i)[1] for i in range(schema.NUM_FINGERS)]
        arch = model.architecture
        if arch.conv_kernel != 3 or arch.temporal_kernel % 2 != 1:
            raise ValueError("streaming needs 3x3 conv kernels and odd temporal kernels")
        # conv blocks and temporal convs as grouped convolutions over the four fingers (groups = fingers)
        dt = self.mm_dtype
        self.conv_w, self.conv_b = [], []
        for j in range(len(arch.conv_channels)):
            folded = [_fold_bn(enc.conv[j][0].weight, enc.conv[j][0].bias, enc.conv[j][1]) for enc in encs]
            w = torch.cat([f[0] for f in folded]).to(dt)
            if dt == torch.bfloat16:
                w = w.contiguous(memory_format=torch.channels_last)
            self.conv_w.append(w)
            self.conv_b.append(torch.cat([f[1] for f in folded]).to(dt))
        self.temp_w, self.temp_b = [], []
        self.temporal_kernel = arch.temporal_kernel
        for j in range(len(arch.temporal_channels)):
            folded = [_fold_bn(enc.temporal[3 * j].weight, enc.temporal[3 * j].bias, enc.temporal[3 * j + 1])
                      for enc in encs]
            # im2col weights (G, k Cin, Cout) in (dt, cin) order
            self.temp_w.append(torch.stack([f[0].permute(2, 1, 0).reshape(-1, f[0].shape[0]) for f in folded])
                               .to(dt).contiguous())
            self.temp_b.append(torch.stack([f[1] for f in folded]).to(dt).view(len(encs), 1, 1, -1))
        self.att_w = torch.stack([e.attention.score.weight.view(-1, 1) for e in encs]).clone()  # (G, C, 1)
        self.att_b = torch.stack([e.attention.score.bias.view(1, 1) for e in encs]).clone()
        st = lambda get: torch.stack([get(h) for h in heads]).detach().clone()  # noqa: E731
        self.fus_w = st(lambda h: h.fusion[0].weight.t())  # (G, 256, 128)
        self.fus_b = st(lambda h: h.fusion[0].bias.view(1, -1))
        # onset and slip logits in one matmul: (G, 128, 2)
        self.cls_w = st(lambda h: torch.cat([h.onset.weight, h.slip.weight]).t())
        self.cls_b = st(lambda h: torch.cat([h.onset.bias, h.slip.bias]).view(1, -1))
        self.mag1_w = st(lambda h: h.magnitude[0].weight.t())
        self.mag1_b = st(lambda h: h.magnitude[0].bias.view(1, -1))
        self.mag2_w = st(lambda h: h.magnitude[2].weight.t())
        self.mag2_b = st(lambda h: h.magnitude[2].bias.view(1, -1))
        self.magnitude_scale = heads[0].magnitude_scale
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
        model.train(was_training)

    # ── state ──
    def reset(self) -> None:
        """Forget all audio (start of an episode): the stream restarts at sample 0 with silence before it."""
        n_mic = schema.NUM_MICROPHONES
        # the last 200 ms (+ one hop for the batch-style left edge), written circularly at self.pos
        self.ring = np.zeros((self.ring_len, n_mic), dtype=np.float32)
        self.pos = 0  # write position in the ring
        self.samples = 0  # samples received since reset
        self.next_final = self.first_frame  # next grid frame index not yet finalised
        # final log-mel frames (normalised), keyed by frame index k; frames k < 0 are silence
        self.frame_store: dict[int, torch.Tensor] = {}
        self._silence: torch.Tensor | None = None
        self.buffers: list[torch.Tensor] | None = None
        self.last_frame: int | None = None  # newest grid frame of the previous step
        self.last_final: int = -1  # newest final frame at the previous step
        self._smooth = tactile.SlipSmoother(self.control_hz) if self.smoother else None
        self.last_output: dict[str, np.ndarray] | None = None

    # ── audio in ──
    def _recent(self, n: int) -> np.ndarray:
        """The last ``n`` (<= window) samples, oldest first, (n, 8)."""
        start = self.pos - n
        if n == 0:
            return self.ring[:0]
        if start >= 0:
            return self.ring[start:self.pos]
        return np.concatenate([self.ring[start:], self.ring[:self.pos]])

    def push(self, block) -> None:
        """Append audio ``(n, 8)`` float32 (any ``n``, also 0). Log-mel frames whose support would leave the ring
        buffer are computed here; in steady operation they are computed at the next ``step``."""
        block = np.asarray(block, dtype=np.float32)
        if block.ndim != 2 or block.shape[1] != schema.NUM_MICROPHONES:
            raise ValueError(f"audio block: expected shape (n, {schema.NUM_MICROPHONES}), got {block.shape}")
        half = self.n_fft // 2
        start = 0
        while start < len(block):
            # samples after which the oldest pending frame's support would leave the 200 ms ring
            limit = self.next_final * self.hop - half + self.ring_len
            if self.samples >= limit:
                self._finalise()
                continue
            take = min(len(block) - start, limit - self.samples)
            chunk = block[start:start + take]
            first = min(take, self.ring_len - self.pos)
            self.ring[self.pos:self.pos + first] = chunk[:first]
            self.ring[:take - first] = chunk[first:]
            self.pos = (self.pos + take) % self.ring_len
            self.samples += take
            start += take

    def _ready(self) -> int:
        """One past the newest grid frame whose whole support has arrived."""
        return (self.samples - self.n_fft // 2) // self.hop + 1

    def _frame_audio(self, ks: range) -> torch.Tensor:
        """(n, 8, n_fft) frames ``ks`` (consecutive grid indices); beyond the last sample torch's reflect
        padding, before the stream start zeros (the ring starts zeroed)."""
        half, s = self.n_fft // 2, self.samples
        recent = self._recent(self.ring_len)  # absolute samples [s - ring_len, s)
        ext = np.concatenate([recent, recent[-2:-half - 2:-1]])  # ... then reflected: [s, s + half)
        starts = np.asarray(ks) * self.hop - half - (s - self.ring_len)
        frames = np.lib.stride_tricks.sliding_window_view(ext, self.n_fft, axis=0)[starts]  # (n, 8, n_fft)
        return torch.from_numpy(np.ascontiguousarray(frames))

    def _left_frames(self, first: int) -> torch.Tensor:
        """The window's first two frames (grid frames ``first``, ``first + 1``) reflect-padded about the centre
        of the first, as the batch transform pads a window's left edge: (2, 8, n_fft)."""
        recent = self._recent(self.ring_len)
        idx = first * self.hop + self.left_offsets - (self.samples - self.ring_len)
        return torch.from_numpy(recent[idx]).transpose(1, 2)

    def _logmel(self, frames: torch.Tensor) -> torch.Tensor:
        """(n, 8, n_fft) raw frames → normalised log-mel (n, 8, n_mels)."""
        spec = torch.fft.rfft(frames * self.hann, dim=-1)
        power = spec.real.square() + spec.imag.square()
        mel = power @ self.fb
        db = 10.0 * torch.log10(torch.clamp(mel, min=self.config.amin)) - 10.0 * math.log10(
            max(self.config.amin, self.config.ref))
        return (db - self.mel_mean) / self.mel_std

    def _finalise(self, tentative_to: int | None = None,
                  extra: torch.Tensor | None = None) -> tuple[torch.Tensor | None, torch.Tensor | None]:
        """Compute the pending final frames, and in the same call the tentative ones up to ``tentative_to`` and
        the ``extra`` raw frames (n, 8, n_fft); returns the log-mel of the last two (or None)."""
        ready = self._ready()
        stop = max(ready, tentative_to + 1) if tentative_to is not None else ready
        first = self.next_final
        n = max(0, stop - first)
        if n == 0 and extra is None:
            return None, None
        frames = self._frame_audio(range(first, stop)) if n else None
        if extra is not None:
            frames = extra if frames is None else torch.cat([frames, extra])
        mel = self._logmel(frames)
        for k in range(first, ready):
            self.frame_store[k] = mel[k - first]
        self.next_final = max(self.next_final, ready)
        oldest = self.next_final - self.n_in - 2
        for k in [k for k in self.frame_store if k < oldest]:
            del self.frame_store[k]
        tentative = mel[max(0, ready - first):n] if tentative_to is not None else None
        return tentative, (mel[n:] if extra is not None else None)

    def silence(self) -> torch.Tensor:
        """Normalised log-mel of a frame of zeros (8, n_mels)."""
        if self._silence is None:
            self._silence = self._logmel(torch.zeros(1, schema.NUM_MICROPHONES, self.n_fft))[0].clone()
        return self._silence

    # ── network ──
    def _layer(self, li: int, x: torch.Tensor) -> torch.Tensor:
        """Layer ``li`` on input columns ``x`` whose last h columns are the right-edge zero padding → its R
        output columns. Conv blocks: (M, G*Cin, R+2, F) → (M, G*Cout, R, F/2), the last one mel-pooled and
        returned as (G, R, M, C); temporal convs: (G, R+2h, M, Cin) → (G, R, M, Cout)."""
        g = schema.NUM_FINGERS
        n_conv = len(self.conv_w)
        if li < n_conv:  # grouped conv over the fingers (oneDNN; bf16 uses AMX where present)
            if self.mm_dtype == torch.bfloat16:
                x = x.contiguous(memory_format=torch.channels_last)
            y = F.max_pool2d(F.conv2d(x, self.conv_w[li], self.conv_b[li], padding=(0, 1), groups=g).relu_(),
                             (1, 2))
            if li < n_conv - 1:
                return y
            m, _, r, _ = y.shape
            return y.mean(3).view(m, g, -1, r).permute(1, 3, 0, 2).contiguous()
        # temporal conv: im2col as a strided view of the (G, T, M, C) columns, one bmm for the four fingers
        w, b = self.temp_w[li - n_conv], self.temp_b[li - n_conv]
        k = self.temporal_kernel
        _, t, m, c = x.shape
        r = t - (k - 1)
        x = x.contiguous()
        cols = x.as_strided((g, r, m, k, c), (x.stride(0), m * c, c, m * c, 1)).reshape(g, r * m, k * c)
        return torch.bmm(cols, w).view(g, r, m, -1).add_(b).relu_()

    def _run(self, inputs: torch.Tensor, shift: int, changed: int,
             left_mel: torch.Tensor | None = None) -> tuple[list[torch.Tensor], torch.Tensor | None]:
        """Update the layer buffers for input frames (26, 8, n_mels); the grid moved by ``shift`` frames since
        the previous step and its last ``changed`` frames are new or differ from the previous step.

        With ``left_mel`` (the window's reflect-padded first frames) also the last layer's first columns of the
        19-frame window as the batch model computes them (zero padding left of every layer), from the cached
        columns to their right. Both edges go through one conv call per layer: ``[0, left, 0, right, 0]``
        along time, the outputs that straddle the two parts dropped."""
        g, m = schema.NUM_FINGERS, schema.MICS_PER_FINGER
        # (T, 8, F) → (M, G, T, F): the two microphones of a finger are the batch, fingers the conv groups
        prev = inputs.to(self.mm_dtype).view(self.n_in, g, m, -1).permute(2, 1, 0, 3)
        left = None
        if left_mel is not None:
            left = left_mel.to(self.mm_dtype).view(len(left_mel), g, m, -1).permute(2, 1, 0, 3)
        full = self.buffers is None or changed >= self.n_in
        n_conv = len(self.conv_w)
        new_buffers = []
        for li, length in enumerate(self.lengths):
            h = self.halo[li]
            tdim = 2 if li < n_conv else 1  # time axis of this layer's input
            odim = 2 if li < n_conv - 1 else 1  # time axis of its output
            # the output columns that see a changed input frame or the right-edge zero padding
            r = length if full else min(length, changed + int(self.reach[li]))
            # output column i needs input columns i-h..i+h; beyond the newest frame they are zeros
            src = prev.narrow(tdim, prev.shape[tdim] - (r + h), r + h)
            shape = list(src.shape)
            shape[tdim] = h
            zeros = src.new_zeros(shape)
            if left is None:
                y = self._layer(li, torch.cat([src, zeros], dim=tdim))
            else:
                a = self.left_cols[li]
                need, have = a + h, left.shape[tdim]
                if have < need:  # right of the previous layer's edge columns: the cached (batch-equal) ones
                    off = prev.shape[tdim] - self.frames
                    left = torch.cat([left, prev.narrow(tdim, off + have, need - have)], dim=tdim)
                both = self._layer(li, torch.cat([zeros, left.narrow(tdim, 0, need), src, zeros], dim=tdim))
                left = both.narrow(odim, 0, a)
                y = both.narrow(odim, a + 2 * h, r)
            if r < length:  # keep the unchanged columns of the previous step, moved by `shift`
                y = torch.cat([self.buffers[li].narrow(odim, shift, length - r), y], dim=odim)
            new_buffers.append(y)
            prev = y
        return new_buffers, left

    def _network(self, inputs: torch.Tensor, shift: int, changed: int,
                 left_mel: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        buffers, left = self._run(inputs, shift, changed, left_mel)
        self.buffers = buffers
        seq = buffers[-1]  # (G, 19, M, C)
        if left is not None:
            seq = torch.cat([left, seq[:, left.shape[1]:]], dim=1)
        seq = seq.float().transpose(1, 2)  # (G, M, 19, C)
        score = torch.matmul(seq, self.att_w.unsqueeze(1)).squeeze(-1) + self.att_b  # (G, M, 19)
        w = torch.softmax(score, dim=-1)
        emb = torch.einsum("gmtc,gmt->gmc", seq, w) * self.gates  # (G, M, C)
        hfeat = torch.baddbmm(self.fus_b, emb.reshape(emb.shape[0], 1, -1), self.fus_w).clamp_(min=0)
        logits = torch.baddbmm(self.cls_b, hfeat, self.cls_w).view(-1, 2)
        amp = self._amplitude().view(schema.NUM_FINGERS, 1, -1)
        z = torch.baddbmm(self.mag1_b, torch.cat([hfeat, amp], dim=-1), self.mag1_w).clamp_(min=0)
        mag = F.softplus(torch.baddbmm(self.mag2_b, z, self.mag2_w)).view(-1) * self.magnitude_scale
        return {"onset_prob": torch.sigmoid(logits[:, 0]), "slip_prob": torch.sigmoid(logits[:, 1]),
                "magnitude": mag}

    def _amplitude(self) -> torch.Tensor:
        """Normalised amplitude scalars (8, 4) of the last 200 ms: the arithmetic of
        :func:`vibeact.audio.features.amplitude_scalars` (tested equal), with its constant parts precomputed."""
        x = torch.from_numpy(np.ascontiguousarray(self._recent(self.window).T))  # (8, window)
        power = x * x
        spec = torch.view_as_real(torch.fft.rfft(x)).reshape(x.shape[0], -1)  # (re, im) interleaved
        p = torch.stack([power.mean(-1), power[:, -self.recent_n:].mean(-1), power.amax(-1),
                         (spec * spec) @ self.high_weight], dim=-1)
        db = 10.0 * torch.log10(torch.clamp(p, min=self.config.amin)) - self.db_ref
        return (db - self.amp_mean) / self.amp_std

    # ── control step ──
    @torch.inference_mode()
    def step(self) -> np.ndarray:
        """The tactile vector (12,) of the audio received so far (schema.TACTILE_NAMES layout)."""
        s = self.samples
        newest = (s - self.end_offset) // self.hop  # newest grid frame: centre <= s - 384
        first = newest - self.n_in + 1
        raw_left = self._left_frames(newest - self.frames + 1) if self.left_edge == "batch" else None
        # pending final frames, the tentative ones and the left-edge ones in one log-mel call
        mel_t, left = self._finalise(tentative_to=newest, extra=raw_left)
        cols = []
        for k in range(first, newest + 1):
            if k >= self.next_final:
                cols.append(mel_t[k - self.next_final])
            elif k < self.first_frame:
                cols.append(self.silence())
            else:
                cols.append(self.frame_store[k])
        inputs = torch.stack(cols)  # (26, 8, n_mels)
        if self.last_frame is None or not self.incremental:
            shift, changed = 0, self.n_in
            self.buffers = None
        else:
            shift = newest - self.last_frame
            # columns that changed: frames newer than the previous step's newest final frame
            changed = min(self.n_in, newest - self.last_final)
        out = self._network(inputs, shift, changed, left)
        self.last_frame, self.last_final = newest, self.next_final - 1
        onset = out["onset_prob"].numpy().astype(np.float64)
        slip = out["slip_prob"].numpy().astype(np.float64)
        speed = out["magnitude"].numpy().astype(np.float64)
        b = (slip > self.threshold).astype(np.float64)
        e = (onset > self.threshold).astype(np.float64)
        m = b * np.clip(speed, 0.0, self.m_max)
        if self._smooth is not None:
            m = self._smooth.step(m)
        self.last_output = {"onset_prob": onset, "slip_prob": slip, "magnitude": speed}
        return np.stack([b, m, e], axis=-1).reshape(schema.TACTILE_DIM)
