"""`python -m record ...`: recording-side commands (for now the main job, `demo`)."""

from __future__ import annotations

import argparse
import json
import sys

from mjx_scenes.gl import choose_gl_backend


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m record", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    demo = sub.add_parser("demo", help="build all scenes, scripted grasp-and-lift of every task, pictures")
    demo.add_argument("--tasks", default="all", help="comma-separated task names or 'all'")
    demo.add_argument("--hands", default="all", help="comma-separated hand names or 'all'")
    demo.add_argument("--out", default="outputs/demo", help="output folder (PNGs, summary.json)")
    demo.add_argument("--no-render", action="store_true", help="skip the PNG pictures")
    demo.add_argument("--json", action="store_true", help="print the summary as JSON on stdout")
    args = parser.parse_args(argv)

    backend = "none" if args.no_render else choose_gl_backend()
    from mjx_scenes.hands import HAND_NAMES, get_hand
    from mjx_scenes.tasks import TASK_NAMES, get_task

    from .demo import DemoConfig, format_summary, run_demo

    try:
        tasks = TASK_NAMES if args.tasks == "all" else tuple(get_task(t).name for t in args.tasks.split(","))
        hands = HAND_NAMES if args.hands == "all" else tuple(get_hand(h).name for h in args.hands.split(","))
    except ValueError as e:
        parser.error(str(e))
    if backend == "none" and not args.no_render:
        print("no offscreen GL backend works here (tried egl, osmesa): pictures skipped", file=sys.stderr)
    summary = run_demo(DemoConfig(tasks=tasks, hands=hands, out_dir=args.out, render=backend != "none",
                                  gl_backend=backend))
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(format_summary(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
