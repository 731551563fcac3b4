"""`python -m record ...`: recording-side commands.

demo           the main job: every scene, scripted grasp-and-lift, pictures
import-thesis  a folder of the thesis' reachN/manipN files -> our dataset format
info           per-demo lengths and flags of a dataset (alias: list)
check          read every demo file of a dataset, list the missing or damaged ones (exit 1 if any)
export         a dataset -> the thesis text format, robomimic HDF5 or LeRobot v3
replay         drive our VE open loop through a dataset's demos (CPU MuJoCo)
fit-report     where fingertips touched at the grasp and where objects were released (fitting evidence)
fit-geometry   search the shift/yaw/scale of a task's object that best explains a dataset's grasps
fit-hand       fit the hand on the wrist (offset, turn), its channel mapping and lengths to a dataset's grasps, k-fold held out
synth          the scripted virtual demonstrator through the glove emulator + recorder
session        record with a glove: a person (/dev/ttyUSB0) or headless (emulate:SCRIPT, direct:SCRIPT)
"""

from __future__ import annotations

import argparse
import json
import sys

from .cli_errors import main_guard, nonnegative_float, nonnegative_int, positive_float, positive_int, warn


def _folds(text: str) -> int:
    k = nonnegative_int(text)
    if k == 1:
        raise argparse.ArgumentTypeError("1 fold leaves no demo to fit on: give 0 (none) or 2 or more")
    return k


def _body_tol(text: str) -> float | None:
    return None if text == "off" else nonnegative_float(text)


def _print(summary: dict, as_json: bool, text: str) -> None:
    print(json.dumps(summary, indent=2, default=str) if as_json else text)


def main(argv: list[str] | None = None) -> int:
    from mjx_scenes.builder import CARRY_MODES, SceneConfig

    from .replay import GRASP_AT, REFERENCES, WRIST_MOTIONS

    from .fit_geometry import BODY_TOL
    from mjx_scenes.hands import HAND_NAMES
    from mjx_scenes.tasks import TASK_NAMES

    parser = argparse.ArgumentParser(
        prog="python -m record", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    sub = parser.add_subparsers(dest="command", required=True)
    demo = sub.add_parser("demo", help="build all scenes, scripted grasp-and-lift of every task, pictures")
    demo.add_argument("--tasks", default="all", help="comma-separated task names or 'all'")
    demo.add_argument("--hands", default="all", help="comma-separated hand names or 'all'")
    demo.add_argument("--out", default="outputs/demo", help="output folder (PNGs, summary.json)")
    demo.add_argument("--no-render", action="store_true", help="skip the PNG pictures")
    demo.add_argument("--json", action="store_true", help="print the summary as JSON on stdout")

    imp = sub.add_parser("import-thesis", help="import a folder of thesis recordings")
    imp.add_argument("folder", help="a folder of reachN.txt / manipN.txt pairs")
    imp.add_argument("--task", required=True, choices=TASK_NAMES, help="the task the demos perform")
    imp.add_argument(
        "--hand",
        default="skeletal",
        choices=HAND_NAMES,
        help="the hand model they were recorded with (default skeletal, the human hand)",
    )
    imp.add_argument(
        "--haptic",
        choices=("on", "off"),
        default=None,
        help="whether the glove's vibration feedback was on (recorded in the manifest; default unknown)",
    )
    imp.add_argument("-o", "--out", required=True, help="the dataset folder to write")
    imp.add_argument("--resume", action="store_true", help="add to an existing dataset, skipping demos it has")
    imp.add_argument("--json", action="store_true")

    for name in ("info", "list"):
        inf = sub.add_parser(name, help="per-demo lengths and flags of a dataset")
        inf.add_argument("dataset")
        inf.add_argument("--json", action="store_true")
    chk = sub.add_parser("check", help="read every demo file of a dataset; list the missing or damaged ones")
    chk.add_argument("dataset")
    chk.add_argument("--json", action="store_true")

    exp = sub.add_parser("export", help="export a dataset")
    exp.add_argument("dataset")
    exp.add_argument("--format", choices=("thesis", "hdf5", "lerobot"), default="thesis")
    exp.add_argument("--seed", type=int, default=0, help="train/valid split seed (hdf5, lerobot)")
    exp.add_argument(
        "--raw-actions",
        action="store_true",
        help="hdf5: keep actions in raw units, not normalised to [-1, 1] (robomimic's tools refuse them)",
    )
    exp.add_argument("-o", "--out", required=True)
    exp.add_argument("--json", action="store_true")
    rep = sub.add_parser("replay", help="open-loop replay of demos in CPU MuJoCo through the grasp rules")
    rep.add_argument("dataset")
    rep.add_argument("--demo", type=nonnegative_int, action="append", help="demo index (repeatable); default all")
    rep.add_argument("--video", default=None, help="render the replayed demos into this MP4 file")
    rep.add_argument("--viewer", action="store_true", help="watch the replay in mujoco's viewer, in real time")
    rep.add_argument(
        "--pin-until-grasp",
        action="store_true",
        help="the object cannot be pushed before the grasp (isolates our hand model's differences)",
    )
    rep.add_argument(
        "--carry",
        choices=CARRY_MODES,
        default=SceneConfig.carry,
        help="how a held object follows the hand: kinematic (as Unity: rides on the hand, released "
        "at rest; default) or weld (the soft weld constraint)",
    )
    rep.add_argument(
        "--reference",
        choices=REFERENCES,
        default="spawn",
        help="what the reach rows are relative to: spawn (the object's spawn pose, the rows as "
        "imported; default) or object (where the object is now, as the thesis' own replay "
        "read them, so a hand that nudges it follows it)",
    )
    rep.add_argument(
        "--grasp-at",
        choices=GRASP_AT,
        default="rule",
        help="when the grasp fires: rule (our fingertips' touches; default) or recorded (at the recorded "
        "grasp row, the object pinned until then: the VE after the grasp alone)",
    )
    rep.add_argument(
        "--touch-distance",
        type=nonnegative_float,
        default=SceneConfig.touch_distance,
        help="m beyond its sphere a fingertip counts as touching, sensed by distance without pushing "
        f"(SceneConfig.touch_distance, the VE's: {SceneConfig.touch_distance}; 0: overlapping only)",
    )
    rep.add_argument(
        "--release-clear",
        type=nonnegative_float,
        default=SceneConfig.release_clear_s,
        help="s after the release during which the hand touches nothing, so the released object drops clear of "
        f"it (default {SceneConfig.release_clear_s}; 0: the hand's contacts stay on)",
    )
    rep.add_argument(
        "--wrist-motion",
        choices=WRIST_MOTIONS,
        default="snap",
        help="how the hand moves between rows: snap (sent to each row's pose at the row's start, as the thesis' "
        "replay set it; default) or glide (through each 0.2 s row at the row's pace, as the recorded hand moved)",
    )
    rep.add_argument(
        "--hand-fit",
        default=None,
        metavar="FIT.json",
        help="replay with the hand as a `record fit-hand --json` result fitted it (offset, turn, mapping, lengths)",
    )
    rep.add_argument(
        "--object-fit",
        default=None,
        metavar="FIT.json",
        help="replay with the task's object as a `record fit-geometry --json` result fitted it (shift, yaw, scale "
        "from the design; the table's target and rest height)",
    )
    rep.add_argument(
        "--object-mass",
        type=positive_float,
        default=None,
        metavar="KG",
        help="replay with the task's object at this mass (default the task table's; the thesis scene's are lost)",
    )
    rep.add_argument("--json", action="store_true")
    fit = sub.add_parser("fit-report", help="grasp and release statistics of a dataset, for fitting the VE")
    fit.add_argument("dataset")
    fit.add_argument("--json", action="store_true")
    fg = sub.add_parser("fit-geometry", help="fit a task's object geometry to a dataset (kinematic grasp agreement)")
    fg.add_argument("dataset")
    fg.add_argument("--no-search", action="store_true", help="only score the task table's current geometry")
    fg.add_argument(
        "--body-tol",
        type=_body_tol,
        default=BODY_TOL,
        metavar="M|off",
        help=f"how deep (m) the hand's body may be inside the object before the grasp (default {BODY_TOL}); "
        "off: score the fingertips alone",
    )
    fg.add_argument(
        "--folds",
        type=_folds,
        default=0,
        help="k-fold held-out validation of the search (k more searches, ~1-2 min each); default 0: none",
    )
    fg.add_argument("--seed", type=nonnegative_int, default=0, help="the folds' shuffle")
    fg.add_argument("--json", action="store_true")
    fh = sub.add_parser(
        "fit-hand",
        help="fit where the hand model's fingers sit on the wrist to a dataset's grasps "
        "(a rigid offset, and optionally a turn, the channel mapping and the phalanx lengths; kinematic grasp "
        "agreement), with k-fold held-out validation",
    )
    fh.add_argument(
        "dataset", nargs="+", help="a dataset, or several of one hand: one fit to all their grasps (each its own task)"
    )
    fh.add_argument("--folds", type=positive_int, default=5, help="folds of the held-out validation (default 5)")
    fh.add_argument("--seed", type=int, default=0, help="the folds' shuffle")
    fh.add_argument("--hand", default=None, choices=HAND_NAMES, help="the hand model to fit (default: the dataset's)")
    fh.add_argument(
        "--lengths",
        action="store_true",
        help="also fit each finger's phalanx lengths (a scale per finger within 0.85-1.15, after the others)",
    )
    fh.add_argument(
        "--turn",
        action="store_true",
        help="also fit the hand's turn on the wrist (roll, pitch, yaw within 15 deg, after the offset)",
    )
    fh.add_argument(
        "--mapping",
        action="store_true",
        help="also fit each finger's channel gain (0.8-1.2) and closure offset (-0.1-0.1), after the turn",
    )
    fh.add_argument(
        "--body-tol",
        type=_body_tol,
        default=BODY_TOL,
        metavar="M|off",
        help=f"a grasp counts only where the hand's body is inside the object by at most M (m) before it (default "
        f"{BODY_TOL}); off: score the fingertips alone",
    )
    fh.add_argument(
        "--workers",
        type=positive_int,
        default=1,
        help="processes for the k fold fits and the final one (default 1; the result does not depend on it)",
    )
    fh.add_argument("--json", action="store_true")
    fa = sub.add_parser(
        "fit-all", help="re-run the fit evidence on the six shared thesis sets (import, report, geometry)"
    )
    fa.add_argument("folder", nargs="?", default="../shared/thesis-demos")
    fa.add_argument("-o", "--out", default="outputs/fit")
    fa.add_argument("--search", action="store_true", help="re-search shift/yaw/scale (minutes per task)")
    fa.add_argument("--json", action="store_true")
    syn = sub.add_parser("synth", help="synthetic demonstrations through the glove emulator and the recorder")
    syn.add_argument("--task", required=True, choices=TASK_NAMES)
    syn.add_argument("-n", type=positive_int, default=200, help="demos to record")
    syn.add_argument("--haptic", choices=("on", "off"), default="on")
    syn.add_argument("--seed", type=int, default=0)
    syn.add_argument("--hand", default="skeletal", choices=HAND_NAMES)
    syn.add_argument(
        "--link",
        default="emulate",
        choices=("emulate", "direct"),
        help="emulate (serial pty, default) or direct (no serial link)",
    )
    syn.add_argument("--workers", type=positive_int, default=1, help="processes (each with its own emulator)")
    syn.add_argument("--save-scripts", default=None, help="folder for each demo's glove script (.npz)")
    syn.add_argument("-o", "--out", required=True)
    syn.add_argument("--json", action="store_true")
    ses = sub.add_parser("session", help="record demonstrations with a glove")
    ses.add_argument("--task", required=True, choices=TASK_NAMES)
    ses.add_argument("--glove", required=True, help="serial device, emulate:SCRIPT or direct:SCRIPT")
    ses.add_argument("--no-haptics", action="store_true")
    ses.add_argument("--hand", default="skeletal", choices=HAND_NAMES)
    ses.add_argument("--calibration", default=None, help="a calibration JSON (default: the thesis' constants)")
    ses.add_argument("-n", "--demos", type=positive_int, default=1)
    ses.add_argument("--viewer", action="store_true", help="open mujoco's viewer (keys W/S, A/D, Q/E move the wrist)")
    ses.add_argument("-o", "--out", required=True)
    ses.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)

    # errors: usage exits 2 (argparse); data errors (DatasetError, CalibrationError, GloveLost, a
    # missing file, ...) reach main_guard, which prints `error: <file>: <problem>` and exits 1
    if args.command == "demo":
        return _demo(parser, args)
    if args.command == "import-thesis":
        return _import(args)
    if args.command in ("info", "list"):
        return _info(args)
    if args.command == "check":
        return _check(args)
    if args.command == "replay":
        return _replay(args)
    if args.command == "fit-report":
        from .fit_report import fit_report, format_fit_report

        s = fit_report(args.dataset)
        _print(s, args.json, format_fit_report(s))
        return 0
    if args.command == "fit-geometry":
        from .fit_geometry import fit_geometry, format_fit_geometry

        if args.folds and args.no_search:
            warn("--folds validates the search: with --no-search there is none, so no folds are run")
        s = fit_geometry(
            args.dataset, search=not args.no_search, body_tol=args.body_tol, folds=args.folds, seed=args.seed
        )
        _print(s, args.json, format_fit_geometry(s))
        return 0
    if args.command == "fit-hand":
        from .fit_hand import fit_hand, format_fit_hand

        s = fit_hand(
            args.dataset[0] if len(args.dataset) == 1 else args.dataset,
            folds=args.folds,
            seed=args.seed,
            hand=args.hand,
            lengths=args.lengths,
            turn=args.turn,
            mapping=args.mapping,
            progress=True,
            body_tol=args.body_tol,
            workers=args.workers,
        )
        _print(s, args.json, format_fit_hand(s))
        return 0
    if args.command == "fit-all":
        return _fit_all(args)
    if args.command in ("synth", "session"):
        return _record(args)
    if args.command == "export":
        from .export import export_hdf5, export_lerobot, export_thesis

        if args.format == "thesis":
            s = export_thesis(args.dataset, args.out)
        elif args.format == "hdf5":
            s = export_hdf5(args.dataset, args.out, seed=args.seed, normalize_actions=not args.raw_actions)
        else:
            s = export_lerobot(args.dataset, args.out, seed=args.seed)
        _print(s, args.json, f"exported {s['demos']} demos of {s['dataset']} to {s['out']} ({s['format']} format)")
        return 0
    return 2


THESIS_SETS = {
    "hammer_shelf": "hammerShelf",
    "bottle_base": "bottlePlace",
    "can_box": "canDrop",
    "knife_base": "knifePlace",
    "mug_base": "mugPlace",
    "cube_slot": "cubeFit",
}


def _fit_all(args: argparse.Namespace) -> int:
    """The fit evidence of the task table, from the raw thesis folders (the issue's fit script)."""
    import shutil
    from pathlib import Path

    from .fit_geometry import fit_geometry, format_fit_geometry
    from .fit_report import fit_report, format_fit_report
    from .import_thesis import import_thesis

    out, rows, text = Path(args.out), {}, []
    for task, folder in THESIS_SETS.items():
        ds = out / task
        if ds.exists():
            shutil.rmtree(ds)
        import_thesis(Path(args.folder) / folder, ds, task, haptic=True, progress=False)
        rep, geo = fit_report(str(ds)), fit_geometry(str(ds), search=args.search)
        rows[task] = dict(report=rep, geometry=geo)
        text += [format_fit_report(rep), format_fit_geometry(geo), ""]
    _print(rows, args.json, "\n".join(text))
    return 0


def _record(args: argparse.Namespace) -> int:
    from dataclasses import asdict

    from .session import close_cached_links, run_session, run_synth

    if args.command == "synth":
        try:
            s = run_synth(
                args.task,
                args.n,
                args.out,
                haptic=args.haptic == "on",
                seed=args.seed,
                hand=args.hand,
                link=args.link,
                workers=args.workers,
                scripts_dir=args.save_scripts,
                progress=not args.json,
            )
        finally:
            close_cached_links()
    else:
        from .calibration import THESIS_CALIBRATION, Calibration

        cal = Calibration.load(args.calibration) if args.calibration else THESIS_CALIBRATION
        s = run_session(
            args.task,
            args.glove,
            args.out,
            haptic=not args.no_haptics,
            hand=args.hand,
            demos=args.demos,
            calibration=cal,
            viewer=args.viewer,
        )
    d = asdict(s) | {"success_rate": round(s.success_rate, 4)}
    text = (
        f"{args.command} {s.task} ({s.hand}, haptics {'on' if s.haptic else 'off'}): {s.demos_written} demos"
        f" written to {s.out} in {s.seconds} s; success {100 * s.success_rate:.1f} %, grasped {s.grasped};"
        f" ended by {s.ended_by}; {s.stopped_because}" + (f"; glove {s.glove}" if s.glove else "")
    )
    _print(d, args.json, text)
    return 0 if s.stopped_because in ("done",) else 3


def _demo(parser: argparse.ArgumentParser, args: argparse.Namespace) -> int:
    from mjx_scenes.gl import choose_gl_backend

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
    summary = run_demo(
        DemoConfig(tasks=tasks, hands=hands, out_dir=args.out, render=backend != "none", gl_backend=backend)
    )
    _print(summary, args.json, format_summary(summary))
    return 0


def _import(args: argparse.Namespace) -> int:
    from dataclasses import asdict

    from .import_thesis import import_thesis

    haptic = None if args.haptic is None else args.haptic == "on"
    r = import_thesis(args.folder, args.out, args.task, args.hand, haptic, resume=args.resume, progress=not args.json)
    for f in r.empty_manip:
        warn(f"{f}: empty manip file: its demo is imported as never grasped")
    for d in r.duplicates:
        a, b = d["demos"]
        warn(
            f"{d['files'][1]} is byte-identical to {d['files'][0]}"
            + (" (and so are their manip files)" if len(d["files"]) > 2 else "")
            + f": demo {b} is a copy of demo {a} (both imported; demo {b} is marked duplicate_of)"
        )
    lines = [
        f"imported {r.imported} of {r.pairs_found} demos from {r.folder} into {r.out} in {r.seconds} s"
        + (f" ({r.already_present} already present)" if r.already_present else ""),
        f"never grasped: {len(r.never_grasped)} {r.never_grasped[:10]}",
        f"skipped: {len(r.skipped)}",
    ]
    lines += [f"  {s['file']}:{s['line']}: {s['problem']}" for s in r.skipped]
    lines.append(
        f"empty manip files: {len(r.empty_manip)}; byte-identical duplicates: {len(r.duplicates)}"
        + "".join(f" {d['demos']}" for d in r.duplicates)
    )
    lines.append(f"notes: {r.notes or 'none'}")
    lines += [f"  {n}" for n in r.note_examples]
    lines.append(
        f"unity frames (object, target): {r.unity_frames['object']}, {r.unity_frames['target']};"
        f" Unity target origin at {r.anchor}"
    )
    _print(asdict(r), args.json, "\n".join(lines))
    if r.imported == 0 and r.already_present == 0:
        why = (
            f"none of its {r.pairs_found} demos could be imported ({len(r.skipped)} skipped, see the report)"
            if r.pairs_found
            else "holds no reachN.txt / manipN.txt files"
        )
        print(f"error: {r.folder}: {why}; nothing was written to {r.out}", file=sys.stderr)
        return 1
    return 0


def _check(args: argparse.Namespace) -> int:
    from .dataset import Dataset

    ds = Dataset(args.dataset)
    bad = ds.check()
    s = dict(dataset=str(ds.path), demos=len(ds), damaged=bad, orphan_files=ds.orphans())
    lines = [f"{ds.path}: {len(ds) - len(bad)} of {len(ds)} demos read, {len(bad)} missing or damaged"]
    lines += [f"  {b['file']}: {b['problem']}" for b in bad]
    if s["orphan_files"]:
        lines.append(f"orphan demo files (interrupted writes, not in the manifest): {s['orphan_files']}")
    _print(s, args.json, "\n".join(lines))
    return 1 if bad else 0


def _replay(args: argparse.Namespace) -> int:
    if args.video:
        from mjx_scenes.gl import choose_gl_backend

        if choose_gl_backend() == "none":
            print("error: --video needs an offscreen GL backend (tried egl, osmesa)", file=sys.stderr)
            return 1
    from .replay import replay_dataset

    s = replay_dataset(
        args.dataset,
        args.demo,
        progress=not args.json,
        video=args.video,
        viewer=args.viewer,
        pin_until_grasp=args.pin_until_grasp,
        carry=args.carry,
        reference=args.reference,
        grasp_at=args.grasp_at,
        touch_distance=args.touch_distance,
        release_clear_s=args.release_clear,
        wrist_motion=args.wrist_motion,
        hand_fit=args.hand_fit,
        object_fit=args.object_fit,
        object_mass=args.object_mass,
    )
    touch = f" fingertips touch within {s['touch_distance']} m," if s["touch_distance"] else ""
    lines = [
        f"{s['dataset']} ({s['task']}, {s['hand']}): {s['demos']} demos replayed in {s['seconds']} s"
        f"{' (object pinned until the grasp)' if s['pin_until_grasp'] else ''}, {s['carry']} carry, reach rows on the {s['reference']},"
        f"{' grasp at the recorded row,' if s['grasp_at'] == 'recorded' else ''}"
        f"{touch}"
        f"{' the hand of ' + s['hand_fit'] + ',' if s['hand_fit'] else ''}"
        f"{' the object of ' + s['object_fit'] + ',' if s['object_fit'] else ''}"
        f" the object {s['object_mass']:g} kg,"
        f" the hand off the released object for {s['release_clear_s']} s, wrist {s['wrist_motion']},"
        f" {s['excluded_never_grasped_in_thesis']} never grasped in the thesis (excluded)",
        f"grasp within ±2 rows of the recorded grasp: {100 * s['grasp_agreement']:.1f} %;"
        f" grasped at all {100 * s['grasped']:.1f} %; released {100 * s['released']:.1f} %;"
        f" task success {100 * s['success']:.1f} %",
        f"outcomes: {s['outcomes']}",
        *(
            [
                f"released at (object minus goal, target frame, m) median {s['release']['offset_p50']},"
                f" p10 {s['release']['offset_p10']}, p90 {s['release']['offset_p90']}; tilt median"
                f" {s['release']['tilt_deg_p50']} deg"
            ]
            if s["release"]
            else []
        ),
        f"{'demo':12s}{'rows':>6s}{'rec grasp':>11s}{'grasp':>7s}{'release':>9s}  outcome",
    ]
    lines += [
        f"{r['demo']:12s}{r['rows']:>6d}{r['recorded_grasp_row']:>11d}{r['grasp_row']:>7d}{r['release_row']:>9d}"
        f"  {r['outcome']}"
        for r in s["per_demo"]
    ]
    _print(s, args.json, "\n".join(lines))
    return 0


def _info(args: argparse.Namespace) -> int:
    from .dataset import Dataset

    ds = Dataset(args.dataset)
    m = ds.manifest
    demos = m.demos
    lengths = [d["length"] for d in demos]
    summary = dict(
        dataset=str(ds.path),
        task=m.task,
        hand=m.hand,
        haptic=m.haptic,
        schema_version=m.schema_version,
        sample_period=m.sample_period,
        frame=m.frame,
        demos=len(demos),
        never_grasped=[d["name"] for d in demos if d["never_grasped"]],
        rows_total=int(sum(lengths)),
        orphan_files=ds.orphans(),
        per_demo=demos,
    )
    lines = [
        f"{ds.path}: {m.task} / {m.hand} / haptic {m.haptic}; {len(demos)} demos, {sum(lengths)} rows,"
        f" schema {m.schema_version}, {m.sample_period} s per row",
        f"{'demo':12s}{'rows':>6s}{'grasp row':>11s}  notes",
    ]
    lines += [f"{d['name']:12s}{d['length']:>6d}{d['grasp_row']:>11d}  {','.join(d['notes']) or '-'}" for d in demos]
    if summary["orphan_files"]:
        lines.append(f"orphan demo files (interrupted writes, not in the manifest): {summary['orphan_files']}")
    _print(summary, args.json, "\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main_guard(main))
