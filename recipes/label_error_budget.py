"""Label error budget: label quality per perturbation of the synthetic world (see docs/labels.md).

    python recipes/label_error_budget.py --kind fixed-object --minutes 2 --seed 101 --out outputs/budget

synthesizes (once; reruns reuse the data) the same sessions with each source switched off in turn and prints
onset F1 / slip F1 / slip MAE (per-finger means of vibeact.metrics) for each source and each labelling setting.
"""

from __future__ import annotations

import argparse
import sys

from vibeact.synth.budget import SOURCES, budget_rows, budget_table, labellings


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--kind", choices=("fixed-object", "moving-object"), action="append", required=True)
    p.add_argument("--minutes", type=float, default=2.0, help="length of the sessions of one row")
    p.add_argument("--session-minutes", type=float, default=3.0)
    p.add_argument("--seed", type=int, default=101)
    p.add_argument("--out", default="outputs/budget")
    p.add_argument("--source", action="append", choices=SOURCES, help="rows to run (default: all)")
    p.add_argument("--labelling", action="append", choices=sorted(labellings()),
                   help="labelling settings to score (default: all)")
    args = p.parse_args(argv)
    try:
        rows = budget_rows(args.kind, args.minutes, args.seed, args.source or list(SOURCES), args.out,
                           args.labelling, session_minutes=args.session_minutes)
    except (ValueError, OSError) as e:
        print(f"label_error_budget: {e}", file=sys.stderr)
        return 2
    print(budget_table(rows))
    return 0


if __name__ == "__main__":
    from vibeact.cli import run_recipe

    raise SystemExit(run_recipe(main))
