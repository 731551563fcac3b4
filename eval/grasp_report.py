"""`python -m eval grasp-quality`: force-closure rate (95 % Wilson interval) and mean epsilon at the
grasp, by task and haptic condition, for replayed datasets and for evaluation results; and the
thesis' own force-closure files (fcN.txt, Qhull input), judged as written."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

from .grasp_contacts import dataset_grasp_quality
from .metrics import wilson


def _results_rows(folder: Path) -> list[dict[str, Any]]:
    """A reproduce output (records.parquet) or a sweep output (one per condition folder)."""
    import pyarrow.parquet as pq

    files = (
        [folder / "records.parquet"]
        if (folder / "records.parquet").exists()
        else sorted(folder.glob("*/records.parquet"))
    )
    if not files:
        raise FileNotFoundError(f"{folder}: no records.parquet here or in its condition folders")
    rows = []
    for f in files:
        s = json.loads((f.parent / "summary.json").read_text())
        recs = [r for r in pq.read_table(f).to_pylist() if r["grasp_step"] >= 0]
        if recs and "force_closure" not in recs[0]:
            raise ValueError(f"{f}: written before grasp quality was recorded; re-run the evaluation")
        k = sum(bool(r["force_closure"]) for r in recs)
        lo, hi = wilson(k, len(recs))
        rows.append(
            dict(
                source=str(f.parent),
                task=s["task"],
                condition=f.parent.name,
                n=len(recs),
                force_closure=k,
                rate=round(k / max(1, len(recs)), 4),
                wilson95=[round(lo, 4), round(hi, 4)],
                mean_epsilon=round(sum(r["epsilon"] for r in recs) / max(1, len(recs)), 5),
                success_given_closure=_rate([r for r in recs if r["force_closure"]]),
                success_given_no_closure=_rate([r for r in recs if not r["force_closure"]]),
            )
        )
    return rows


def thesis_qhull_report(folder: str | Path) -> dict[str, Any]:
    """Every `fcN.txt` of a folder (the thesis' force-closure export, shared/docs/thesis-system.md
    §2.1.9) judged as written, origin row included, as the thesis' criterion ran: force closure,
    epsilon and hull volume per file, the rate with its interval. A file that cannot be read is
    listed under `skipped` with its problem; none readable is a ValueError naming the folder."""
    import re

    from .grasp_quality import hull_closure, read_qhull_input, summarize_closures

    folder = Path(folder)
    if not folder.is_dir():
        raise FileNotFoundError(f"{folder}: not a folder")
    number = re.compile(r"^fc(\d+)\.txt$")
    files = sorted((f for f in folder.iterdir() if number.match(f.name)), key=lambda f: int(number.match(f.name)[1]))
    if not files:
        raise FileNotFoundError(f"{folder}: no fcN.txt files (the thesis' force-closure export) here")
    per_file, skipped, closures = [], [], []
    for f in files:
        try:
            pts = read_qhull_input(str(f))
            if pts.shape[1] != 6:
                raise ValueError(f"{f}: {pts.shape[1]}-D points, the thesis wrote 6-D wrenches")
        except (ValueError, OSError) as e:
            skipped.append(dict(file=str(f), problem=str(e).removeprefix(f"{f}: ")))
            continue
        c = hull_closure(pts)
        closures.append(c)
        per_file.append(
            dict(
                file=f.name,
                points=len(pts),
                fingers=(len(pts) - 1) // 5,
                force_closure=c.force_closure,
                epsilon=round(c.epsilon, 6),
                volume=c.volume,
                rank=c.rank,
                reason=c.reason,
            )
        )
    if not per_file:
        raise ValueError(
            f"{folder}: none of its {len(files)} fcN.txt files could be read"
            f" ({skipped[0]['file']}: {skipped[0]['problem']})"
        )
    return dict(
        folder=str(folder), files=len(files), **summarize_closures(closures), skipped=skipped, per_file=per_file
    )


def _rate(recs: list[dict[str, Any]]) -> float | None:
    return round(sum(r["outcome"] == "success" for r in recs) / len(recs), 4) if recs else None


def grasp_report(
    datasets: list[str],
    results: list[str],
    mu: float = 0.5,
    edges: int = 4,
    pinned: bool = True,
    first: int = 0,
    progress: bool = True,
    thesis_qhull: list[str] = (),
) -> dict[str, Any]:
    if not datasets and not results and not thesis_qhull:
        raise ValueError("give at least one dataset folder, --results folder or --thesis-qhull folder")
    t0 = time.perf_counter()
    out: dict[str, Any] = dict(
        mu=mu, edges=edges, datasets=[], results=[], thesis_qhull=[thesis_qhull_report(f) for f in thesis_qhull]
    )
    for d in datasets:
        from record.dataset import Dataset

        n = len(Dataset(d))
        r = dataset_grasp_quality(d, mu, edges, pinned, list(range(min(first, n))) if first else None, progress)
        r.pop("per_demo")
        out["datasets"].append(r)
    for f in results:
        out["results"].extend(_results_rows(Path(f)))
    out["seconds"] = round(time.perf_counter() - t0, 2)
    return out


def format_grasp_report(s: dict[str, Any]) -> str:
    lines = [
        f"force closure at the grasp (mu = {s['mu']}, {s['edges']} cone edges, torque scale 1/radius); {s['seconds']} s"
        if s["datasets"] or s["results"]
        else f"force closure (Qhull); {s['seconds']} s"
    ]
    if s["datasets"]:
        lines.append(
            f"  {'dataset':34s}{'task':>14s}{'haptic':>8s}{'grasps':>8s}{'closure':>9s}{'95 % CI':>14s}"
            f"{'mean eps':>10s}{'per 10k s':>10s}"
        )
        for r in s["datasets"]:
            lo, hi = r["wilson95"]
            lines.append(
                f"  {Path(r['dataset']).name[:34]:34s}{r['task']:>14s}{str(r['haptic']):>8s}{r['n']:>8d}"
                f"{100 * r['rate']:>8.1f}%{f'{100 * lo:.1f}-{100 * hi:.1f}':>14s}{r['mean_epsilon']:>10.4f}"
                f"{r['judge_seconds_per_10k']:>10.2f}"
            )
    if s["results"]:
        lines.append(
            f"  {'condition':34s}{'task':>14s}{'grasps':>8s}{'closure':>9s}{'95 % CI':>14s}{'mean eps':>10s}"
            f"{'succ|FC':>9s}{'succ|not':>9s}"
        )
        for r in s["results"]:
            lo, hi = r["wilson95"]
            f = lambda v: "-" if v is None else f"{100 * v:.0f}%"  # noqa: E731
            lines.append(
                f"  {r['condition'][:34]:34s}{r['task']:>14s}{r['n']:>8d}{100 * r['rate']:>8.1f}%"
                f"{f'{100 * lo:.1f}-{100 * hi:.1f}':>14s}{r['mean_epsilon']:>10.4f}"
                f"{f(r['success_given_closure']):>9s}{f(r['success_given_no_closure']):>9s}"
            )
    if s.get("thesis_qhull"):
        lines.append("  the thesis' force-closure files, judged as written (its own cones: mu ~ 0.01, §2.1.9)")
        lines.append(f"  {'folder':34s}{'files':>8s}{'judged':>8s}{'closure':>9s}{'95 % CI':>14s}{'mean eps':>10s}")
        for r in s["thesis_qhull"]:
            lo, hi = r["wilson95"]
            lines.append(
                f"  {Path(r['folder']).name[:34]:34s}{r['files']:>8d}{r['n']:>8d}{100 * r['rate']:>8.1f}%"
                f"{f'{100 * lo:.1f}-{100 * hi:.1f}':>14s}{r['mean_epsilon']:>10.4f}"
            )
            lines += [f"    skipped {k['file']}: {k['problem']}" for k in r["skipped"]]
    return "\n".join(lines)
