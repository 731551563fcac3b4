"""Fit the hand's offset on the wrist by free replays (physics in the loop), 5-fold held out, and check the choice
on the same task's no-haptics set: what the kinematic fit (`record fit-hand`) cannot see. Its grasps agree with
the recorded rows when the object stays put (pinned until the grasp), but the free replays lose the object moved
before the grasp, and a kinematic score cannot tell which placements avoid that.

    python benchmarks/hand_offset_scan.py [--names bottle_base,knife_base,mug_base] [--step 0.01] [--jobs 2]
        [--work outputs/replay_thesis] [--out benchmarks/results/hand_offset_scan.json]

Every replay is kept as it ends (beside --out, in <out>.runs/), so a run cut off resumes where it stopped.

Each candidate, an offset of the whole hand in the wrist's frame on the grid {-step, 0, step}^3 about the table's
hand (`hands.fitted`, as a fit's offset), is one free replay of every demo of the set (`hand_scan.replay_with_hand`,
in a process of its own). Each fold is scored with the candidate that succeeds most on the other folds (ties: the
smaller offset); the candidate chosen on every demo is then replayed on the no-haptics set, which no candidate
was chosen on. Each set's choice is also written as a fit file (<out stem>_<set>.json, for `record replay
--hand-fit`). The sets are benchmarks/replay_thesis.py's imports (<work>/tasks/<name>, <work>/held_out/<name>).
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "benchmarks"))
os.environ.setdefault("JAX_PLATFORMS", "cpu")

from hand_scan import held_out, replay_with_hand  # noqa: E402

from mjx_scenes.hands import HANDS, hand_digest  # noqa: E402


def candidates(step: float) -> list[tuple[float, float, float]]:
    """The grid {-step, 0, step}^3, smallest offsets first (so that a tie goes to the one nearer the table's)."""
    grid = [tuple(round(v * step, 4) for v in c) for c in itertools.product((-1, 0, 1), repeat=3)]
    return sorted(grid, key=lambda c: (sum(abs(v) for v in c), c))


def replay_offset(data: str, offset: tuple[float, float, float]) -> dict:
    """One free replay of `data` with its hand moved by `offset` on the wrist (this process only)."""
    from mjx_scenes.hands import fitted

    return dict(replay_with_hand(data, lambda h: fitted(h, offset=offset)), offset=list(offset))


def child(data: str, offset: tuple[float, float, float], keep: Path) -> dict:
    """The replay in a process of its own, kept in `keep` (a run cut off resumes from what it kept) under the
    table hand's digest too, so that a replay made before the table changed is not reused."""
    from record.dataset import Dataset

    digest = hand_digest(HANDS[Dataset(data).manifest.hand])
    f = keep / f"{Path(data).parent.name}_{Path(data).name}_{'_'.join(f'{v:+.4f}' for v in offset)}_{digest}.json"
    if f.exists():
        return json.loads(f.read_text())
    p = subprocess.run(
        [sys.executable, __file__, "--child", data, json.dumps(list(offset))], capture_output=True, text=True
    )
    if p.returncode != 0:
        raise SystemExit(f"replay of {data} with offset {offset} failed:\n{p.stderr[-2000:]}")
    f.write_text(p.stdout)
    return json.loads(p.stdout)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--names", default="bottle_base,knife_base,mug_base")
    p.add_argument("--step", type=float, default=0.01, help="m: the grid's spacing on each axis of the wrist frame")
    p.add_argument("--folds", type=int, default=5)
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--work", default=str(REPO / "outputs" / "replay_thesis"))
    p.add_argument("--out", default=str(REPO / "benchmarks" / "results" / "hand_offset_scan.json"))
    p.add_argument("--child", nargs=2, default=None, help=argparse.SUPPRESS)
    a = p.parse_args()
    if a.child:
        print(json.dumps(replay_offset(a.child[0], tuple(json.loads(a.child[1])))))
        return 0
    work, names, cands = Path(a.work), a.names.split(","), candidates(a.step)
    missing = [
        str(work / s / n) for n in names for s in ("tasks", "held_out") if not (work / s / n / "manifest.json").exists()
    ]
    if missing:
        p.error(f"not imported: {missing} (run benchmarks/replay_thesis.py --work {work} first)")
    keep = Path(a.out).with_suffix(".runs")  # each replay, kept as it ends
    keep.mkdir(parents=True, exist_ok=True)
    jobs = [(n, c) for n in names for c in cands]
    print(
        f"{len(jobs)} free replays ({len(names)} sets x {len(cands)} offsets), {a.jobs} at a time ...", file=sys.stderr
    )
    with ThreadPoolExecutor(max(1, a.jobs)) as pool:
        runs = list(pool.map(lambda j: child(str(work / "tasks" / j[0]), j[1], keep), jobs))
    by_set = {
        n: [dict(r, rank=i) for i, r in enumerate(runs[k * len(cands) : (k + 1) * len(cands)])]
        for k, n in enumerate(names)
    }
    ho = {n: held_out(rs, a.folds, "rank") for n, rs in by_set.items()}
    with ThreadPoolExecutor(max(1, a.jobs)) as pool:
        nohap = list(pool.map(lambda n: child(str(work / "held_out" / n), cands[ho[n]["final"]], keep), names))
    res = dict(
        command="python benchmarks/hand_offset_scan.py " + " ".join(sys.argv[1:]),
        note="free replays, every demo the thesis grasped in, CPU MuJoCo; offsets (m, wrist frame) about the table's "
        "hand; held_out: each fold replayed with the offset that succeeds most on the other four",
        step=a.step,
        per_demo_format="each run's success_per_demo / grasp_agrees_per_demo: one character per demo of the set's "
        "`demos`, 1 = true",
        sets={},
    )
    table = json.loads((REPO / "benchmarks" / "results" / "replay_thesis.json").read_text())["held_out"]
    print(
        f"{'set':12} {'table':>6} {'best (in sample)':>24} {f'{a.folds}-fold held out':>16} {'no-haptics: table -> chosen':>28}"
    )
    for n, nh in zip(names, nohap):
        rs, h = by_set[n], ho[n]
        best = rs[h["final"]]
        res["sets"][n] = dict(
            table=dict(success=rs[0]["success"], grasp_agreement=rs[0]["grasp_agreement"], outcomes=rs[0]["outcomes"]),
            best=dict(
                offset=best["offset"],
                success=best["success"],
                grasp_agreement=best["grasp_agreement"],
                outcomes=best["outcomes"],
            ),
            held_out=dict(h, chosen=[rs[i]["offset"] for i in h["chosen"]], final=best["offset"]),
            no_haptics_with_final={k: nh[k] for k in ("success", "grasp_agreement", "outcomes", "offset")},
            no_haptics_table={k: table[n]["free"][k] for k in ("success", "grasp_agreement")},
            demos=[d[0] for d in rs[0]["per_demo"]],
            runs=[
                {k: r[k] for k in ("offset", "success", "grasp_agreement", "outcomes", "seconds")}
                | {
                    "success_per_demo": "".join("01"[d[1]] for d in r["per_demo"]),
                    "grasp_agrees_per_demo": "".join("01"[d[2]] for d in r["per_demo"]),
                }
                for r in rs
            ],
        )
        print(
            f"{n:12} {rs[0]['success']:6.3f} {best['success']:6.3f} at {str(best['offset']):>14} {h['success']:16.3f} "
            f"{'':8}{table[n]['free']['success']:.3f} -> {nh['success']:.3f}"
        )
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(res, indent=1) + "\n")
    for n in names:  # each set's choice as a fit file: `record replay DATA --hand-fit <out stem>_<set>.json`
        f = out.with_name(f"{out.stem}_{n}.json")
        hand = by_set[n][0]["hand"]
        f.write_text(
            json.dumps(dict(hand=hand, fitted_from=hand_digest(HANDS[hand]), offset=res["sets"][n]["best"]["offset"]))
            + "\n"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
