"""End-to-end deployment latency on this machine: audio block in → joint command out, sim backend.

Runs :func:`vibeact.deploy.deploy` on a task env (default: the policy's task, else ``cube_rotation``) for a few
minutes of simulated time with the estimator in the loop (a random-init estimator and a zero policy unless
checkpoints are given) and prints the median / p99 latency and the fraction of missed 15 ms deadlines
(goal < 1 %). The simulation and the audio synthesis run between steps and are not part of the latency (on the
real rig they are the world).

    python benchmarks/deploy.py [--minutes 3] [--task cube_rotation] [--policy P.zip] [--estimator DIR]
"""

from __future__ import annotations

import argparse
import os
import platform
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before numpy: the synthesizer's small ops

import numpy as np  # noqa: E402

from vibeact import schema  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=3.0, help="simulated time to run")
    ap.add_argument("--task", default=None, help="default: the policy zip's task, else cube_rotation")
    ap.add_argument("--policy", default=None, help="SB3 zip (default: zero action)")
    ap.add_argument("--estimator", default=None, help="estimator checkpoint (default: random init)")
    ap.add_argument("--sources", default="estimated,none", help="tactile sources to time, comma separated")
    ap.add_argument("--smoother", action="store_true")
    ap.add_argument("--threads", type=int, default=1, help="torch threads")
    args = ap.parse_args()

    import warnings

    from vibeact.deploy import DeployConfig, deploy

    steps = 400
    episodes = max(1, round(args.minutes * 60 / (steps * schema.CONTROL_DT)))
    rows = []
    for source in args.sources.split(","):
        t0 = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            s = deploy(DeployConfig(args.policy, args.estimator, backend="sim", task=args.task, tactile_source=source,
                                    episodes=episodes, smoother=args.smoother, torch_threads=args.threads,
                                    progress=False))
        wall = time.perf_counter() - t0
        lp = s.loop
        rows.append((source, lp["steps"], lp["steps"] * schema.CONTROL_DT, wall, lp["latency_ms_median"],
                     lp["latency_ms_p99"], lp["latency_ms_max"], 100 * lp["missed_fraction"]))
    print(f"deploy latency, sim backend, task {s.task}, {platform.processor() or platform.machine()}, "
          f"{os.cpu_count()} CPUs, torch threads {args.threads}")
    head = (f"{'tactile':<10} {'steps':>6} {'sim s':>7} {'wall s':>7} {'median ms':>10} {'p99 ms':>8} "
            f"{'max ms':>8} {'missed %':>9}")
    print(head)
    print("-" * len(head))
    for r in rows:
        print(f"{r[0]:<10} {r[1]:6d} {r[2]:7.1f} {r[3]:7.1f} {r[4]:10.2f} {r[5]:8.2f} {r[6]:8.2f} {r[7]:9.2f}")
    print(f"deadline {1e3 * schema.CONTROL_DT:.0f} ms (1000/15 Hz); goal: < 1 % missed")
    _ = np


if __name__ == "__main__":
    main()
