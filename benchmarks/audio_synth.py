"""Synthesizer benchmark: CPU time of :meth:`vibeact.audio.synth.VibroSynth.render` per simulated second.

Run ``.venv/bin/python benchmarks/audio_synth.py`` (``--quick`` for fewer repeats). The process is pinned to one
core and thread pools are limited to one thread. Three scripted inputs of 6 s each at 1 kHz:

1. rest: no contact, no motion (noise floor only);
2. slide: two fingers sliding at 20 and 4 mm/s (stick-slip clicks), the thumb touching for a second, all
   joints moving at 0.5 rad/s for half the time;
3. teleop: every finger making and breaking contact about once a second (onsets), sliding at 0-60 mm/s
   (through the stick-slip range), all 23 joints moving.

Each is rendered in chunks of 1, 15 (one control period), 150 and 1500 physics steps; the table gives the best
of the repeats in CPU milliseconds per simulated second (``time.thread_time``, so other processes on the
machine do not count) and wall milliseconds. The rig's budget for the synthesizer is well under 20 ms/s.
"""

from __future__ import annotations

import argparse
import os
import time

CPU = min(os.sched_getaffinity(0))
for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ[_var] = "1"

import numpy as np  # noqa: E402

from vibeact.audio.synth import PHYSICS_HZ, SynthParams, VibroSynth  # noqa: E402

STEPS = 6000


def _empty(k: int) -> list[np.ndarray]:
    return [np.zeros((k, 4), bool), np.zeros((k, 4)), np.zeros((k, 4)), np.zeros((k, 4)), np.zeros((k, 4)),
            np.zeros((k, 23))]


def rest(k: int) -> list[np.ndarray]:
    return _empty(k)


def slide(k: int) -> list[np.ndarray]:
    contact, force, slip, approach, tex, joints = _empty(k)
    contact[500:k - 500, :2] = True
    contact[1000:2000, 3] = True
    force[contact] = 1.0
    slip[:, 0] = np.where(contact[:, 0], 0.02, 0.0)
    slip[:, 1] = np.where(contact[:, 1], 0.004, 0.0)
    approach[:] = 0.1
    tex[:] = 800.0
    joints[: k // 2] = 0.5
    return [contact, force, slip, approach, tex, joints]


def teleop(k: int) -> list[np.ndarray]:
    t = np.arange(k)[:, None] / PHYSICS_HZ
    contact = np.sin(2 * np.pi * 0.9 * t + np.arange(4)) > -0.3
    slip = np.where(contact, 0.03 * (1 + np.sin(2 * np.pi * 0.3 * t + np.arange(4))), 0.0)
    force = np.where(contact, 1.5, 0.0)
    approach = np.full((k, 4), 0.15)
    tex = np.full((k, 4), 800.0)
    joints = 0.8 * np.abs(np.sin(2 * np.pi * 0.2 * t + np.arange(23)))
    return [contact, force, slip, approach, tex, joints]


def measure(synth: VibroSynth, data: list[np.ndarray], chunk: int) -> tuple[float, float]:
    synth.reset()
    c0, w0 = time.thread_time(), time.perf_counter()
    for i in range(0, STEPS, chunk):
        synth.render(*(d[i:i + chunk] for d in data))
    scale = 1e3 * PHYSICS_HZ / STEPS  # seconds per run -> ms per simulated second
    return (time.thread_time() - c0) * scale, (time.perf_counter() - w0) * scale


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="2 repeats instead of 7")
    parser.add_argument("--seed", type=int, default=0, help="SynthParams.sample seed (default: nominal params)")
    args = parser.parse_args()
    os.sched_setaffinity(0, {CPU})
    params = SynthParams() if args.seed == 0 else SynthParams.sample(np.random.default_rng(args.seed))
    synth = VibroSynth(params, seed=1)
    repeats = 2 if args.quick else 7
    print(f"VibroSynth.render on CPU {CPU}, {STEPS / PHYSICS_HZ:.0f} s per input, best of {repeats}")
    print("| input | chunk (steps) | CPU ms / simulated s | wall ms / simulated s |")
    print("|---|---:|---:|---:|")
    for name, make in (("rest", rest), ("slide", slide), ("teleop", teleop)):
        data = make(STEPS)
        for chunk in (1, 15, 150, 1500):
            runs = [measure(synth, data, chunk) for _ in range(1 if chunk == 1 else repeats)]
            cpu, wall = min(r[0] for r in runs), min(r[1] for r in runs)
            print(f"| {name} | {chunk} | {cpu:.1f} | {wall:.1f} |")


if __name__ == "__main__":
    main()
