"""The hand fitted with its turn on the wrist and its channel mapping (`record fit-hand --turn --mapping
--lengths`), judged by physics: each set's fit (k-fold held out, kinematic) and the free replays of that set and of
the same task's no-haptics set (recordings the fit never saw) with the fitted hand (`record replay --hand-fit`),
written to benchmarks/results/fit_hand_mapping.json beside replay_thesis.json's free rows (the table's hand).

    python benchmarks/fit_hand_mapping.py [--names bottle_base,...] [--work outputs/replay_thesis] [--jobs 2]
        [--fits DIR] [--out FILE]

`--joint` fits the skeletal sets among --names as one (`record fit-hand A B ...`: one hand to every task's grasps,
each scored against its own object), the fit a hand table entry would be, and replays each of those sets and its
no-haptics set with it (the results' `joint` section; the fit is <fits>/joint.json).

`--kfold-replays` adds the physics of the fit's own k-fold validation: each fold's demos replayed free with the fit
made on the other folds (the fit-hand result's `per_fold`), pooled: for the robot hands, whose only recordings
are the sets they are fitted on, the held-out check of the replays themselves.

The sets are the ones benchmarks/replay_thesis.py imports (its --work folder: <work>/tasks/<task>,
<work>/held_out/<task>, <work>/hands/<name>; run it first on a fresh checkout). A fit already in --fits
(<name>.json, a fit-hand --json result) is reused, so a run can resume.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Callable

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "benchmarks"))

from replay_thesis import SETS  # noqa: E402

SUMMARY_KEYS = (
    "grasped_demos",
    "held_out_agreement_before",
    "held_out_agreement_by_stage",
    "agreement_before",
    "agreement_after",
    "offset",
    "turn_deg",
    "turn_spread_across_folds",
    "gains",
    "gain_spread_across_folds",
    "closure_offsets",
    "closure_offset_spread_across_folds",
    "lengths",
)
REPLAY_KEYS = ("demos", "success", "success_without_grasp", "grasp_agreement", "grasped", "outcomes", "seconds")


def run(cmd: list[str], out: Path | None = None) -> dict:
    p = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True)
    if p.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed:\n{p.stderr[-2000:]}")
    if out is not None:
        out.write_text(p.stdout)
    return json.loads(p.stdout)


def kfold_replays(py: list[str], name: str, data: Path, fit: dict, fits: Path) -> dict:
    """Each fold's held-out demos replayed free with the hand fitted on the other folds, pooled."""
    from record.dataset import Dataset
    from record.fit_geometry import kfold_splits
    from record.fit_hand import FIT_KEYS, wrist_tracks

    index = {n: i for i, n in enumerate(Dataset(str(data)).names())}
    grasped = [index[n] for n in wrist_tracks(str(data), fit["hand"]).names]  # the demos the folds split, in order
    assert len(grasped) == fit["grasped_demos"], (name, len(grasped), fit["grasped_demos"])
    ok = agree = 0
    outcomes: dict[str, int] = {}
    for (k, _, test), f in zip(kfold_splits(len(grasped), fit["folds"], fit["seed"]), fit["per_fold"]):
        ff = fits / f"{name}.fold{k}.json"
        ff.write_text(json.dumps(dict(hand=fit["hand"], **{key: f.get(key) for key in FIT_KEYS})))
        demos = [str(grasped[i]) for i in test]
        print(f"replay {name} fold {k + 1}/{fit['folds']} with the other folds' fit ...", file=sys.stderr, flush=True)
        r = run(py + ["replay", str(data), "--hand-fit", str(ff), "--json"] + [x for d in demos for x in ("--demo", d)])
        for d in r["per_demo"]:
            if d["recorded_grasp_row"] >= 0:
                ok += bool(d["success"])
                agree += bool(d["grasp_agrees"])
                outcomes[d["outcome"]] = outcomes.get(d["outcome"], 0) + 1
    n = len(grasped)
    return dict(demos=n, success=round(ok / n, 4), grasp_agreement=round(agree / n, 4), outcomes=outcomes)


def replayer(py: list[str], fit_of: Callable[[str], Path]) -> Callable[[tuple[str, str, Path]], tuple[str, str, dict]]:
    """A job (set, which, data) -> (set, which, its free replay with the fit `fit_of(set)`)."""

    def replay(job: tuple[str, str, Path]) -> tuple[str, str, dict]:
        name, which, data = job
        print(f"replay {name} ({which}) with {fit_of(name).name} ...", file=sys.stderr, flush=True)
        r = run(py + ["replay", str(data), "--hand-fit", str(fit_of(name)), "--json"])
        return name, which, {k: r[k] for k in REPLAY_KEYS}

    return replay


def joint(a: argparse.Namespace, py: list[str], fits: Path, sets: list[tuple[str, Path]], held: dict) -> int:
    """One fit over the skeletal sets, and every set's own and no-haptics replays with it."""
    f = fits / "joint.json"
    if f.exists():
        fit = json.loads(f.read_text())
    else:
        print(f"fit-hand {' + '.join(n for n, _ in sets)} (one fit) ...", file=sys.stderr, flush=True)
        cmd = ["fit-hand", *(str(d) for _, d in sets), "--turn", "--mapping", "--lengths", "--body-tol", a.body_tol]
        cmd += ["--workers", a.workers]
        fit = run(py + cmd + ["--json"], f)
    jobs = [(n, "own", d) for n, d in sets] + [(n, "held_out", held[n]) for n, _ in sets]
    with ThreadPoolExecutor(max(1, a.jobs)) as pool:
        replays = list(pool.map(replayer(py, lambda _: f), jobs))
    before = json.loads((REPO / "benchmarks" / "results" / "replay_thesis.json").read_text())
    out = Path(a.out)
    res = json.loads(out.read_text()) if out.exists() else {}
    by_set = dict(zip(fit["datasets"], fit["held_out_by_set"].values()))
    res["joint"] = dict(
        command="python benchmarks/fit_hand_mapping.py " + " ".join(sys.argv[1:]),
        fit={k: fit.get(k) for k in SUMMARY_KEYS + ("body_tol", "held_out_agreement_after")},
        sets={n: dict(fit=by_set[str(d)]) for n, d in sets},
    )
    for name, which, r in replays:
        sec = "tasks" if which == "own" else "held_out"
        r["table"] = {k: before[sec][name]["free"].get(k) for k in ("success", "grasp_agreement")}
        res["joint"]["sets"][name][f"replay_{which}"] = r
    out.write_text(json.dumps(res, indent=1) + "\n")
    print(
        f"one fit over {len(sets)} sets: held-out agreement {fit['held_out_agreement_before']:.2f} -> "
        f"{fit['held_out_agreement_after']:.2f}"
    )
    print(f"{'set':14} {'held out: design -> fit':24} {'own: success (table)':22} {'no-haptics: success (table)'}")
    for name, _ in sets:
        row = res["joint"]["sets"][name]
        own, ho, ft = row["replay_own"], row["replay_held_out"], row["fit"]
        print(
            f"{name:14} {ft['held_out_before']:.2f} -> {ft['held_out_after']:.2f}{'':14} "
            f"{own['success']:.3f} ({own['table']['success']}){'':6} {ho['success']:.3f} ({ho['table']['success']})"
        )
    return 0


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--names", default=None, help="comma-separated set names (default: the six tasks and both hands)")
    p.add_argument("--work", default=str(REPO / "outputs" / "replay_thesis"))
    p.add_argument("--fits", default=None, help="where the fits are kept (default <work>/hand_fits)")
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--out", default=str(REPO / "benchmarks" / "results" / "fit_hand_mapping.json"))
    p.add_argument("--kfold-replays", action="store_true", help="replay each fold with the other folds' fit")
    p.add_argument(
        "--body-tol",
        default="0.01",
        help="fit-hand's body test (m, or off: the tips alone, as the 21st session's fits were made)",
    )
    p.add_argument("--joint", action="store_true", help="one fit over the skeletal sets, replayed on each (above)")
    p.add_argument("--workers", default="1", help="fit-hand --workers: processes per fit (its folds side by side)")
    a = p.parse_args()
    work = Path(a.work)
    fits = Path(a.fits) if a.fits else work / "hand_fits"
    fits.mkdir(parents=True, exist_ok=True)
    held = {name: work / "held_out" / name for name, *_ in SETS["held_out"]}
    sets = [(n, work / "tasks" / n) for n, *_ in SETS["tasks"]] + [(n, work / "hands" / n) for n, *_ in SETS["hands"]]
    if a.names:
        want = a.names.split(",")
        sets = [s for s in sets if s[0] in want]
    missing = [str(d) for _, d in sets if not (d / "manifest.json").exists()]
    if missing:
        p.error(f"not imported: {missing} (run benchmarks/replay_thesis.py --work {work} first)")
    py = [sys.executable, "-m", "record"]

    def fit(name: str, data: Path) -> dict:
        f = fits / f"{name}.json"
        if f.exists():
            return json.loads(f.read_text())
        print(f"fit-hand {name} ...", file=sys.stderr, flush=True)
        return run(
            py
            + ["fit-hand", str(data), "--turn", "--mapping", "--lengths", "--body-tol", a.body_tol]
            + ["--workers", a.workers, "--json"],
            f,
        )

    if a.joint:
        return joint(a, py, fits, [(n, d) for n, d in sets if n in held], held)
    with ThreadPoolExecutor(max(1, a.jobs)) as pool:
        fitted = dict(zip([n for n, _ in sets], pool.map(lambda s: fit(*s), sets)))
    jobs = [(n, "own", d) for n, d in sets] + [(n, "held_out", held[n]) for n, _ in sets if n in held]
    replay = replayer(py, lambda name: fits / f"{name}.json")

    with ThreadPoolExecutor(max(1, a.jobs)) as pool:
        replays = list(pool.map(replay, jobs))
    kfold = {}
    if a.kfold_replays:
        for name, data in sets:
            kfold[name] = kfold_replays(py, name, data, fitted[name], fits)
    before = json.loads((REPO / "benchmarks" / "results" / "replay_thesis.json").read_text())
    section = {n: "tasks" for n, *_ in SETS["tasks"]} | {n: "hands" for n, *_ in SETS["hands"]}
    out = Path(a.out)
    res = json.loads(out.read_text()) if out.exists() else {}
    res.update(
        command="python benchmarks/fit_hand_mapping.py " + " ".join(sys.argv[1:]),
        note=f"fit: record fit-hand DATA --turn --mapping --lengths --body-tol {a.body_tol} --json (5-fold, kinematic "
        "grasp agreement ±2 rows, the hand's body inside the object by at most --body-tol before it); "
        "replays: record replay DATA --hand-fit FIT --json (free object, every demo); 'table' = "
        "replay_thesis.json's free row (the hand table as it is)",
    )
    rows = res.setdefault("sets", {})
    for name, _ in sets:
        rows[name] = dict(fit={k: fitted[name].get(k) for k in SUMMARY_KEYS})
    for name, r in kfold.items():
        rows[name]["replay_kfold"] = r
    for name, which, r in replays:
        sec = section[name] if which == "own" else "held_out"
        r["table"] = {k: before[sec][name]["free"].get(k) for k in ("success", "grasp_agreement")}
        rows[name][f"replay_{which}"] = r
    out.write_text(json.dumps(res, indent=1) + "\n")
    print(
        f"{'set':14} {'held-out agreement: design -> stages':48} {'own: success (table)':22} {'held-out set: success (table)'}"
    )
    for name, _ in sets:
        f, row = rows[name]["fit"], rows[name]
        st = " -> ".join(f"{v:.2f}" for v in f["held_out_agreement_by_stage"].values())
        own = row["replay_own"]
        ho = row.get("replay_held_out")
        kf = row.get("replay_kfold")
        hs = f"{ho['success']:.3f} ({ho['table']['success']})" if ho else "-"
        hs += f"; k-fold replays {kf['success']:.3f}" if kf else ""
        print(
            f"{name:14} {f['held_out_agreement_before']:.2f} -> {st:38} {own['success']:.3f} ({own['table']['success']}){'':6} {hs}"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
