"""The ``vibeact`` command line: thin wrappers over library functions.

A failure of the library (bad input, a missing file, an unusable configuration) ends a command with one line on
stderr and exit status 2; ``--debug`` shows the traceback instead.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from vibeact import __version__
from vibeact.errors import VibeactDataError
from vibeact.tactile import DEFAULT_PARAMS

#: What the library raises for bad input or an unusable set-up (OSError: missing / existing files, devices;
#: ImportError: an optional extra not installed; RuntimeError: a device that fails).
USER_ERRORS = (VibeactDataError, ValueError, IndexError, OSError, ImportError, RuntimeError)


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


def _ray_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--ray", default=None, metavar="ADDRESS",
                   help="run the tasks on a Ray cluster: auto, HOST:PORT, or local (a Ray instance on this machine); "
                        "wins over --workers")


def _open(args):
    from vibeact.data.dataset import open_dataset

    return open_dataset(args.repo_id, args.root, args.revision)


def cmd_ingest(args) -> None:
    from vibeact.data.ingest import ingest

    r = ingest(args.raw, args.repo_id, args.root, fps=args.fps, max_clock_offset_s=args.max_clock_offset,
               workers=args.workers, ray=args.ray)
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
                           object_assets=assets, workers=args.workers, ray=args.ray, onsets=onsets)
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
                       workers=args.workers, ray=args.ray)
    print(f"{args.out}: {len(paths)} {args.kind} sessions ({args.minutes:g} min, seed {args.seed})")


def cmd_viz(args) -> None:
    from vibeact.viz.episode import visualize_episode

    report, path = visualize_episode(args.repo_id, args.root, args.episode, checkpoint=args.checkpoint,
                                     save=args.save, serve=args.serve, revision=args.revision,
                                     prediction_stride=args.prediction_stride)
    print(report.table())
    if path is not None:
        print(f"wrote {path}: open it with `rerun {path}`")


def parse_deploy_config(argv: list[str]):
    """``vibeact deploy`` arguments → :class:`~vibeact.deploy.runtime.DeployConfig`, parsed by draccus as
    LeRobot's ``lerobot-record`` is (``--robot.arm_ip=...``, ``--config_path=run.yaml``)."""
    import draccus

    from vibeact.deploy.runtime import DeployConfig

    try:
        return draccus.parse(DeployConfig, args=argv, prog="vibeact deploy")
    except draccus.utils.ParsingError as exc:
        cause = exc.__cause__
        if isinstance(cause, USER_ERRORS):  # a __post_init__ check: its message says what is wrong
            raise cause from exc
        raise ValueError(f"vibeact deploy: {exc}") from exc


def cmd_deploy(args) -> None:
    from vibeact.deploy.runtime import deploy

    print(deploy(parse_deploy_config(args.rest)).table())


def cmd_validate(args) -> None:
    from vibeact.data.validate import validate_dataset

    report = validate_dataset(args.root)
    print(report.table())
    if not report.ok:
        raise VibeactDataError(f"{len(report.problems)} problem(s) found (listed above)", file=args.root)


def cmd_attach_audio(args) -> None:
    from vibeact.data.attach import attach_audio
    from vibeact.data.dataset import open_dataset

    report = attach_audio(args.root, args.sources, repo_id=args.repo_id)
    open_dataset(args.repo_id, args.root)  # the result opens as a vibeact dataset
    print(report.table())


def cmd_demo(args) -> None:
    from vibeact.demo import run_demo

    try:
        args.out.mkdir(parents=True, exist_ok=True)  # before minutes of synthesis, not after
    except OSError as exc:
        raise ValueError(f"{args.out}: cannot make the --out folder ({exc.strerror})") from exc
    run_demo(args.out)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="vibeact", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--version", action="version", version=f"vibeact {__version__}")
    parser.add_argument("--debug", action="store_true", help="show the traceback of a failure")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("ingest", help="raw teleop sessions -> one LeRobot dataset with audio")
    p.add_argument("raw", nargs="+", type=Path, help="session folders, or folders of session folders")
    p.add_argument("--repo-id", required=True)
    p.add_argument("--root", type=Path, required=True)
    p.add_argument("--fps", type=int, default=100)
    p.add_argument("--max-clock-offset", type=float, default=1.0, help="largest audio clock offset [s]")
    p.add_argument("--workers", type=int, default=1, help="sessions staged in parallel")
    _ray_arg(p)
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
    _ray_arg(p)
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
    _ray_arg(p)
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

    p = sub.add_parser("deploy", add_help=False,
                       help="run a policy with the tactile estimator in the loop (draccus flags, see deploy --help)")
    p.set_defaults(func=cmd_deploy, passthrough=True)

    p = sub.add_parser("validate", help="check a dataset: parquet vs metadata, audio files, spans, label provenance")
    p.add_argument("--repo-id", required=True)
    p.add_argument("--root", type=Path, required=True)
    p.set_defaults(func=cmd_validate)

    p = sub.add_parser("attach-audio", help="re-attach audio + vibeact metadata to a dataset lerobot-edit-dataset made")
    p.add_argument("--repo-id", required=True)
    p.add_argument("--root", type=Path, required=True, help="the LeRobot-edited dataset")
    p.add_argument("--from", dest="sources", type=Path, action="append", required=True, metavar="ORIGINAL",
                   help="the vibeact dataset(s) it was made from (repeat for a merge)")
    p.set_defaults(func=cmd_attach_audio)

    p = sub.add_parser("demo", help="generate, ingest and describe a small dataset")
    p.add_argument("--out", type=Path, default=Path("outputs/demo"))
    p.set_defaults(func=cmd_demo)

    for p in sub.choices.values():  # --debug also after the subcommand (SUPPRESS: never resets a --debug before it)
        p.add_argument("--debug", action="store_true", default=argparse.SUPPRESS, help=argparse.SUPPRESS)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args, rest = parser.parse_known_args(argv)
    if rest and not getattr(args, "passthrough", False):
        parser.error(f"unrecognized arguments: {' '.join(rest)}")
    args.rest = rest
    try:
        args.func(args)
    except USER_ERRORS as exc:
        if args.debug:
            raise
        print(f"error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    return 0


def run_recipe(recipe_main, argv: list[str] | None = None) -> int:
    """A recipe's ``__main__``: the library's errors end it with one line on stderr and exit status 2, as the
    ``vibeact`` commands do (``--debug`` anywhere in the arguments shows the traceback)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in argv
    argv = [a for a in argv if a != "--debug"]
    try:
        result = recipe_main(argv)
    except USER_ERRORS as exc:
        if debug:
            raise
        print(f"error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    return result if isinstance(result, int) else 0


if __name__ == "__main__":
    sys.exit(main())
