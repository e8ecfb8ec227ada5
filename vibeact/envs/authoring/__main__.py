"""``python -m vibeact.envs.authoring <task>``: author a task's grasp and rewrite its JSON."""

from __future__ import annotations

import argparse
import importlib
import json
import sys

from vibeact.envs.authoring import AUTHORS


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m vibeact.envs.authoring", description=__doc__.splitlines()[0])
    ap.add_argument("task", choices=sorted(AUTHORS), help="the task whose assets/grasps/<task>.json is rewritten")
    args = ap.parse_args(argv)
    module = importlib.import_module(AUTHORS[args.task])
    try:
        summary = module.main(args.task) if args.task.endswith("_climb") else module.main()
    except (RuntimeError, ValueError, FileNotFoundError) as err:
        print(f"authoring {args.task}: {err}", file=sys.stderr)
        return 2
    print(json.dumps(summary, indent=2, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
