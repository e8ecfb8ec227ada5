"""I/O benchmark: ingest speed and random 200 ms audio-window reads, against a plain LeRobot baseline.

Run ``.venv/bin/python benchmarks/io.py`` (``--quick`` for a short run). Everything runs on one core: the
process is pinned to the first CPU it may use and every thread pool is limited to one thread before numpy
and torch are imported. Generated data lives in ``outputs/bench/`` (git-ignored), which is recreated on
every run; the Hugging Face caches are kept under it too and the Hub is never contacted.

Measured:

1. ``vibeact ingest`` speed as a multiple of real time (audio seconds / wall seconds, imports excluded),
   for FLAC 24-bit sources (copied after a check) and WAV 24-bit sources (transcoded to FLAC).
2. Random 200 ms windows read per second through :class:`vibeact.audio.storage.AudioReader`: one window
   per call seeking in the FLAC file, one per call from the decoded cache, and 256 per ``windows()`` call.
3. The baseline a LeRobot user would build: the same audio as a per-frame ``(8, 480)`` float32 parquet
   column (10 ms per 100 Hz frame) written with ``add_frame`` + ``save_episode``, and read back with
   ``delta_timestamps`` of 20 frames so each ``ds[i]`` is the same 200 ms window.

Source files are freshly written, so they are read from the page cache (as are the datasets).
"""

from __future__ import annotations

import argparse
import os
import platform
import shutil
import sys
import time
from pathlib import Path

# ── one core, one thread: before numpy / torch are imported ───────────────────────────────────────
_THREAD_VARS = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", "NUMEXPR_NUM_THREADS",
                "VECLIB_MAXIMUM_THREADS", "RAYON_NUM_THREADS", "POLARS_MAX_THREADS")
CPU = min(os.sched_getaffinity(0))
os.sched_setaffinity(0, {CPU})
for _var in _THREAD_VARS:
    os.environ[_var] = "1"

REPO = Path(__file__).resolve().parents[1]
OUT = REPO / "outputs" / "bench"
os.environ["HF_HOME"] = str(OUT / "hf")
os.environ["HF_LEROBOT_HOME"] = str(OUT / "hf" / "lerobot")
os.environ["HF_HUB_OFFLINE"] = "1"
os.environ["TQDM_DISABLE"] = "1"

import logging  # noqa: E402

import numpy as np  # noqa: E402
import pyarrow  # noqa: E402
import torch  # noqa: E402

torch.set_num_threads(1)
pyarrow.set_cpu_count(1)
pyarrow.set_io_thread_count(1)

from vibeact import schema  # noqa: E402
from vibeact.data._lerobot import LeRobotDataset  # noqa: E402  (imports lerobot, torch, datasets now)
from vibeact.data.dataset import open_dataset  # noqa: E402
from vibeact.data.example import write_example_session  # noqa: E402
from vibeact.data.ingest import ingest  # noqa: E402

logging.getLogger("lerobot").setLevel(logging.WARNING)

WINDOW_FRAMES = round(schema.AUDIO_WINDOW_S * schema.DATASET_FPS)  # 20 frames = 200 ms at 100 Hz
FRAME_SAMPLES = schema.AUDIO_SAMPLE_RATE // schema.DATASET_FPS  # 480 samples = 10 ms
BASELINE_KEY = "observation.audio"


# ── helpers ────────────────────────────────────────────────────────────────────────────────────────


def rate(step, per_call: int, min_s: float, warmup: int) -> tuple[float, int]:
    """Items per second of ``step()`` (``per_call`` items each), timed for at least ``min_s``."""
    for _ in range(warmup):
        step()
    calls = 0
    t0 = time.perf_counter()
    while True:
        step()
        calls += 1
        elapsed = time.perf_counter() - t0
        if elapsed >= min_s:
            return calls * per_call / elapsed, calls * per_call


def random_frames(bounds: np.ndarray, fps: int, n: int, rng: np.random.Generator):
    """``n`` (global index, episode, timestamp) triples drawn uniformly over all frames."""
    g = rng.integers(0, int(bounds[-1, 1]), size=n)
    ep = np.searchsorted(bounds[:, 1], g, side="right")
    ts = (g - bounds[ep, 0]) / fps
    return g, ep, ts


def cycler(n: int):
    """A function returning 0, 1, ..., n-1, 0, 1, ... (pre-generated random pairs are reused cyclically)."""
    state = [-1]

    def nxt() -> int:
        state[0] = (state[0] + 1) % n
        return state[0]

    return nxt


def dir_bytes(path: Path, pattern: str = "*") -> int:
    return sum(p.stat().st_size for p in path.rglob(pattern) if p.is_file())


class Table:
    def __init__(self) -> None:
        self.rows: list[tuple[str, str, str, str, str]] = []

    def add(self, measurement: str, value: float, unit: str, goal: str = "", ratio: float | None = None,
            fmt: str = "{:,.1f}", met: bool | None = None) -> None:
        if met is not None:
            goal = f"{goal} {'✓' if met else '✗ MISSED'}"
        self.rows.append((measurement, fmt.format(value), unit, goal, "" if ratio is None else f"{ratio:,.0f}×"))

    def render(self) -> str:
        head = ("measurement", "value", "unit", "goal", "ratio vs baseline")
        widths = [max(len(r[i]) for r in (head, *self.rows)) for i in range(5)]
        align = ("<", ">", "<", "<", ">")

        def line(cells) -> str:
            return "| " + " | ".join(f"{c:{a}{w}}" for c, a, w in zip(cells, align, widths, strict=True)) + " |"

        sep = "|" + "|".join(("-" * (w + 1) + ":") if a == ">" else ("-" * (w + 2))
                             for a, w in zip(align, widths, strict=True)) + "|"
        return "\n".join([line(head), sep, *(line(r) for r in self.rows)])


# ── 1. ingest ──────────────────────────────────────────────────────────────────────────────────────


def make_sessions(fmt: str, sessions: int, seconds: float, episodes: int, tag: str = "") -> Path:
    src = OUT / "raw" / f"{fmt}{tag}"
    for s in range(sessions):
        write_example_session(src / f"session-{s:02d}", seconds=seconds, episodes=episodes, seed=s,
                              audio_format=fmt, bits=24, session_id=f"bench-{fmt}{tag}-{s:02d}")
    return src


def bench_ingest(fmt: str, src: Path, tag: str = ""):
    root = OUT / "datasets" / f"ingest-{fmt}{tag}"
    t0 = time.perf_counter()
    report = ingest([src], f"bench/ingest-{fmt}{tag}", root, progress=False)
    wall = time.perf_counter() - t0
    return report, wall, root


# ── 3. the LeRobot baseline ────────────────────────────────────────────────────────────────────────


def baseline_frames(vds, seconds: float) -> list[tuple[str, np.ndarray]]:
    """The first ``seconds`` of the dataset's episodes as per-frame (8, 480) blocks: frame k holds the
    10 ms of audio ending at its timestamp (zeros before the episode's start, as vibeact pads)."""
    want = int(round(seconds * vds.fps))
    tasks = vds.episode_tasks()
    out = []
    for ep, (a, b) in enumerate(vds.episode_bounds):
        n = min(int(b - a), want)
        if n <= 0:
            break
        audio, _ = vds.audio.windows(np.full(n, ep), np.arange(n) / vds.fps,
                                     duration=FRAME_SAMPLES / schema.AUDIO_SAMPLE_RATE)
        out.append((tasks[ep], audio))
        want -= n
    return out


def write_baseline(episodes: list[tuple[str, np.ndarray]], root: Path) -> float:
    """Seconds to write the episodes as a stock LeRobot dataset with add_frame + save_episode."""
    features = {BASELINE_KEY: {"dtype": "float32", "shape": (schema.NUM_MICROPHONES, FRAME_SAMPLES),
                               "names": ["channels", "samples"]}}
    t0 = time.perf_counter()
    ds = LeRobotDataset.create(repo_id="bench/baseline", fps=schema.DATASET_FPS, features=features, root=root,
                               use_videos=False, video_backend="pyav")
    for task, audio in episodes:
        for block in audio:
            ds.add_frame({BASELINE_KEY: block, "task": task})
        ds.save_episode()
    ds.finalize()
    return time.perf_counter() - t0


# ── main ───────────────────────────────────────────────────────────────────────────────────────────


def cpu_model() -> str:
    try:
        for row in Path("/proc/cpuinfo").read_text().splitlines():
            if row.startswith("model name"):
                return row.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--quick", action="store_true", help="small data and short timings (about 40 s)")
    p.add_argument("--sessions", type=int, help="sessions per ingest (default 4, quick 2)")
    p.add_argument("--seconds", type=float, help="seconds of audio per session (default 60, quick 20)")
    p.add_argument("--episodes", type=int, default=2, help="episodes per session (default 2)")
    p.add_argument("--baseline-seconds", type=float,
                   help="audio seconds in the LeRobot baseline dataset (default 120, quick 30)")
    p.add_argument("--min-time", type=float, help="seconds per read measurement (default 2.5, quick 1.5)")
    p.add_argument("--batch", type=int, default=256, help="windows per windows() call (default 256)")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    quick = args.quick
    sessions = args.sessions or (2 if quick else 4)
    seconds = args.seconds or (20.0 if quick else 60.0)
    base_s = args.baseline_seconds or (30.0 if quick else 120.0)
    min_s = args.min_time or (1.5 if quick else 2.5)
    warm = 20 if quick else 50
    rng = np.random.default_rng(args.seed)
    t_run = time.perf_counter()

    shutil.rmtree(OUT, ignore_errors=True)
    OUT.mkdir(parents=True)
    print(f"pinned to CPU {CPU} of {sorted(os.sched_getaffinity(0))} allowed now "
          f"({os.cpu_count()} on the machine): {cpu_model()}; torch threads {torch.get_num_threads()}; "
          f"python {platform.python_version()}, torch {torch.__version__}", flush=True)
    table = Table()

    # 1. ingest: a small warm-up ingest of each kind first (lazy imports, first-call costs)
    for fmt in ("flac", "wav"):
        bench_ingest(fmt, make_sessions(fmt, 1, 2.0, 1, tag="-warmup"), tag="-warmup")
    print(f"generating {sessions} sessions x {seconds:g} s ({args.episodes} episodes each), FLAC and WAV",
          flush=True)
    srcs = {fmt: make_sessions(fmt, sessions, seconds, args.episodes) for fmt in ("flac", "wav")}
    ingested = {}
    for fmt in ("flac", "wav"):
        report, wall, root = bench_ingest(fmt, srcs[fmt])
        ingested[fmt] = (report, wall, root)
        print(f"ingest {fmt}: {report.audio_seconds:.1f} s audio in {wall:.2f} s", flush=True)

    # 2. vibeact window reads over the FLAC-sourced dataset
    flac_root = ingested["flac"][2]
    vds = open_dataset("bench/ingest-flac", flac_root)
    fps = vds.fps
    bounds = vds.episode_bounds
    n_pairs = 1 << 16
    _, eps, tss = random_frames(bounds, fps, n_pairs, rng)
    ep_list, ts_list = [int(e) for e in eps], [float(t) for t in tss]

    seek = vds.audio
    nxt = cycler(n_pairs)
    seek_rate, seek_n = rate(lambda: seek.window(ep_list[i := nxt()], ts_list[i]), 1, min_s, warm)
    print(f"seek reads: {seek_rate:,.0f}/s ({seek_n} windows)", flush=True)

    cache_dir = OUT / "audio-cache"
    cvds = open_dataset("bench/ingest-flac", flac_root, audio_cache_dir=cache_dir)
    cached = cvds.audio
    t0 = time.perf_counter()
    for ep in range(len(bounds)):  # the first read of each file decodes it into the cache
        cached.window(ep, 0.0)
    cache_build = time.perf_counter() - t0
    nxt = cycler(n_pairs)
    cache_rate, cache_n = rate(lambda: cached.window(ep_list[i := nxt()], ts_list[i]), 1, min_s, warm)
    print(f"cached reads: {cache_rate:,.0f}/s ({cache_n} windows)", flush=True)

    batch = args.batch
    n_batches = n_pairs // batch
    eps_b = eps[: n_batches * batch].reshape(n_batches, batch)
    tss_b = tss[: n_batches * batch].reshape(n_batches, batch)

    def batch_step(reader):
        nx = cycler(n_batches)
        return lambda: reader.windows(eps_b[i := nx()], tss_b[i])

    batch_rates = {}
    for name, reader in (("seek", seek), ("cache", cached)):
        batch_rates[name] = rate(batch_step(reader), batch, min_s, max(2, warm // 10))
        print(f"batch {name}: {batch_rates[name][0]:,.0f}/s ({batch_rates[name][1]} windows)", flush=True)

    # 3. LeRobot baseline: the same audio as a per-frame (8, 480) float32 parquet column
    episodes = baseline_frames(cvds, base_s)
    base_audio_s = sum(len(a) for _, a in episodes) / fps
    base_root = OUT / "datasets" / "lerobot-baseline"
    base_write = write_baseline(episodes, base_root)
    print(f"baseline write: {base_audio_s:.1f} s audio in {base_write:.2f} s", flush=True)
    delta = {BASELINE_KEY: [-(WINDOW_FRAMES - 1 - i) / fps for i in range(WINDOW_FRAMES)]}
    t0 = time.perf_counter()
    bds = LeRobotDataset("bench/baseline", root=base_root, delta_timestamps=delta, video_backend="pyav")
    bds[0]
    base_open = time.perf_counter() - t0
    base_bounds = np.cumsum([0] + [len(a) for _, a in episodes])
    base_bounds = np.stack([base_bounds[:-1], base_bounds[1:]], axis=1)
    g_b, ep_bl, ts_bl = random_frames(base_bounds, fps, 4096, rng)
    g_list = [int(g) for g in g_b]

    # same windows? (frames with a full 200 ms inside the episode, where neither side pads)
    checked = 0
    for g, ep, ts in zip(g_b, ep_bl, ts_bl, strict=True):
        if round(ts * fps) < WINDOW_FRAMES - 1:
            continue
        item = bds[int(g)]
        got = item[BASELINE_KEY].numpy()
        assert got.shape == (WINDOW_FRAMES, schema.NUM_MICROPHONES, FRAME_SAMPLES), got.shape
        want, _ = cached.window(int(ep), float(ts))
        if not np.array_equal(got.transpose(1, 0, 2).reshape(schema.NUM_MICROPHONES, -1), want):
            raise AssertionError(f"baseline window of frame {g} differs from vibeact's")
        checked += 1
        if checked == 10:
            break

    nxt = cycler(len(g_list))
    base_rate, base_n = rate(lambda: bds[g_list[nxt()]], 1, min_s, max(5, warm // 5))
    print(f"baseline reads: {base_rate:,.1f}/s ({base_n} windows); {checked} windows checked identical",
          flush=True)

    # the table
    base_rt = base_audio_s / base_write
    for fmt, label in (("flac", "FLAC 24-bit sources (checked, copied)"), ("wav", "WAV 24-bit sources (transcoded)")):
        report, wall, _ = ingested[fmt]
        rt = report.audio_seconds / wall
        table.add(f"ingest, {label}: {sessions} sessions x {seconds:g} s, {report.episodes} episodes",
                  rt, "× real time", "≥ 50×", rt / base_rt, met=rt >= 50)
    reads = (
        ("(a) window reads, seek in FLAC (no cache), 1 per call", seek_rate),
        ("(b) window reads, decoded cache, 1 per call", cache_rate),
        (f"(c) window reads, windows() x {batch} per call, seek in FLAC", batch_rates["seek"][0]),
        (f"(c) window reads, windows() x {batch} per call, decoded cache", batch_rates["cache"][0]),
    )
    for label, value in reads:
        ratio = value / base_rate
        table.add(f"{label}", value, "windows/s", "≥ 5,000/s and ≥ 50× baseline", ratio,
                  fmt="{:,.0f}", met=value >= 5000 and ratio >= 50)
    total_audio = ingested["flac"][0].audio_seconds
    table.add(f"(b) one-off cache build ({total_audio:.0f} s audio, {len(bounds)} episodes, "
              f"{total_audio / cache_build:.0f}× real time)", cache_build, "s", fmt="{:.2f}")
    table.add(f"baseline: LeRobot add_frame + save_episode ({base_audio_s:.0f} s audio, smaller dataset)",
              base_rt, "× real time", fmt="{:.1f}")
    table.add("baseline: LeRobotDataset open (+ first item)", base_open, "s", fmt="{:.2f}")
    table.add("baseline: random ds[i] with 20-frame delta_timestamps (200 ms)", base_rate, "windows/s",
              fmt="{:,.1f}", ratio=1.0)
    mb_min = 60 / 2**20
    flac_bytes = dir_bytes(flac_root / "audio", "*.flac") / total_audio * mb_min
    base_bytes = dir_bytes(base_root / "data", "*.parquet") / base_audio_s * mb_min
    table.add("storage: vibeact FLAC audio", flac_bytes, "MiB per audio minute", fmt="{:.1f}")
    table.add("storage: baseline float32 parquet column", base_bytes, "MiB per audio minute", fmt="{:.1f}")

    print()
    print(f"vibeact I/O benchmark{' (--quick)' if quick else ''}: 1 core (CPU {CPU}), "
          f"{min_s:g} s per read measurement, windows of {schema.AUDIO_WINDOW_S * 1000:.0f} ms x "
          f"{schema.NUM_MICROPHONES} channels at {schema.AUDIO_SAMPLE_RATE} Hz")
    print()
    print(table.render())
    print()
    print("ratio vs baseline: reads against the baseline's random ds[i] reads/s; ingest rows against the baseline's\n"
          f"add_frame + save_episode write speed. The baseline's 200 ms windows were checked equal to vibeact's "
          f"({checked} windows).\nSources and datasets are freshly written, so all reads hit the page cache.")
    print()
    print(f"total wall time {time.perf_counter() - t_run:.1f} s (data in {OUT.relative_to(REPO)})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
