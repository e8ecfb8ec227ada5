"""Estimator benchmark: streaming control-step latency (one core) against the naive batch forward, and training
throughput.

Run ``.venv/bin/python benchmarks/estimator.py`` (``--quick`` for a short run, ``--compile`` to also try
``torch.compile`` on the batch model, which needs a C++ compiler and takes a while, ``--against OLD.py`` to
time another version of ``vibeact/estimator/streaming.py`` (e.g. ``git show HEAD:vibeact/estimator/streaming.py
> /tmp/old.py``) against the current one in the same run: the two step alternately on the same audio, compared
by thread CPU time, ``--repeats`` times). A randomly initialised
``ie_ih`` model (four full finger subnetworks) with feature statistics fitted on synthetic audio; no checkpoint.

Latency rows (batch 1, all four fingers, including log-mel): the process is pinned to one CPU with
``os.sched_setaffinity`` and ``torch.set_num_threads(1)``. A streaming step is ``push`` of the 15 ms of audio
that arrived since the previous step (720 samples) followed by ``step()``; "features" is the time spent in
log-mel frames (final ones in ``push``, tentative ones in ``step``) and amplitude scalars, "network" the rest;
"cpu" the median thread CPU time of a step (on a shared machine the wall time also counts time the pinned core
spent on other processes).
The baseline rows run ``TactileEstimator`` on the 200 ms window ending at each step (what a straightforward
deployment loop does), in the same run. Training throughput: forward + backward + AdamW step at batch 64 with
:class:`~vibeact.estimator.losses.TactileLoss`, using all CPUs of this machine (threads as torch sets them), for
today's path (float32, features computed every step) and the training loop's new ones (cached features,
bfloat16 autocast where the CPU has native bf16), stepping in turn, with their ratios to today's
(``--training-only`` prints just these rows; ``--solo`` times each path alone instead of round robin).
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from vibeact import schema  # noqa: E402
from vibeact.audio.features import compute_feature_stats  # noqa: E402
from vibeact.estimator import TactileEstimator, TactileLoss  # noqa: E402
from vibeact.estimator.model import Dropout  # noqa: E402
from vibeact.estimator.streaming import StreamingEstimator, bf16_matmul_is_fast  # noqa: E402

STEP = round(schema.AUDIO_SAMPLE_RATE * schema.CONTROL_DT)  # 720 samples per control step
WINDOW = schema.AUDIO_WINDOW_SAMPLES


def synthetic_audio(seconds: float, seed: int = 0) -> np.ndarray:
    """(samples, 8) float32: noise bursts with slowly varying level per microphone plus a tone."""
    rng = np.random.default_rng(seed)
    n = int(seconds * schema.AUDIO_SAMPLE_RATE)
    t = np.arange(n) / schema.AUDIO_SAMPLE_RATE
    env = (0.5 + 0.5 * np.sin(2 * np.pi * 1.3 * t + rng.uniform(0, 6, (schema.NUM_MICROPHONES, 1)))) ** 3
    x = rng.standard_normal((schema.NUM_MICROPHONES, n)) * 0.02 * env + 0.005 * np.sin(2 * np.pi * 3000 * t)
    return x.T.astype(np.float32)


def make_model(audio: np.ndarray) -> TactileEstimator:
    torch.manual_seed(0)
    model = TactileEstimator("ie_ih").eval()
    wins = torch.stack([torch.from_numpy(audio[s - WINDOW:s].T.copy()) for s in range(WINDOW, len(audio), 4000)])
    model.set_feature_stats(compute_feature_stats([wins]))
    return model


def stats(ts: list[float]) -> tuple[float, float]:
    a = np.asarray(ts) * 1e3
    return float(np.median(a)), float(np.percentile(a, 99))


def time_streaming(model, audio, warmup: int, plain_convs: bool = False, **kwargs) -> dict:
    se = StreamingEstimator(model, **kwargs)
    if plain_convs:  # the fallback: conv2d + relu, weights reordered by oneDNN on every call
        for conv in se.convs:
            conv.packed = None
    feat = [0.0]

    def timed(fn):
        def wrapper(*a, **k):
            t0 = time.perf_counter()
            try:
                return fn(*a, **k)
            finally:
                feat[0] += time.perf_counter() - t0
        return wrapper

    se._logmel = timed(se._logmel)
    se._windowed = timed(se._windowed)
    se._amplitude = timed(se._amplitude)
    total, features, cpu = [], [], []
    for i in range(len(audio) // STEP):
        block = audio[i * STEP:(i + 1) * STEP]
        feat[0] = 0.0
        t0, c0 = time.perf_counter(), time.thread_time()
        se.push(block)
        se.step()
        dt, dc = time.perf_counter() - t0, time.thread_time() - c0
        if i >= warmup:
            total.append(dt)
            cpu.append(dc)
            features.append(feat[0])
    return {"total": stats(total), "features": stats(features), "cpu": stats(cpu),
            "network": stats([a - b for a, b in zip(total, features, strict=True)]), "precision": se.precision}


def time_against(model, audio, warmup: int, path: str, repeats: int, **kwargs) -> list[tuple[float, float]]:
    """Median thread CPU time [ms] of a step of the streaming.py at ``path`` and of the current one, stepping
    alternately (which one goes first alternates too) on the same audio, ``repeats`` times."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("streaming_against", path)
    other = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(other)
    out = []
    for _ in range(repeats):
        ses = [other.StreamingEstimator(model, **kwargs), StreamingEstimator(model, **kwargs)]
        cpu: list[list[float]] = [[], []]
        for i in range(len(audio) // STEP):
            block = audio[i * STEP:(i + 1) * STEP]
            for j in ((0, 1) if i % 2 else (1, 0)):
                c0 = time.thread_time()
                ses[j].push(block)
                ses[j].step()
                if i >= warmup:
                    cpu[j].append(time.thread_time() - c0)
        out.append((float(np.median(cpu[0])) * 1e3, float(np.median(cpu[1])) * 1e3))
    return out


def time_batch(fn, audio, warmup: int, steps: int | None = None) -> tuple[float, float]:
    padded = np.concatenate([np.zeros((WINDOW, audio.shape[1]), np.float32), audio])
    ts = []
    n = len(audio) // STEP if steps is None else steps
    for i in range(n):
        s = (i + 1) * STEP + WINDOW
        x = torch.from_numpy(padded[s - WINDOW:s].T.copy()).unsqueeze(0)
        t0 = time.perf_counter()
        fn(x)
        if i >= warmup:
            ts.append(time.perf_counter() - t0)
    return stats(ts)


def fold_bn_model(model: TactileEstimator) -> TactileEstimator:
    """A copy of the model with eval BatchNorm folded into the preceding convs (torch's fusion utility)."""
    import copy

    from torch.nn.utils.fusion import fuse_conv_bn_eval

    m = copy.deepcopy(model).eval()
    for enc in m.encoders:
        for block in [*enc.conv, *enc.temporal]:  # (conv, BN, ReLU, [pool,] dropout) each
            block[0] = fuse_conv_bn_eval(block[0], block[1])
            block[1] = torch.nn.Identity()
    return m


#: Training paths timed side by side: (label, precision, features cached, channels-last convs, fused AdamW,
#: the estimator's dropout mask instead of torch's Bernoulli sampler).
TRAINING_PATHS = (("today: float32, features every step", "float32", False, False, False, False),
                  ("float32, cached features", "float32", True, False, False, False),
                  ("float32, cached, channels-last, fused", "float32", True, True, True, False),
                  ("new float32: + dropout mask", "float32", True, True, True, True),
                  ("bfloat16 autocast, features every step", "bfloat16", False, False, False, False),
                  ("bfloat16, cached, channels-last, fused", "bfloat16", True, True, True, False),
                  ("new bfloat16: + dropout mask", "bfloat16", True, True, True, True))


def training_flops_per_window(model: TactileEstimator) -> float:
    """FLOPs of one window's forward + backward (torch's FLOP counter: convolutions and matmuls)."""
    from torch.utils.flop_counter import FlopCounterMode

    m = TactileEstimator("ie_ih", stats=model.stats).train()
    cfg = m.feature_config
    logmel = torch.randn(8, schema.NUM_MICROPHONES, cfg.frames, cfg.n_mels)
    with FlopCounterMode(display=False) as counter:
        out = m.from_features(logmel, torch.randn(8, schema.NUM_MICROPHONES, 4))
        sum(v.sum() for v in out.values()).backward()
    return counter.get_total_flops() / 8


def matmul_rate(n: int = 1536, reps: int = 4) -> float:
    """FLOP/s of a float32 (n × n) @ (n × n) matmul with torch's threads: a reference rate of this CPU's BLAS
    at the moment (on a shared machine it moves with the load)."""
    a, b = torch.randn(n, n), torch.randn(n, n)
    a @ b
    t0 = time.perf_counter()
    for _ in range(reps):
        a @ b
    return 2 * n ** 3 * reps / (time.perf_counter() - t0)


def training_throughput(model: TactileEstimator, batches: int,
                        solo: bool = False) -> list[tuple[str, float]]:
    """Windows/s of one training step (forward + backward + AdamW, batch 64) per path of
    :data:`TRAINING_PATHS`, the paths stepping in turn (round robin) so that a shared machine's load falls on
    all of them alike; medians over ``batches`` steps after one warm-up step each. ``solo``: each path alone
    instead, 3 warm-up steps and then ``batches`` consecutive timed steps, one path after the other (what a
    training run does; no protection against a load that changes between paths). On a shared machine the
    load of other users moves every row (the same path has measured 14 and 75 windows/s minutes apart)."""
    from vibeact.estimator.train import AMPLITUDE, LOGMEL, make_optimizer, network

    torch.set_num_threads(len(os.sched_getaffinity(0)))
    device = torch.device("cpu")
    g = torch.Generator().manual_seed(0)
    audio = torch.randn(64, schema.NUM_MICROPHONES, WINDOW, generator=g) * 0.02
    labels = {schema.LABEL_ONSET_KEY: (torch.rand(64, 4, generator=g) < 0.1).float(),
              schema.LABEL_SLIP_KEY: (torch.rand(64, 4, generator=g) < 0.3).float(),
              schema.LABEL_SLIP_SPEED_KEY: torch.rand(64, 4, generator=g) * 0.03}
    raw = {schema.AUDIO_KEY: audio, schema.AUDIO_PAD_KEY: torch.zeros(64, WINDOW, dtype=torch.bool), **labels}
    with torch.no_grad():
        logmel, amp = model.features(audio)
    cached = {LOGMEL: logmel, AMPLITUDE: amp, **labels}  # what the feature cache hands the loop
    loss_fn = TactileLoss()
    runs = []
    for label, precision, use_cache, channels_last, fused, fast_mask in TRAINING_PATHS:
        if precision == "bfloat16" and not bf16_matmul_is_fast():
            continue
        torch.manual_seed(0)
        m = TactileEstimator("ie_ih", stats=model.stats).train()
        for enc in m.encoders:
            enc.channels_last = channels_last
        for mod in m.modules():
            if isinstance(mod, Dropout):
                mod.fast_mask = fast_mask
        opt = (make_optimizer(m, 3e-4, 0.01) if fused
               else torch.optim.AdamW(m.parameters(), lr=3e-4, foreach=False))
        runs.append((label, precision, cached if use_cache else raw, m, opt, []))
    def step(precision: str, batch: dict, m: TactileEstimator, opt: torch.optim.Optimizer) -> float:
        t0 = time.perf_counter()
        loss = loss_fn(network(m, batch, precision, device), batch)["loss"]
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        return time.perf_counter() - t0

    if solo:
        for _, precision, batch, m, opt, ts in runs:
            ts.extend([step(precision, batch, m, opt) for _ in range(batches + 3)][3:])
    else:
        for i in range(batches + 1):
            for _, precision, batch, m, opt, ts in runs:
                t = step(precision, batch, m, opt)
                if i:
                    ts.append(t)
    return [(label, 64 / float(np.median(ts))) for label, _, _, _, _, ts in runs]


def main() -> None:
    warnings.filterwarnings("ignore", category=DeprecationWarning)
    warnings.filterwarnings("ignore", category=torch.jit.TracerWarning)
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="short run")
    ap.add_argument("--compile", action="store_true", help="also time torch.compile of the batch model")
    ap.add_argument("--against", metavar="STREAMING_PY", help="another streaming.py to time against this one")
    ap.add_argument("--repeats", type=int, default=3, help="alternating runs of --against")
    ap.add_argument("--training-only", action="store_true", help="only the training-throughput rows")
    ap.add_argument("--batches", type=int, default=None, help="timed training steps per path (default 8, 3 quick)")
    ap.add_argument("--solo", action="store_true",
                    help="time each training path alone (consecutive steps) instead of round robin")
    args = ap.parse_args()
    seconds = 2.0 if args.quick else 6.0
    warmup = 20
    all_cpus = os.sched_getaffinity(0)
    cpu = sorted(all_cpus)[0]
    audio = synthetic_audio(seconds)
    model = make_model(audio)
    if args.training_only:
        return print_training(model, args)
    os.sched_setaffinity(0, {cpu})
    torch.set_num_threads(1)

    rows: list[tuple[str, tuple[float, float], str]] = []
    with torch.inference_mode():
        naive = time_batch(lambda x: model.predict(x), audio, warmup)
    rows.append(("naive: TactileEstimator.predict, 200 ms window", naive, "baseline"))
    with torch.inference_mode():
        rows.append(("  its log-mel + amplitude only (model.features)",
                     time_batch(lambda x: model.features(x), audio, warmup), ""))
        folded = fold_bn_model(model)
        rows.append(("naive + BN folded into convs", time_batch(lambda x: folded(x), audio, warmup), ""))
        qmodel = torch.ao.quantization.quantize_dynamic(fold_bn_model(model), {torch.nn.Linear}, dtype=torch.qint8)
        rows.append(("naive + BN folded + int8 dynamic Linear", time_batch(lambda x: qmodel(x), audio, warmup), ""))
        try:
            traced = torch.jit.freeze(torch.jit.trace(fold_bn_model(model),
                                                      torch.zeros(1, 8, WINDOW), strict=False).eval())
            rows.append(("naive + BN folded + torch.jit trace/freeze",
                         time_batch(lambda x: traced(x), audio, warmup), ""))
        except Exception as err:  # noqa: BLE001 - report, don't fail the benchmark
            rows.append((f"torch.jit: failed ({type(err).__name__})", (float("nan"), float("nan")), ""))
        if args.compile:
            try:
                t0 = time.perf_counter()
                compiled = torch.compile(fold_bn_model(model))
                compiled(torch.zeros(1, 8, WINDOW))
                note = f"compile {time.perf_counter() - t0:.0f} s"
                rows.append(("naive + BN folded + torch.compile", time_batch(lambda x: compiled(x), audio, warmup),
                             note))
            except Exception as err:  # noqa: BLE001
                rows.append((f"torch.compile: failed ({type(err).__name__})", (float("nan"), float("nan")), ""))

    stream_rows = []
    for label, kw in [("streaming, full recompute each step, float32",
                       dict(incremental=False, precision="float32")),
                      ("streaming, incremental, float32", dict(precision="float32")),
                      ("streaming, full recompute each step, bfloat16", dict(incremental=False,
                                                                            precision="bfloat16")),
                      ("streaming, incremental, bfloat16", dict(precision="bfloat16")),
                      ("  same, plain conv2d (no prepacked oneDNN weights)", dict(precision="bfloat16",
                                                                              plain_convs=True)),
                      ("streaming, incremental, bfloat16, stream left edge", dict(precision="bfloat16",
                                                                                  left_edge="stream"))]:
        if kw["precision"] == "bfloat16" and not bf16_matmul_is_fast():
            continue
        r = time_streaming(model, audio, warmup, **kw)
        stream_rows.append((label, r))

    print(f"\nTactileEstimator ie_ih, random init, {model.parameter_counts()['total']:,} parameters; "
          f"{platform.processor() or platform.machine()}, torch {torch.__version__}, pinned to CPU {cpu}, 1 thread; "
          f"{len(audio) // STEP - warmup} control steps of {STEP} samples (15 ms)")
    print(f"auto precision on this CPU: {'bfloat16' if bf16_matmul_is_fast() else 'float32'}\n")
    head = f"{'per control step, batch 1, 4 fingers':<54} {'median ms':>10} {'p99 ms':>8} {'features':>9} " \
           f"{'network':>8} {'cpu ms':>7} {'vs naive':>9}"
    print(head)
    print("-" * len(head))
    for label, (med, p99), note in rows:
        ratio = naive[0] / med if med == med else float("nan")
        print(f"{label:<54} {med:>10.2f} {p99:>8.2f} {'':>9} {'':>8} {'':>7} {ratio:>8.1f}x {note}")
    for label, r in stream_rows:
        med, p99 = r["total"]
        print(f"{label:<54} {med:>10.2f} {p99:>8.2f} {r['features'][0]:>9.2f} {r['network'][0]:>8.2f} "
              f"{r['cpu'][0]:>7.2f} {naive[0] / med:>8.1f}x")
    print("-" * len(head))
    print("features / network: medians of the split (log-mel frames + amplitude scalars / everything else)")

    if args.against:
        print(f"\n{args.against} (old) against the current streaming.py (new), stepping alternately, "
              "median thread CPU ms per step:")
        for left_edge in ("batch", "stream"):
            kw = dict(precision="bfloat16" if bf16_matmul_is_fast() else "float32", left_edge=left_edge)
            for old, new in time_against(model, audio, warmup, args.against, args.repeats, **kw):
                print(f"  {kw['precision']}, left_edge={left_edge:<7} old {old:6.3f}  new {new:6.3f}  "
                      f"new/old {new / old:.3f}")

    os.sched_setaffinity(0, all_cpus)
    print_training(model, args)


def print_training(model: TactileEstimator, args) -> None:
    batches = args.batches or (3 if args.quick else 8)
    load0 = os.getloadavg()[0]
    rate0 = matmul_rate()
    rows = training_throughput(model, batches, solo=args.solo)
    rate = 0.5 * (rate0 + matmul_rate())
    flops = training_flops_per_window(model)
    n = len(os.sched_getaffinity(0))
    print(f"\ntraining throughput (forward + backward + AdamW, batch 64, ie_ih, {n} CPUs, {batches} steps per path, "
          f"{'each path alone' if args.solo else 'paths in turn'}; the loop's path: recipes/train_estimator.py "
          "--precision=auto --cache_features=true)")
    base = rows[0][1]
    for label, tput in rows:
        print(f"  {label:<42} {tput:8.1f} windows/s  {tput / base:5.2f}x today's  {tput * flops / 1e9:6.1f} GFLOP/s")
    print(f"  {flops / 1e9:.2f} GFLOP per window (forward + backward, FlopCounterMode); for reference a float32 "
          f"1536x1536 matmul ran at {rate / 1e9:.1f} GFLOP/s (mean of before and after the rows; not a ceiling: "
          f"{rate / flops:.1f} windows/s at that rate)")
    print(f"  load average (1 min): {load0:.2f} at the start, {os.getloadavg()[0]:.2f} at the end")


if __name__ == "__main__":
    main()
