"""`python -m eval ...`: closed-loop evaluation of trained nets, and the main job.

  python -m eval pipeline [--task cube_slot] [--demos 40] [--reproductions 16] [--out outputs/pipeline]

  python -m eval reproduce --workdir RUN --data DATA [--n 1024] [--batch 256] [--horizon 100]
                           [--yaw 10] [--seed 0] [--out results/DIR] [--json]
"""

from __future__ import annotations

import argparse
import json
import sys


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m eval", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="command", required=True)
    r = sub.add_parser("reproduce", help="batched closed-loop reproductions in MJX")
    r.add_argument("--workdir", required=True, help="a training workdir (python -m train)")
    r.add_argument("--data", required=True, help="the dataset it was trained on (start windows, frames)")
    r.add_argument("--n", type=int, default=64)
    r.add_argument("--batch", type=int, default=64)
    r.add_argument("--horizon", type=int, default=100)
    r.add_argument("--yaw", type=float, default=0.0)
    r.add_argument("--seed", type=int, default=0)
    r.add_argument("--out", default=None)
    r.add_argument("--cpu-reference", type=int, default=0, help="also run the first K spawns in CPU MuJoCo")
    r.add_argument("--json", action="store_true")
    pl = sub.add_parser("pipeline", help="the main job: scenes -> record -> train -> eval on built-in defaults")
    pl.add_argument("--task", default="cube_slot")
    pl.add_argument("--demos", type=int, default=40)
    pl.add_argument("--epochs", type=int, default=40)
    pl.add_argument("--reproductions", type=int, default=16)
    pl.add_argument("--seed", type=int, default=0)
    pl.add_argument("--out", default="outputs/pipeline")
    pl.add_argument("--no-pictures", action="store_true")
    pl.add_argument("--json", action="store_true")
    args = p.parse_args(argv)
    if args.command == "pipeline":
        from .pipeline import PipelineConfig, format_pipeline, run_pipeline

        s = run_pipeline(PipelineConfig(task=args.task, demos=args.demos, epochs=args.epochs,
                                        reproductions=args.reproductions, seed=args.seed, out=args.out,
                                        pictures=not args.no_pictures), progress=not args.json)
        print(json.dumps(s, indent=1) if args.json else format_pipeline(s))
        return 0
    from .run import EvalConfig, evaluate

    try:
        s = evaluate(args.workdir, args.data, EvalConfig(args.n, args.batch, args.horizon, args.yaw, None, args.seed),
                     args.out, progress=not args.json, cpu_reference=args.cpu_reference)
    except (ValueError, FileNotFoundError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    s.pop("records")
    if args.json:
        print(json.dumps(s, indent=1))
    else:
        print(f"{s['task']} ({s['hand']}): {s['successes']}/{s['n']} = {100 * s['success_rate']:.1f} % success"
              f" [95 % {100 * s['wilson95'][0]:.1f}, {100 * s['wilson95'][1]:.1f}]; outcomes {s['outcomes']};"
              f" {s['seconds']} s ({s['compile_s']} s compile, {s['reproductions_per_s']} reproductions/s, {s['backend']})")
        if "cpu_reference" in s:
            c = s["cpu_reference"]
            print(f"CPU MuJoCo reference on the first {c['n']} spawns: success {100 * c['success_rate']:.1f} %"
                  f" [{100 * c['wilson95'][0]:.1f}, {100 * c['wilson95'][1]:.1f}], per-env outcome agreement"
                  f" {100 * c['agreement']:.1f} % ({c['seconds']} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
