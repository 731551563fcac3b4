"""`python -m eval ...`: closed-loop evaluation of trained nets, and the main job.

python -m eval pipeline [--task cube_slot] [--demos 40] [--reproductions 16] [--out outputs/pipeline]

python -m eval reproduce --workdir RUN [--data DATA] [--n 64] [--batch 64] [--horizon 0]
                         [--yaw 0] [--spawn uniform|grid] [--seed 0] [--backend mjx|cpu|auto]
                         [--wrist-max-speed 1] [--wrist-max-turn 360] [--out DIR] [--render 0]
                         [--cpu-reference 0] [--json]
    defaults shown (eval.run.EvalConfig's); --horizon 0: 1.2 x the dataset's longest demo;
    --wrist-max-turn in deg/s, as EvalConfig.wrist_max_turn_deg and SceneConfig.wrist_max_turn_deg

python -m eval sweep --run [LABEL=]RUN[@DATA] [--run ...] [--yaw 0] [--seeds 0]
                     [--n 64] [--batch 64] --out DIR [--finished-only] [--json]
    resumable: a condition whose folder holds summary.json is read back, not redone;
    with n below the batch, batch // n conditions of one run share each chunk

python -m eval select --workdir RUN --workdir RUN2 [...] [--data DATA] [--starts train|valid]
                      [--servo default,off,imported[:FAR],only] [--n 64] [--out DIR] [--json]
    rollout-based selection among candidate runs (and loop settings) from their training starts; prints
    the chosen run and the complete `eval reproduce` flags of its setting

python -m eval diagnose --workdir RUN [--data DATA] [--envs 4] [--out DIR] [--json]
    why reproductions fail: K envs step by step beside the nearest demo (frozen-finger sum against the
    release threshold, distance to the reference, where each failure begins), teacher-forced against
    free-running error on the held-out demos, and a plot

python -m eval dagger --workdir RUN --out DIR [--iterations 1] [--expert demos|planner] [--json]
    DAgger for the manip net: closed-loop rollouts labelled by the demos (or the place planner), the net
    retrained on them; each iteration a complete run under DIR/iter_<k>/

python -m eval sensitivity --workdir RUN [--n 64] [--shifts 1e-6,1e-4,1e-3] [--out F] [--json]
    per-env outcome agreement between the spawns and the same spawns moved by each shift: the
    ceiling any per-env parity check (MJX vs CPU MuJoCo) can reach with these nets

python -m eval grasp-quality [DATASET ...] [--results DIR ...] [--thesis-qhull DIR] [--mu 0.5] [--edges 4]
                             [--free] [--json]
    force closure and the Ferrari-Canny epsilon at the grasp: replayed demos, an evaluation's records,
    or the thesis' own force-closure files (fcN.txt, Qhull input), re-judged as published

multi-host (reproduce, sweep; the same command on every host): --coordinator HOST:PORT --num-processes N --process-id I
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from record.cli_errors import (
    float_list,
    int_list,
    main_guard,
    nonnegative_float,
    nonnegative_int,
    positive_int,
)
from train import distributed

from .flags import EXPERTS, POLICIES, SELECT_STARTS, START_SETS, physics_flags, solver_overrides


def _hands() -> tuple[str, ...]:
    from mjx_scenes.hands import HAND_NAMES

    return HAND_NAMES


def _tasks() -> tuple[str, ...]:
    from mjx_scenes.tasks import TASK_NAMES

    return TASK_NAMES


def _eval_flags(p: argparse.ArgumentParser) -> None:
    p.add_argument("--n", type=positive_int, default=64, help="reproductions (per condition)")
    p.add_argument("--batch", type=positive_int, default=64, help="envs per jitted chunk, sharded over the devices")
    p.add_argument(
        "--horizon",
        type=nonnegative_int,
        default=0,
        help="control steps (0.2 s each); 0 (default): 1.2 x the dataset's longest demo",
    )
    p.add_argument(
        "--policy",
        choices=POLICIES,
        default=None,
        help="the closed loop (eval.policies): grounded (default where the manip net has a release "
        "head) or thesis (the thesis' loop, echoed channels, release by channel drift)",
    )
    p.add_argument(
        "--event-threshold",
        type=float,
        default=0.5,
        help="grounded loop: the event heads' probability at which the hand closes / lets go",
    )
    p.add_argument(
        "--latch-close",
        action="store_true",
        help="grounded loop: keep the close decision once the head makes it and hold the wrist until "
        "the hand is still (eval.policies.GroundedLoop.latch_close)",
    )
    p.add_argument(
        "--latch-release",
        action="store_true",
        help="grounded loop: likewise for the release (measured: bottle 31 -> 96 of 192, cube 132 -> "
        "104 of 320; task-dependent, off by default)",
    )
    p.add_argument(
        "--keypose",
        type=keypose_arg,
        default=None,
        metavar="FAR,NEAR,ARRIVE|off|only",
        help="grounded loop: the keypose servo's distances in m (default 0.20,0.03,0.005): from FAR of "
        "the demos' grasp / release pose the wrist blends to it, fully from NEAR; within ARRIVE "
        "and still the event is decided. off: the nets alone; only: the servo everywhere, the "
        "nets' poses unused (a baseline for what the nets add; eval.policies.GroundedLoop)",
    )
    p.add_argument(
        "--keypose-imported",
        action="store_true",
        help="grounded loop: servo to the keyposes of imported demos too (record import-thesis: their "
        "grasps were flagged by the thesis' VE; measured on its human sets from 20 cm: hammer 51 -> 21, "
        "can 42 -> 1, knife 0 -> 16 of 64, so off by default; eval select --servo chooses per run)",
    )
    p.add_argument(
        "--temporal-ensemble",
        action="store_true",
        help="nets trained with model.chunk > 1: execute the mean of every chunk's prediction for the "
        "step (ACT's temporal ensembling) instead of the newest window's next pose",
    )
    p.add_argument(
        "--backend",
        choices=("auto", "mjx", "cpu"),
        default="mjx",
        help="mjx (batched; GPUs), cpu (CPU MuJoCo one env at a time, the same policy: faster than "
        "MJX without a GPU), auto (cpu where JAX has only the CPU)",
    )
    p.add_argument(
        "--pos-range", type=nonnegative_float, default=None, help="spawn position range ± in m (default the task's)"
    )
    p.add_argument("--spawn", choices=("uniform", "grid"), default="uniform")
    p.add_argument(
        "--wrist-max-speed",
        type=float,
        default=1.0,
        help="m/s the wrist may follow the nets' commands at (inf: snap to each, as the thesis)",
    )
    p.add_argument("--wrist-max-turn", type=float, default=360.0, help="deg/s, likewise for its orientation")
    physics_flags(p)
    p.add_argument("--hand", default=None, choices=_hands(), help="the hand model (default: the dataset's)")
    p.add_argument("--render", type=nonnegative_int, default=0, help="MP4s of the first K envs (needs --out)")
    p.add_argument("--cpu-reference", type=nonnegative_int, default=0, help="also run the first K spawns in CPU MuJoCo")
    p.add_argument(
        "--trajectories",
        type=nonnegative_int,
        default=0,
        help="save the first K envs' states and the nearest-spawn demo (trajectories.npz, needs --out)",
    )
    distributed.add_flags(p)
    p.add_argument("--json", action="store_true")


def keypose_arg(v: str) -> tuple[float, float, float]:
    """--keypose FAR,NEAR,ARRIVE (metres), off, or only (the baseline: the servo everywhere)."""
    from .flags import KEYPOSE_OFF, KEYPOSE_ONLY, check_keypose

    if v.strip().lower() == "off":
        return KEYPOSE_OFF
    if v.strip().lower() == "only":
        return KEYPOSE_ONLY
    try:
        far, near, arrive = (float(x) for x in v.split(","))
        check_keypose(far, near, arrive)
    except ValueError as e:
        msg = str(e) if "keypose" in str(e) else "expected FAR,NEAR,ARRIVE in metres (e.g. 0.20,0.03,0.005) or off"
        raise argparse.ArgumentTypeError(f"{v!r}: {msg}") from None
    return far, near, arrive


def servo_list(v: str) -> tuple[str, ...]:
    """--servo default,off,imported[:FAR],only (eval select): distinct settings (eval.flags.servo_fields)."""
    from .flags import SERVO_CHOICES, servo_fields

    names = tuple(dict.fromkeys(x.strip().lower() for x in v.split(",") if x.strip()))
    if not names:
        raise argparse.ArgumentTypeError(f"{v!r}: expected a comma-separated list of {', '.join(SERVO_CHOICES)}")
    for x in names:
        try:
            servo_fields(x)
        except ValueError as e:
            raise argparse.ArgumentTypeError(f"{v!r}: {e}") from None
    return names


def keypose_fields(k: tuple[float, float, float] | None) -> dict[str, float]:
    """EvalConfig's keypose fields from the flag (absent: the defaults; the thesis loop refuses others)."""
    from .flags import keypose_dict

    return {} if k is None else keypose_dict(k)


def eval_config(args: argparse.Namespace, **kw):
    from .run import EvalConfig

    return EvalConfig(
        n=args.n,
        batch=args.batch,
        horizon=args.horizon,
        policy=args.policy,
        event_threshold=args.event_threshold,
        temporal_ensemble=args.temporal_ensemble,
        latch_close=args.latch_close,
        latch_release=args.latch_release,
        **keypose_fields(args.keypose),
        keypose_imported=args.keypose_imported,
        pos_range=args.pos_range,
        spawn=args.spawn,
        backend=args.backend,
        wrist_max_speed=args.wrist_max_speed,
        wrist_max_turn_deg=args.wrist_max_turn,
        **solver_overrides(args),
        **kw,
    )


def _format_reproduce(s: dict) -> str:
    lines = [
        f"{s['task']} ({s['hand']}): {s['successes']}/{s['n']} = {100 * s['success_rate']:.1f} % success"
        f" [95 % {100 * s['wilson95'][0]:.1f}, {100 * s['wilson95'][1]:.1f}]; outcomes {s['outcomes']};"
        f" {s['seconds']} s ({s['compile_s']} s compile, {s['reproductions_per_s']} reproductions/s,"
        f" {s['devices']} {s['backend']} device(s))"
    ]
    if "by_start" in s:  # the sample size that counts: the envs of one start mostly share their fate
        lines.append(f"start demos with a success: {s['starts_succeeding']} of {len(s['by_start'])}")
    if "cpu_reference" in s:
        c = s["cpu_reference"]
        lines.append(
            f"CPU MuJoCo reference on the first {c['n']} spawns: success {100 * c['success_rate']:.1f} %"
            f" [{100 * c['wilson95'][0]:.1f}, {100 * c['wilson95'][1]:.1f}], per-env outcome agreement"
            f" {100 * c['agreement']:.1f} % ({c['seconds']} s)"
        )
    for v in s.get("videos", []):
        lines.append(f"video: {v}")
    return "\n".join(lines)


def _format_dagger(s: dict) -> str:
    lines = [f"DAgger from {s['workdir']} ({s['horizon']} steps a rollout, {s['seconds']} s)"]
    for r in s["rounds"]:
        ro = r["rollouts"]
        lines.append(
            f"  iter {r['iteration']}: {ro['rollouts']} rollouts ({ro['successes']} succeeded), "
            f"{r['added_windows']} windows added, manip net {r['manip_epochs']} epochs, "
            f"valid {r['manip_valid']} -> {r['workdir']}"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m eval", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    sub = p.add_subparsers(dest="command", required=True)
    r = sub.add_parser("reproduce", help="batched closed-loop reproductions in MJX")
    r.add_argument("--workdir", required=True, help="a training workdir (python -m train)")
    r.add_argument(
        "--data", default=None, help="the dataset (start windows, frames); default: the one it was trained on"
    )
    r.add_argument("--yaw", type=float, default=0.0, help="spawn yaw range ± in degrees")
    r.add_argument("--seed", type=int, default=0)
    r.add_argument("--out", default=None)
    r.add_argument(
        "--starts",
        choices=START_SETS,
        default="test",
        help="whose first 10 rows start the envs: the run's held-out test demos (default), its validation "
        "or its training demos",
    )
    _eval_flags(r)
    sl = sub.add_parser(
        "select",
        help="rollout-based selection: each candidate run reproduced from its training "
        "(or validation) starts, the best kept (candidates trained with one split_seed)",
    )
    sl.add_argument("--workdir", action="append", required=True, help="a candidate training workdir (repeat the flag)")
    sl.add_argument("--data", default=None, help="the dataset; default: the one the first candidate was trained on")
    sl.add_argument("--seed", type=int, default=0)
    sl.add_argument(
        "--starts",
        choices=SELECT_STARTS,
        default="train",
        help="whose first 10 rows judge the candidates: the training demos (default) or the validation demos",
    )
    sl.add_argument("--out", default=None, help="folder for selection.json and each candidate's records")
    sl.add_argument(
        "--servo",
        type=servo_list,
        default=("default",),
        metavar="default,off,imported[:FAR],only",
        help="also judge each candidate under these loop settings: default (as the flags say), off (the "
        "nets alone, --keypose off), imported[:FAR] (--keypose-imported, the servo from FAR m), only "
        "(the keyposes alone, imported ones too); the chosen one's flags are reported",
    )
    _eval_flags(sl)
    sw = sub.add_parser("sweep", help="a grid of conditions (runs x yaw ranges x seeds), resumable, with a plot")
    sw.add_argument("--run", action="append", required=True, metavar="[LABEL=]WORKDIR[@DATA]")
    sw.add_argument(
        "--yaw", type=float_list, default=[0.0], help="comma-separated spawn yaw ranges ± (deg), e.g. 0,5,10,15,20,30"
    )
    sw.add_argument("--seeds", type=int_list, default=[0], help="comma-separated seeds")
    sw.add_argument("--out", required=True)
    sw.add_argument(
        "--finished-only",
        action="store_true",
        help="run nothing: report the conditions already finished in --out, list the rest",
    )
    _eval_flags(sw)
    dg = sub.add_parser(
        "diagnose",
        help="why reproductions fail: K envs step by step beside the nearest demo, "
        "teacher-forced vs free-running prediction on the held-out demos, a plot",
    )
    dg.add_argument("--workdir", required=True)
    dg.add_argument("--data", default=None)
    dg.add_argument(
        "--envs", type=positive_int, default=4, help="envs to trace (CPU MuJoCo, the run's policy function)"
    )
    dg.add_argument("--yaw", type=float, default=0.0)
    dg.add_argument("--seed", type=int, default=0)
    dg.add_argument("--out", default=None, help="folder for diagnose.json and diagnose.png")
    _eval_flags(dg)
    da = sub.add_parser(
        "dagger",
        help="DAgger for the manip net: closed-loop rollouts from the training demos' "
        "own starts, labelled by those demos, the manip net retrained on them (eval.dagger)",
    )
    da.add_argument("--workdir", required=True, help="the trained run to start from")
    da.add_argument("--data", default=None)
    da.add_argument("--out", required=True, help="folder for iter_<k>/ (complete runs) and dagger.json")
    da.add_argument("--iterations", type=positive_int, default=1)
    da.add_argument(
        "--expert",
        choices=EXPERTS,
        default="demos",
        help="who labels the loop's states: the rollout's own demo, or the place planner (the synthetic "
        "demonstrator's rule: over the demos' release pose, down, let go)",
    )
    da.add_argument("--horizon", type=nonnegative_int, default=0, help="control steps a rollout; 0: from the demos")
    da.add_argument(
        "--fine-tune",
        action="store_true",
        help="retrain each round's manip net from the previous round's, not from a fresh initialisation",
    )
    da.add_argument("--json", action="store_true")
    da.set_defaults(coordinator=None)
    se = sub.add_parser("sensitivity", help="per-env outcome agreement when each spawn moves by a tiny shift")
    se.add_argument("--workdir", required=True)
    se.add_argument("--data", default=None)
    se.add_argument("--yaw", type=float, default=0.0)
    se.add_argument("--seed", type=int, default=0)
    se.add_argument("--shifts", type=float_list, default=[1e-6, 1e-4, 1e-3], help="comma-separated spawn shifts, m")
    se.add_argument("--out", default=None, help="also write the JSON here")
    _eval_flags(se)
    gq = sub.add_parser("grasp-quality", help="force closure and epsilon at the grasp, for datasets or results")
    gq.add_argument("datasets", nargs="*", help="dataset folders (replayed in CPU MuJoCo up to the grasp)")
    gq.add_argument("--results", action="append", default=[], help="a reproduce or sweep output folder")
    gq.add_argument(
        "--thesis-qhull",
        action="append",
        default=[],
        metavar="DIR",
        help="a folder of the thesis' force-closure files (fcN.txt, Qhull input, §2.1.9): each judged"
        " as written (origin row included), as the thesis' criterion ran",
    )
    gq.add_argument("--mu", type=nonnegative_float, default=0.5, help="friction coefficient (0: frictionless)")
    gq.add_argument("--edges", type=positive_int, default=4, help="edges per friction cone")
    gq.add_argument("--free", action="store_true", help="replay with the object free (default: pinned until the grasp)")
    gq.add_argument("--demos", type=nonnegative_int, default=0, help="only the first N demos of each dataset (0: all)")
    gq.add_argument("--json", action="store_true")
    pl = sub.add_parser("pipeline", help="the main job: scenes -> record -> train -> eval on built-in defaults")
    pl.add_argument("--task", default="cube_slot", choices=_tasks())
    pl.add_argument("--demos", type=positive_int, default=40)
    pl.add_argument("--epochs", type=positive_int, default=80)
    pl.add_argument("--reproductions", type=positive_int, default=16)
    pl.add_argument(
        "--horizon", type=nonnegative_int, default=0, help="control steps; 0 (default): from the demos' length"
    )
    pl.add_argument("--seed", type=int, default=0)
    pl.add_argument(
        "--candidates",
        type=positive_int,
        default=1,
        help="nets trained (seeds seed..seed+K-1, one split); the best from the --select-starts is "
        "evaluated (eval select). 1: no selection",
    )
    pl.add_argument("--select-reproductions", type=positive_int, default=8, help="reproductions a candidate")
    pl.add_argument(
        "--select-starts",
        choices=SELECT_STARTS,
        default="train",
        help="whose starts judge the candidates (never the test demos'): the training demos' (default; "
        "many more than the validation demos)",
    )
    pl.add_argument(
        "--backend",
        choices=("auto", "mjx", "cpu"),
        default="auto",
        help="the reproductions' simulator (eval reproduce --backend); auto: CPU MuJoCo without a GPU",
    )
    pl.add_argument("--out", default="outputs/pipeline")
    pl.add_argument("--no-pictures", action="store_true")
    pl.add_argument("--json", action="store_true")
    args = p.parse_args(argv)
    if args.command == "pipeline":
        from .pipeline import PipelineConfig, format_pipeline, run_pipeline

        try:
            s = run_pipeline(
                PipelineConfig(
                    task=args.task,
                    demos=args.demos,
                    epochs=args.epochs,
                    reproductions=args.reproductions,
                    horizon=args.horizon,
                    seed=args.seed,
                    candidates=args.candidates,
                    select_reproductions=args.select_reproductions,
                    select_starts=args.select_starts,
                    backend=args.backend,
                    out=args.out,
                    pictures=not args.no_pictures,
                ),
                progress=not args.json,
            )
        except (ValueError, FileNotFoundError) as e:
            print(f"error: {e}", file=sys.stderr)
            return 1
        print(json.dumps(s, indent=1) if args.json else format_pipeline(s))
        return 0
    if args.command == "grasp-quality":
        from .grasp_report import format_grasp_report, grasp_report

        try:
            s = grasp_report(
                args.datasets,
                args.results,
                args.mu,
                args.edges,
                not args.free,
                args.demos,
                progress=not args.json,
                thesis_qhull=args.thesis_qhull,
            )
        except (ValueError, FileNotFoundError) as e:
            print(f"error: {e}", file=sys.stderr)
            return 1
        print(json.dumps(s, indent=1) if args.json else format_grasp_report(s))
        return 0
    from mjx_scenes.gl import choose_gl_backend

    choose_gl_backend()  # before mujoco is imported (--render)
    distributed.initialize(args)
    import jax

    from .run import evaluate

    try:
        if args.command == "sweep":
            from .sweep import conditions, format_sweep, parse_run, run_sweep

            base = eval_config(args)
            conds = conditions([parse_run(t) for t in args.run], args.yaw, args.seeds)
            s = run_sweep(
                conds,
                base,
                args.out,
                progress=not args.json,
                hand=args.hand,
                render=args.render,
                cpu_reference=args.cpu_reference,
                trajectories=args.trajectories,
                finished_only=args.finished_only,
            )
            fmt = format_sweep  # process 0's rows: another host may hold none of a finished condition
        elif args.command == "diagnose":
            from .diagnose import diagnose, format_diagnose
            from .sweep import parse_run

            run = parse_run(args.workdir, args.data)
            s = diagnose(
                run.workdir,
                run.data,
                eval_config(args, yaw_deg=args.yaw, seed=args.seed),
                args.envs,
                args.out,
                progress=not args.json,
            )
            fmt = format_diagnose
        elif args.command == "dagger":
            from .dagger import DaggerConfig, dagger
            from .sweep import parse_run

            run = parse_run(args.workdir, args.data)
            s = dagger(
                run.workdir,
                run.data,
                args.out,
                DaggerConfig(
                    iterations=args.iterations, horizon=args.horizon, expert=args.expert, fine_tune=args.fine_tune
                ),
                progress=not args.json,
            )
            fmt = _format_dagger
        elif args.command == "select":
            from .select import format_selection, select_by_rollout
            from .sweep import parse_run

            run = parse_run(args.workdir[0], args.data)
            s = select_by_rollout(
                args.workdir,
                run.data,
                eval_config(args, seed=args.seed, starts=args.starts),
                args.out,
                progress=not args.json,
                servo=args.servo,
            )
            fmt = format_selection
        elif args.command == "sensitivity":
            from .sensitivity import format_sensitivity, outcome_sensitivity
            from .sweep import parse_run

            run = parse_run(args.workdir, args.data)
            s = outcome_sensitivity(
                run.workdir,
                run.data,
                eval_config(args, yaw_deg=args.yaw, seed=args.seed),
                args.shifts,
                progress=not args.json,
                hand=args.hand,
            )
            if args.out:
                Path(args.out).parent.mkdir(parents=True, exist_ok=True)
                Path(args.out).write_text(json.dumps(s, indent=1))
            fmt = format_sensitivity
        else:
            from .sweep import parse_run

            run = parse_run(args.workdir, args.data)
            s = evaluate(
                run.workdir,
                run.data,
                eval_config(args, yaw_deg=args.yaw, seed=args.seed, starts=args.starts),
                args.out,
                progress=not args.json,
                hand=args.hand,
                cpu_reference=args.cpu_reference,
                render=args.render,
                trajectories=args.trajectories,
            )
            s.pop("records")
            fmt = _format_reproduce
    except (ValueError, FileNotFoundError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    if jax.process_index() == 0:
        print(json.dumps(s, indent=1) if args.json else fmt(s))
    return 0


if __name__ == "__main__":
    raise SystemExit(main_guard(main))
