"""`python -m eval grasp-quality`: force-closure rate (95 % Wilson interval) and mean epsilon at the
grasp, by task and haptic condition, for replayed datasets and for evaluation results."""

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

    files = [folder / "records.parquet"] if (folder / "records.parquet").exists() else sorted(folder.glob("*/records.parquet"))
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
        rows.append(dict(source=str(f.parent), task=s["task"], condition=f.parent.name, n=len(recs), force_closure=k,
                         rate=round(k / max(1, len(recs)), 4), wilson95=[round(lo, 4), round(hi, 4)],
                         mean_epsilon=round(sum(r["epsilon"] for r in recs) / max(1, len(recs)), 5),
                         success_given_closure=_rate([r for r in recs if r["force_closure"]]),
                         success_given_no_closure=_rate([r for r in recs if not r["force_closure"]])))
    return rows


def _rate(recs: list[dict[str, Any]]) -> float | None:
    return round(sum(r["outcome"] == "success" for r in recs) / len(recs), 4) if recs else None


def grasp_report(datasets: list[str], results: list[str], mu: float = 0.5, edges: int = 4, pinned: bool = True,
                 first: int = 0, progress: bool = True) -> dict[str, Any]:
    if not datasets and not results:
        raise ValueError("give at least one dataset folder or --results folder")
    t0 = time.perf_counter()
    out: dict[str, Any] = dict(mu=mu, edges=edges, datasets=[], results=[])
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
    lines = [f"force closure at the grasp (mu = {s['mu']}, {s['edges']} cone edges, torque scale 1/radius); {s['seconds']} s"]
    if s["datasets"]:
        lines.append(f"  {'dataset':34s}{'task':>14s}{'haptic':>8s}{'grasps':>8s}{'closure':>9s}{'95 % CI':>14s}"
                     f"{'mean eps':>10s}{'per 10k s':>10s}")
        for r in s["datasets"]:
            lo, hi = r["wilson95"]
            lines.append(f"  {Path(r['dataset']).name[:34]:34s}{r['task']:>14s}{str(r['haptic']):>8s}{r['n']:>8d}"
                         f"{100 * r['rate']:>8.1f}%{f'{100 * lo:.1f}-{100 * hi:.1f}':>14s}{r['mean_epsilon']:>10.4f}"
                         f"{r['judge_seconds_per_10k']:>10.2f}")
    if s["results"]:
        lines.append(f"  {'condition':34s}{'task':>14s}{'grasps':>8s}{'closure':>9s}{'95 % CI':>14s}{'mean eps':>10s}"
                     f"{'succ|FC':>9s}{'succ|not':>9s}")
        for r in s["results"]:
            lo, hi = r["wilson95"]
            f = lambda v: "-" if v is None else f"{100 * v:.0f}%"  # noqa: E731
            lines.append(f"  {r['condition'][:34]:34s}{r['task']:>14s}{r['n']:>8d}{100 * r['rate']:>8.1f}%"
                         f"{f'{100 * lo:.1f}-{100 * hi:.1f}':>14s}{r['mean_epsilon']:>10.4f}"
                         f"{f(r['success_given_closure']):>9s}{f(r['success_given_no_closure']):>9s}")
    return "\n".join(lines)
