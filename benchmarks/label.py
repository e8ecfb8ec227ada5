"""Labelling benchmark: clone replay speed against bare ``mj_forward`` over the same frames.

Run ``.venv/bin/python benchmarks/label.py`` (``--quick`` for a short run). The example sessions of
``vibeact.data.example`` (arm near its home pose, fingers flexing, a cube sweeping against and along the
fingertips, so most frames have contacts) are ingested at 100 Hz under ``outputs/bench_label/``. Measured
on one core (the process is pinned, thread pools limited to one thread):

1. bare: ``qpos``/``qvel`` written and ``mj_forward`` run for every frame, nothing read back;
2. replay: :func:`vibeact.clone.replay.replay_episode` (object velocities, forward, contact extraction);
3. ``label_dataset`` end to end with one worker (column reads, replay, tactile vector, writing the new
   dataset version);
4. ``label_dataset`` with ``--workers 2`` on two cores (the process is unpinned for this row; the workers are
   forked from it, the parent writes the dataset while they replay);
5. ``label_dataset`` as Ray tasks (``--ray``) on a local Ray instance of two CPUs, started before the timing
   (its start-up is printed on its own), a first job (worker processes start) and a second one (they are
   reused); ``--no-ray`` skips these rows.
"""

from __future__ import annotations

import argparse
import os
import resource
import shutil
import time
from pathlib import Path

_ALL_CPUS = os.sched_getaffinity(0)
CPU = min(_ALL_CPUS)
for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ[_var] = "1"
REPO = Path(__file__).resolve().parents[1]
OUT = REPO / "outputs" / "bench_label"
os.environ["HF_HOME"] = str(OUT / "hf")
os.environ["HF_HUB_OFFLINE"] = "1"

import mujoco  # noqa: E402

from vibeact import schema  # noqa: E402
from vibeact.clone.label import label_dataset, scene_for  # noqa: E402
from vibeact.clone.replay import ContactExtractor, object_velocities, replay_episode, replay_scene  # noqa: E402
from vibeact.clone.scene import RigConfig  # noqa: E402
from vibeact.data.dataset import open_dataset  # noqa: E402
from vibeact.data.example import write_example_session  # noqa: E402
from vibeact.data.ingest import ingest  # noqa: E402


def _episodes(ds):
    keys = [schema.STATE_KEY, schema.VELOCITY_KEY, *(schema.object_pose_key(o) for o in ds.objects)]
    return [ds.columns(keys, [e]) for e in range(ds.num_episodes)]


def _best(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--no-ray", action="store_true", help="skip the Ray row")
    args = parser.parse_args()
    # pinned here, not at import: spawned label workers import this module again and must not be pinned
    os.sched_setaffinity(0, {CPU})
    sessions, seconds, repeats = (1, 10.0, 2) if args.quick else (4, 60.0, 3)

    shutil.rmtree(OUT, ignore_errors=True)
    for i in range(sessions):
        write_example_session(OUT / "raw" / f"s{i}", seconds=seconds, episodes=2, seed=i)
    ingest([OUT / "raw"], "bench/label", OUT / "dataset", progress=False)
    ds = open_dataset("bench/label", OUT / "dataset")
    fps, frames = ds.fps, ds.num_frames
    audio_s = frames / fps

    full = scene_for(ds, RigConfig())
    scene = replay_scene(full)  # the labelling model (fingertip contacts only, no frictionloss rows)
    model, data = scene.model, mujoco.MjData(scene.model)
    extractor = ContactExtractor(scene)
    episodes = _episodes(ds)
    states = []
    for cols in episodes:
        poses = {o: cols[schema.object_pose_key(o)] for o in ds.objects}
        vels = {o: object_velocities(p, fps) for o, p in poses.items()}
        states.append(scene.episode_states(cols[schema.STATE_KEY], cols[schema.VELOCITY_KEY], poses, vels))

    def bare(model=model, data=data) -> None:
        for qpos, qvel in states:
            for t in range(len(qpos)):
                data.qpos[:] = qpos[t]
                data.qvel[:] = qvel[t]
                mujoco.mj_forward(model, data)

    results = []

    def replay() -> None:
        results.clear()
        for cols in episodes:
            poses = {o: cols[schema.object_pose_key(o)] for o in ds.objects}
            results.append(replay_episode(scene, cols[schema.STATE_KEY], cols[schema.VELOCITY_KEY], poses, fps=fps,
                                          data=data, extractor=extractor))

    bare()  # warm-up
    t_bare = _best(bare, repeats)
    t_replay = _best(replay, repeats)
    t_full = _best(lambda: bare(full.model, mujoco.MjData(full.model)), repeats)
    contact_frames = sum(int(r.contact.any(axis=1).sum()) for r in results)

    cpu: dict[int, tuple[float, float]] = {}  # workers -> CPU seconds of (this process, its worker processes)

    def end_to_end(workers: int, ray: str | None = None) -> float:
        out = OUT / f"labelled_{'ray' if ray else f'w{workers}'}"
        shutil.rmtree(out, ignore_errors=True)
        r0 = [resource.getrusage(w) for w in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN)]
        t0 = time.perf_counter()
        label_dataset(ds, out, workers=workers, ray=ray, progress=False)
        t = time.perf_counter() - t0
        r1 = [resource.getrusage(w) for w in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN)]
        if not ray:
            cpu[workers] = tuple(b.ru_utime + b.ru_stime - a.ru_utime - a.ru_stime for a, b in zip(r0, r1, strict=True))
        return t

    t_label1 = end_to_end(1)
    os.sched_setaffinity(0, _ALL_CPUS)
    t_label2 = end_to_end(2) if len(_ALL_CPUS) >= 2 else float("nan")
    t_ray = t_ray_cold = t_ray_start = float("nan")
    if not args.no_ray:
        import ray

        t0 = time.perf_counter()
        ray.init(num_cpus=min(2, len(_ALL_CPUS)), include_dashboard=False, log_to_driver=False)
        t_ray_start = time.perf_counter() - t0
        t_ray_cold = end_to_end(1, ray="auto")  # the workers start, import vibeact and build the scene
        t_ray = end_to_end(1, ray="auto")  # the same workers again (each job builds its scene once per worker)
        ray.shutdown()
    os.sched_setaffinity(0, {CPU})

    rows = [
        ("bare mj_forward, labelling model (baseline)", t_bare, "1.00×"),
        ("bare mj_forward, full simulation model", t_full, f"{t_full / t_bare:.2f}×"),
        ("replay_episode (forward + contacts)", t_replay, f"{t_replay / t_bare:.2f}× (goal ≤ 1.5×)"),
        ("label_dataset, 1 worker (end to end)", t_label1, f"{t_label1 / t_bare:.2f}×"),
        (f"label_dataset, 2 workers on {len(_ALL_CPUS)} cores", t_label2,
         f"{t_label1 / t_label2:.2f}× faster than 1 (goal ≥ 1.8×)"),
        ("label_dataset, Ray tasks on 2 CPUs, first job", t_ray_cold,
         f"{t_label2 / t_ray_cold:.2f}× the speed of 2 workers (ray.init {t_ray_start:.1f} s not counted)"),
        ("label_dataset, Ray tasks on 2 CPUs, next job", t_ray, f"{t_label2 / t_ray:.2f}× the speed of 2 workers"),
    ]
    load = ", ".join(f"{x:.2f}" for x in os.getloadavg())
    print(f"load average at the end: {load} (on {os.cpu_count()} CPUs; anything else running slows every row)")
    print(f"{frames} frames at {fps} Hz ({audio_s:.0f} s, {ds.num_episodes} episodes, {contact_frames} frames with "
          f"fingertip contact), model nq={model.nq} nv={model.nv} ngeom={model.ngeom}; pinned to CPU {CPU}\n")
    print("| measurement | seconds | × real time | ratio |")
    print("|---|---:|---:|---|")
    for name, t, ratio in rows:
        goal = " (goal ≥ 200×)" if name.startswith("replay") or name.startswith("label_dataset, 1") else ""
        print(f"| {name} | {t:.3f} | {audio_s / t:.0f}×{goal} | {ratio} |")
    if 2 in cpu and 1 in cpu:
        # what two idle cores would allow: the parent's share runs beside the workers', each on one core
        parent, workers = cpu[2]
        bound = max(parent, (parent + workers) / 2)
        print(f"\nCPU seconds: 1 worker {sum(cpu[1]):.2f}; 2 workers: parent {parent:.2f} + workers {workers:.2f}, "
              f"so on two idle cores at best {bound:.2f} s = {sum(cpu[1]) / bound:.2f}× faster than 1 "
              "(an estimate from CPU time, not a timing)")


if __name__ == "__main__":
    main()
