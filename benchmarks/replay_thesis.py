"""The VE against the real demonstrations: every shared thesis set imported and replayed open loop in
CPU MuJoCo (free object, and pinned until the grasp), written to benchmarks/results/replay_thesis.json.

    python benchmarks/replay_thesis.py [--sections tasks,held_out,hands] [--modes free,pinned,recorded] [--names cube_slot,...]
        [--shared ../shared/thesis-demos] [--work outputs/replay_thesis] [--out FILE]

Modes: `free` (the object free), `pinned` (immovable until the grasp), `recorded` (the grasp forced at the
recorded row, the object pinned until then: the VE after the grasp alone, `record replay --grasp-at recorded`).
Sections: `tasks` the six with-haptics sets (what the VE was fitted on), `held_out` the six no-haptics
sets (never fitted on: the fit's own check), `hands` iCub and Vizzy hammer. A section not run keeps
its rows from the existing file, so one section can be refreshed alone.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

# task -> (the with-haptics folder the VE was fitted on, the no-haptics folder it never saw)
SKELETAL = {
    "hammer_shelf": ("hammerShelf", "hammerNoHap"),
    "bottle_base": ("bottlePlace", "bottleNoHap"),
    "can_box": ("canDrop", "canNoHap"),
    "knife_base": ("knifePlace", "knifeNoHap"),
    "mug_base": ("mugPlace", "mugNoHap"),
    "cube_slot": ("cubeFit", "cubeNoHap"),
}
SETS = {  # section -> (name, task, folder under shared, hand, haptic)
    "tasks": [(t, t, on, "skeletal", "on") for t, (on, _) in SKELETAL.items()],
    "held_out": [(t, t, off, "skeletal", "off") for t, (_, off) in SKELETAL.items()],
    "hands": [
        ("icub_hammer", "hammer_shelf", "iCub/hammer", "icub", "on"),
        ("vizzy_hammer", "hammer_shelf", "Vizzy/hammer", "vizzy", "on"),
    ],
}
# mode -> (its key in the results file, replay_dataset's arguments): the object free, pinned until the grasp,
# or the grasp forced at the recorded row (the VE after the grasp alone: what bounds the rest)
MODES = {
    "free": ("free", {}),
    "pinned": ("pinned_until_grasp", {"pin_until_grasp": True}),
    "recorded": ("grasp_at_recorded", {"grasp_at": "recorded"}),
}
KEYS = (
    "demos",
    "carry",
    "grasp_at",
    "release_clear_s",
    "wrist_motion",
    "success",
    "success_without_grasp",
    "grasp_agreement",
    "grasped",
    "released",
    "outcomes",
    "release",
    "seconds",
)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--sections", default="tasks,held_out,hands")
    p.add_argument("--modes", default="free,pinned,recorded")
    p.add_argument(
        "--names", default="", help="only these sets of the sections (e.g. cube_slot); the others keep their rows"
    )
    p.add_argument("--shared", default=str(REPO.parent / "shared" / "thesis-demos"))
    p.add_argument("--work", default=str(REPO / "outputs" / "replay_thesis"))
    p.add_argument("--out", default=str(REPO / "benchmarks" / "results" / "replay_thesis.json"))
    from mjx_scenes.builder import CARRY_MODES, SceneConfig

    p.add_argument(
        "--carry",
        default=SceneConfig.carry,
        choices=CARRY_MODES,
        help="how a held object follows the hand (mjx_scenes.builder.SceneConfig.carry)",
    )
    args = p.parse_args()
    sections = [s for s in args.sections.split(",") if s]
    modes = [m for m in args.modes.split(",") if m]
    names = {n for n in args.names.split(",") if n}
    known = {n for rows_ in SETS.values() for n, *_ in rows_}
    bad = [s for s in sections if s not in SETS] + [m for m in modes if m not in MODES] + sorted(names - known)
    if bad:
        print(
            f"error: unknown section(s), mode(s) or name(s) {bad}; sections {list(SETS)}, modes {list(MODES)}, "
            f"names {sorted(known)}",
            file=sys.stderr,
        )
        return 2

    from record.import_thesis import import_thesis
    from record.replay import replay_dataset

    out = Path(args.out)
    res = json.loads(out.read_text()) if out.exists() else {}
    res["command"] = (
        "python benchmarks/replay_thesis.py (each shared set imported with record import-thesis, "
        "then python -m record replay DATA [--pin-until-grasp | --grasp-at recorded] [--carry MODE] --json: every "
        "demo, CPU MuJoCo, at the replay defaults (the hand off the released object for "
        "SceneConfig.release_clear_s, the wrist snapping to each row); each mode records both)"
    )
    today = time.strftime("%Y-%m-%d")
    rows = []
    for section in sections:
        res[section] = res.get(section, {}) if names or len(modes) < len(MODES) else {}
        res.setdefault("section_dates", {})[section] = today
        for name, task, folder, hand, haptic in SETS[section]:
            if names and name not in names:
                continue
            ds = Path(args.work) / section / name
            if ds.exists():  # re-imported every time: the spawn heights follow the task table's fits
                shutil.rmtree(ds)
            import_thesis(Path(args.shared) / folder, ds, task, hand=hand, haptic=haptic, progress=False)
            # the modes not run keep their rows
            entry = {**res[section].get(name, {}), **dict(folder=folder, task=task, hand=hand, haptic=haptic)}
            for mode in modes:
                key, kwargs = MODES[mode]
                s = replay_dataset(str(ds), None, progress=False, carry=args.carry, **kwargs)
                (ds.parent / f"{name}_{mode}.json").write_text(json.dumps(s))  # per demo, beside the dataset
                entry[key] = {**{k: s[k] for k in KEYS if k in s}, "date": today}  # rows of modes not run keep theirs
                rows.append((section, name, mode, s))
                print(
                    f"{section:9s} {name:13s} {mode:6s} success {s['success']:.1%}  grasp ±2 {s['grasp_agreement']:.1%}"
                    f"  {s['outcomes']}  ({s['seconds']} s)",
                    flush=True,
                )
            res[section][name] = entry
            out.write_text(json.dumps(res, indent=1))  # after every set: a long run keeps what it finished
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
