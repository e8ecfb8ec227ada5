"""Synthetic-rig benchmark: how many times faster than real time one core writes raw sessions.

Run ``.venv/bin/python benchmarks/synth_rig.py`` (``--seconds 60`` for a shorter run). The process is pinned
to one CPU and every thread pool is limited to one thread before numpy is imported. For each session kind it
writes one session (physics at 1 kHz, IK every 15 ms, the vibro-acoustic synthesizer, the audio clock and
every log) into ``outputs/bench/synth_rig/`` (git-ignored, recreated) and prints wall and CPU time, the
real-time factors, and the CPU time per simulated second of the main parts. CPU time is the better number
on a shared machine (wall time includes waiting for the core).
"""

from __future__ import annotations

import argparse
import os
import shutil
import time
from collections import Counter
from pathlib import Path

_THREAD_VARS = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", "NUMEXPR_NUM_THREADS")
CPU = min(os.sched_getaffinity(0))
os.sched_setaffinity(0, {CPU})
for _var in _THREAD_VARS:
    os.environ[_var] = "1"

REPO = Path(__file__).resolve().parents[1]
OUT = REPO / "outputs" / "bench" / "synth_rig"

from vibeact.audio import synth as audio_synth  # noqa: E402
from vibeact.synth import behaviours, session, world  # noqa: E402

PARTS = {
    "physics + truth": (world.World, "run"),
    "IK": (behaviours.HandIK, "step"),
    "synthesizer": (audio_synth.VibroSynth, "render"),
    "audio clock + FLAC": (session.AudioClockWriter, "push"),
}


def _instrument(acc: Counter) -> None:
    for name, (cls, attr) in PARTS.items():
        f = getattr(cls, attr)

        def timed(*a, _f=f, _name=name, **k):
            t = time.process_time()
            try:
                return _f(*a, **k)
            finally:
                acc[_name] += time.process_time() - t

        setattr(cls, attr, timed)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seconds", type=float, default=180.0, help="length of each session")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    shutil.rmtree(OUT, ignore_errors=True)
    acc: Counter = Counter()
    _instrument(acc)
    rows = []
    for kind in world.KINDS:
        acc.clear()
        w0, c0 = time.perf_counter(), time.process_time()
        session.run_session(OUT / kind, kind, args.seconds, args.seed, progress=False)
        wall, cpu = time.perf_counter() - w0, time.process_time() - c0
        rows.append((kind, wall, cpu, dict(acc)))
    s = args.seconds
    print(f"one core (CPU {CPU}), sessions of {s:g} s\n")
    head = (f"{'kind':<14} {'wall s':>7} {'cpu s':>7} {'x rt wall':>9} {'x rt cpu':>8}  "
            + "  ".join(f"{p:>18}" for p in PARTS) + f"  {'other':>8}")
    print(head)
    print("-" * len(head))
    for kind, wall, cpu, parts in rows:
        other = cpu - sum(parts.values())
        cells = "  ".join(f"{1000 * parts.get(p, 0.0) / s:15.1f} ms" for p in PARTS)
        print(f"{kind:<14} {wall:7.1f} {cpu:7.1f} {s / wall:9.1f} {s / cpu:8.1f}  {cells}  {1000 * other / s:5.1f} ms")
    print("\n(ms: CPU time per simulated second; 'physics + truth' includes the device logs)")


if __name__ == "__main__":
    main()
