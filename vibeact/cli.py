"""The ``vibeact`` command line: thin wrappers over library functions."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from vibeact.errors import VibeactDataError
from vibeact.tactile import DEFAULT_PARAMS


def _episodes(text: str) -> list[int]:
    """``0,2,5-7`` → [0, 2, 5, 6, 7]."""
    out: list[int] = []
    for part in filter(None, text.split(",")):
        a, _, b = part.partition("-")
        out.extend(range(int(a), int(b) + 1) if b else [int(a)])
    return out


def _dataset_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--repo-id", required=True)
    p.add_argument("--root", type=Path, default=None)
    p.add_argument("--revision", default=None)


def _open(args):
    from vibeact.data.dataset import open_dataset

    return open_dataset(args.repo_id, args.root, args.revision)


def cmd_ingest(args) -> None:
    from vibeact.data.ingest import ingest

    r = ingest(args.raw, args.repo_id, args.root, fps=args.fps, max_clock_offset_s=args.max_clock_offset)
    print(f"{r.root}: {r.sessions} sessions ({r.resumed_sessions} resumed), {r.episodes} episodes, "
          f"{r.frames} frames, {r.audio_seconds:.1f} s audio, {r.wall_seconds:.1f} s "
          f"({r.realtime_factor:.0f}x real time), {len(r.warnings)} warnings")


def cmd_info(args) -> None:
    from vibeact.data.info import describe

    print(describe(_open(args), max_episodes=args.max_episodes))


def cmd_push(args) -> None:
    from vibeact.data.hub import push_dataset

    plan = push_dataset(args.root, args.repo_id, private=args.private, branch=args.branch)
    print(f"pushed {len(plan.operations)} files to {plan.repo_id} at {plan.commit_oid}, tags {', '.join(plan.tags)}")


def cmd_split(args) -> None:
    from vibeact.data.tools import split_dataset

    splits = {name: _episodes(eps) for name, _, eps in (s.partition("=") for s in args.split)}
    for name, root in split_dataset(_open(args), splits, args.out).items():
        print(f"{name}: {root}")


def cmd_delete(args) -> None:
    from vibeact.data.tools import delete_episodes

    print(delete_episodes(_open(args), _episodes(args.episodes), args.out, args.out_repo_id))


def cmd_merge(args) -> None:
    from vibeact.data.dataset import open_dataset
    from vibeact.data.tools import merge_datasets

    sources = [open_dataset(rid, root) for rid, _, root in (s.partition("@") for s in args.sources)]
    print(merge_datasets(sources, args.out, args.out_repo_id))


def cmd_label(args) -> None:
    from vibeact.clone.label import label_dataset
    from vibeact.clone.replay import ReplayParams
    from vibeact.tactile import TactileParams

    assets = {name: Path(path) for name, _, path in (a.partition("=") for a in args.object_asset)}
    params = TactileParams(slip_threshold=args.slip_threshold, m_max=args.m_max)
    onsets = None
    if args.onsets == "audio":
        from vibeact.clone.onsets import OnsetParams

        onsets = OnsetParams() if args.onset_window is None else OnsetParams(window_s=args.onset_window)
    report = label_dataset(_open(args), args.out, replay=ReplayParams(contacts=args.contacts), params=params,
                           object_assets=assets, workers=args.workers, onsets=onsets)
    print(f"{report.root}: content version {report.content_version}, {report.episodes} episodes "
          f"({report.resumed} resumed), {report.frames} frames in {report.wall_seconds:.1f} s "
          f"({report.realtime_factor:.0f}x real time)\n")
    print(report.table())


def cmd_label_quality(args) -> None:
    from vibeact.clone.quality import label_quality

    print(label_quality(_open(args), tolerance=args.tolerance).table())


def cmd_synth(args) -> None:
    from vibeact.synth.session import synthesize

    paths = synthesize(args.kind, args.minutes, args.seed, args.out, session_seconds=args.session_minutes * 60.0,
                       workers=args.workers)
    print(f"{args.out}: {len(paths)} {args.kind} sessions ({args.minutes:g} min, seed {args.seed})")


def cmd_viz(args) -> None:
    from vibeact.viz.episode import visualize_episode

    report, path = visualize_episode(args.repo_id, args.root, args.episode, checkpoint=args.checkpoint,
                                     save=args.save, serve=args.serve, revision=args.revision,
                                     prediction_stride=args.prediction_stride)
    print(report.table())
    if path is not None:
        print(f"wrote {path}: open it with `rerun {path}`")


def cmd_deploy(args) -> None:
    from vibeact.deploy.runtime import RealConfig, deploy

    given = {"arm_ip": args.arm_ip, "hand_port": args.hand_port, "mic_device": args.mic_device}
    real = RealConfig(**{k: v for k, v in given.items() if v is not None})
    summary = deploy(args.policy, args.estimator, backend=args.backend, task=args.task,
                     tactile_source=args.tactile_source, episodes=args.episodes, record_dir=args.record,
                     repo_id=args.repo_id, root=args.root, viz=args.viz, variant=args.variant,
                     smoother=args.smoother, seed=args.seed, episode_steps=args.episode_steps, real=real)
    print(summary.table())


def cmd_demo(args) -> None:
    from vibeact.demo import run_demo

    run_demo(args.out)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="vibeact", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("ingest", help="raw teleop sessions -> one LeRobot dataset with audio")
    p.add_argument("raw", nargs="+", type=Path, help="session folders, or folders of session folders")
    p.add_argument("--repo-id", required=True)
    p.add_argument("--root", type=Path, required=True)
    p.add_argument("--fps", type=int, default=100)
    p.add_argument("--max-clock-offset", type=float, default=1.0, help="largest audio clock offset [s]")
    p.set_defaults(func=cmd_ingest)

    p = sub.add_parser("info", help="episodes, duration, features, audio, versions, history")
    _dataset_args(p)
    p.add_argument("--max-episodes", type=int, default=20)
    p.set_defaults(func=cmd_info)

    p = sub.add_parser("push", help="upload to the Hub, tag v3.0 and the content version")
    p.add_argument("--repo-id", required=True)
    p.add_argument("--root", type=Path, required=True)
    p.add_argument("--private", action="store_true", default=None)
    p.add_argument("--branch", default=None)
    p.set_defaults(func=cmd_push)

    p = sub.add_parser("split", help="split by episodes into new datasets under --out")
    _dataset_args(p)
    p.add_argument("--split", action="append", required=True, metavar="NAME=EPISODES", help="e.g. train=0-7")
    p.add_argument("--out", type=Path, required=True)
    p.set_defaults(func=cmd_split)

    p = sub.add_parser("delete", help="write a copy without some episodes")
    _dataset_args(p)
    p.add_argument("--episodes", required=True, help="e.g. 0,3,5-7")
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--out-repo-id", default=None)
    p.set_defaults(func=cmd_delete)

    p = sub.add_parser("merge", help="concatenate datasets into a new one")
    p.add_argument("sources", nargs="+", metavar="REPO_ID@ROOT")
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--out-repo-id", required=True)
    p.set_defaults(func=cmd_merge)

    p = sub.add_parser("label", help="replay in the clone and write per-finger contact/slip labels (new version)")
    _dataset_args(p)
    p.add_argument("--out", type=Path, default=None, help="new dataset root (default <root>_v<version>)")
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--slip-threshold", type=float, default=DEFAULT_PARAMS.slip_threshold,
                   help="slip presence threshold [m/s]")
    p.add_argument("--m-max", type=float, default=DEFAULT_PARAMS.m_max, help="slip magnitude clip [m/s]")
    p.add_argument("--contacts", choices=("fingertips", "all"), default="fingertips",
                   help="contacts kept in the replay model")
    p.add_argument("--object-asset", action="append", default=[], metavar="NAME=MJCF",
                   help="use this MJCF for an object instead of assets/objects/NAME.xml")
    p.add_argument("--onsets", choices=("clone", "audio"), default="clone",
                   help="contact onsets as the clone finds them, or moved to the fingertip audio's impact")
    p.add_argument("--onset-window", type=float, default=None,
                   help="audio onset search window, both sides [s] (default: OnsetParams.window_s)")
    p.set_defaults(func=cmd_label)

    p = sub.add_parser("label-quality", help="clone labels against the world truth of a synthetic dataset")
    _dataset_args(p)
    p.add_argument("--tolerance", type=int, default=1, help="onset matching tolerance [frames]")
    p.set_defaults(func=cmd_label_quality)

    p = sub.add_parser("synth", help="synthetic rig: raw teleop sessions (recording format) with ground truth")
    p.add_argument("--kind", choices=("fixed-object", "moving-object"), required=True)
    p.add_argument("--minutes", type=float, required=True, help="total length of the sessions")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, required=True, help="folder that receives one folder per session")
    p.add_argument("--session-minutes", type=float, default=3.0, help="length of one session")
    p.add_argument("--workers", type=int, default=1, help="sessions synthesized in parallel")
    p.set_defaults(func=cmd_synth)

    p = sub.add_parser("viz", help="show one episode in rerun: audio, spectrograms, labels, joints, clone scene")
    _dataset_args(p)
    p.add_argument("--episode", type=int, required=True)
    p.add_argument("--checkpoint", default=None, help="estimator checkpoint folder or Hub id: log its predictions")
    p.add_argument("--prediction-stride", type=int, default=1, help="predict every k-th frame")
    out = p.add_mutually_exclusive_group()
    out.add_argument("--save", type=Path, default=None, help="write an .rrd file instead of spawning a viewer")
    out.add_argument("--serve", action="store_true", help="serve gRPC + web viewer (remote machines)")
    p.set_defaults(func=cmd_viz)

    p = sub.add_parser("deploy", help="run a policy with the tactile estimator in the loop (sim or real rig)")
    p.add_argument("--policy", default=None, help="policy zip (recipes/train_policy.py); none: zero action")
    p.add_argument("--estimator", default=None, help="estimator checkpoint folder or Hub id")
    p.add_argument("--backend", choices=("sim", "real"), default="sim")
    p.add_argument("--task", default=None, help="default: the policy's own task (else cube_rotation)")
    p.add_argument("--tactile-source", choices=("estimated", "simulated", "none"), default="estimated")
    p.add_argument("--variant", default=None, help="the policy's tactile variant (default: from the policy)")
    p.add_argument("--smoother", action="store_true", help="smooth the estimated slip magnitude")
    p.add_argument("--episodes", type=int, default=1)
    p.add_argument("--episode-steps", type=int, default=None)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--record", type=Path, default=None,
                   help="write the run as a raw recording folder here (atomic: a crash leaves <dir>.partial; a robot "
                        "run cannot be resumed, the ingest into --repo-id/--root can)")
    p.add_argument("--repo-id", default=None, help="with --record: ingest the recording as this dataset")
    p.add_argument("--root", type=Path, default=None)
    p.add_argument("--viz", action="store_true", help="log the live run to rerun")
    p.add_argument("--arm-ip", default=None, help="real backend: the xArm's address")
    p.add_argument("--hand-port", default=None, help="real backend: the LEAP hand's serial port")
    p.add_argument("--mic-device", default=None, help="real backend: sounddevice input (name or index)")
    p.set_defaults(func=cmd_deploy)

    p = sub.add_parser("demo", help="generate, ingest and describe a small dataset")
    p.add_argument("--out", type=Path, default=Path("outputs/demo"))
    p.set_defaults(func=cmd_demo)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        args.func(args)
    except (VibeactDataError, FileExistsError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
