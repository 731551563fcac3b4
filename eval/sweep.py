"""`python -m eval sweep`: a grid of evaluation conditions in one command, resumable.

A condition is (trained run, spawn yaw range, seed). Runs stand for whatever was trained apart: the
six tasks, haptic vs no-haptic datasets, baselines, phase-start strategies, feature conventions; each
run is a training workdir with an optional label. Every condition writes its own folder
(records.parquet, then summary.json last), so after an interruption the finished ones are read back,
not redone. The sweep writes sweep.json (one row per condition) and sweep.png (success vs condition
with 95 % Wilson intervals). Spawns depend only on the task and seed, so two runs of one task meet
the same spawns.
"""

from __future__ import annotations

import json
import re
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import jax

from .run import EvalConfig, evaluate, evaluate_packed, process0_says, resolve_backend


@dataclass(frozen=True)
class RunSpec:
    label: str
    workdir: str
    data: str


@dataclass(frozen=True)
class Condition:
    run: RunSpec
    yaw_deg: float
    seed: int

    @property
    def key(self) -> str:
        return f"{self.run.label}__yaw{self.yaw_deg:g}__seed{self.seed}"


def default_label(workdir: str | Path) -> str:
    """A run's label from its path: its last three folders (never the root: /tmp/run -> tmp_run)."""
    w = Path(workdir).resolve()
    return "_".join((w.parts[1:] if w.anchor else w.parts)[-3:])


def parse_run(text: str, data: str | None = None) -> RunSpec:
    """`[LABEL=]WORKDIR[@DATA]`; the dataset defaults to the one the run was trained on."""
    label, _, rest = text.rpartition("=") if "=" in text else ("", "", text)
    workdir, _, d = rest.partition("@")
    summary = Path(workdir) / "summary.json"
    if not summary.exists():
        raise FileNotFoundError(f"{summary}: --run {text!r} is not a finished training workdir (python -m train)")
    trained = json.loads(summary.read_text())
    if not label:
        label = default_label(workdir)
    if not re.fullmatch(r"[A-Za-z0-9_.+-]+", label):
        raise ValueError(f"--run {text!r}: label {label!r} may hold only letters, digits and _ . + -")
    return RunSpec(label, workdir, d or data or trained["data"])


def conditions(runs: list[RunSpec], yaws: list[float], seeds: list[int]) -> list[Condition]:
    labels = [r.label for r in runs]
    dup = {x for x in labels if labels.count(x) > 1}
    if dup:
        raise ValueError(f"two runs share the label(s) {sorted(dup)}: give each --run LABEL=WORKDIR")
    return [Condition(r, y, s) for r in runs for y in yaws for s in seeds]


def run_sweep(
    conds: list[Condition],
    base: EvalConfig,
    out: str,
    progress: bool = True,
    hand: str | None = None,
    render: int = 0,
    cpu_reference: int = 0,
    trajectories: int = 0,
    finished_only: bool = False,
) -> dict[str, Any]:
    """finished_only: run nothing; report (and plot) the conditions already finished in `out`, and list
    the rest as missing (a sweep cut short, e.g. by a device time limit)."""
    root = Path(out)
    root.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    rows: list[dict[str, Any]] = []
    missing: list[str] = []
    summaries: dict[str, tuple[dict[str, Any], bool]] = {}  # key -> (summary, ran now)
    pending: list[Condition] = []
    for c in conds:
        done = root / c.key / "summary.json"
        if _finished(done):  # finished before an interruption: not redone
            s = json.loads(done.read_text()) if done.exists() else {}  # {}: another host's file system holds it
            if s:
                _check_same(done, s, _config(base, c), c, hand)
            summaries[c.key] = (s, False)
        elif finished_only:
            missing.append(c.key)
        else:
            pending.append(c)
    # render, the CPU reference and trajectories keep per-condition extras; packing is MJX's batching
    packable = not (render or cpu_reference or trajectories) and resolve_backend(base.backend) == "mjx"
    groups = pack(pending, base) if packable else [[c] for c in pending]
    done_n = len(conds) - len(pending) - len(missing)
    for g in groups:
        if progress and jax.process_index() == 0:
            keys = ", ".join(c.key for c in g)
            print(f"[{done_n + 1}{f'-{done_n + len(g)}' if len(g) > 1 else ''}/{len(conds)}] {keys}", flush=True)
        if len(g) == 1:
            c = g[0]
            ss = [
                evaluate(
                    c.run.workdir,
                    c.run.data,
                    _config(base, c),
                    out=str(root / c.key),
                    progress=progress,
                    hand=hand,
                    render=render,
                    cpu_reference=cpu_reference,
                    trajectories=trajectories,
                )
            ]
        else:
            ss = evaluate_packed(
                g[0].run.workdir,
                g[0].run.data,
                [_config(base, c) for c in g],
                [str(root / c.key) for c in g],
                progress=progress,
                hand=hand,
            )
        for c, s in zip(g, ss):
            s.pop("records")
            summaries[c.key] = (s, True)
        done_n += len(g)
    for c in conds:
        if c.key not in summaries:
            continue
        s, ran = summaries[c.key]
        rows.append(
            dict(
                key=c.key,
                label=c.run.label,
                workdir=c.run.workdir,
                data=c.run.data,
                yaw_deg=c.yaw_deg,
                seed=c.seed,
                ran_now=ran,
                **{
                    k: s.get(k)
                    for k in (
                        "task",
                        "convention",
                        "phase_start",
                        "model",
                        "n",
                        "successes",
                        "success_rate",
                        "wilson95",
                        "outcomes",
                        "seconds",
                        "compile_s",
                        "reproductions_per_s",
                        "backend",
                        "devices",
                        "packed_with",
                    )
                },
                cpu_agreement=(s.get("cpu_reference") or {}).get("agreement"),
            )
        )
    res = dict(
        out=str(root),
        config=asdict(base),
        conditions=len(rows),
        ran_now=sum(r["ran_now"] for r in rows),
        seconds=round(time.perf_counter() - t0, 2),
        rows=rows,
        missing=missing,
    )
    if jax.process_index() == 0 and rows:
        res["plot"] = str(plot_sweep(rows, root / "sweep.png"))
        tmp = root / ".sweep.json.tmp"
        tmp.write_text(json.dumps(res, indent=1))
        tmp.replace(root / "sweep.json")
    return res


def _config(base: EvalConfig, c: Condition) -> EvalConfig:
    return replace(base, yaw_deg=c.yaw_deg, seed=c.seed)


def pack(pending: list[Condition], base: EvalConfig) -> list[list[Condition]]:
    """Conditions of one run (differing in yaw or seed: the same compiled program and nets) grouped so
    that a group's envs fill about one chunk: batch // n conditions each (1: nothing packed). A group
    is the unit of resumption: its conditions finish together."""
    per = max(1, base.batch // max(1, base.n))
    groups: list[list[Condition]] = []
    by_run: dict[RunSpec, list[Condition]] = {}
    for c in pending:
        by_run.setdefault(c.run, []).append(c)
    for cs in by_run.values():
        groups += [cs[i : i + per] for i in range(0, len(cs), per)]
    return groups


def _finished(done: Path) -> bool:
    """Whether a condition is finished, as process 0 sees it: every process must run the same
    conditions or their collectives never meet."""
    return process0_says(f"finished/{done.parent.name}", done.exists())  # the condition key: the same on every host


# what changes the results (not batch); a key an older summary lacks had its default then
RESULT_KEYS = (
    "n",
    "horizon",
    "yaw_deg",
    "pos_range",
    "seed",
    "spawn",
    "wrist_max_speed",
    "wrist_max_turn_deg",
    "timestep",
    "solver_iterations",
    "ls_iterations",
    "policy",
    "event_threshold",
    "temporal_ensemble",
    "latch_close",
    "latch_release",
    "keypose_far",
    "keypose_near",
    "keypose_arrive",
    "keypose_imported",
    "carry",
    "release_clear_s",
)
# a key older summaries lack that then had another value than today's default: the servo came later, before
# the kinematic carry (2026-12-17) a held object rode on the soft weld, and before 2026-12-21 the hand kept
# pushing the released object
LEGACY = {"keypose_far": 0.0, "carry": "weld", "release_clear_s": 0.0}


def _check_same(path: Path, s: dict[str, Any], cfg: EvalConfig, c: Condition, hand: str | None) -> None:
    """A condition read back must be the one asked for: a sweep resumed with other settings into the
    same folder would silently mix results."""
    want = {k: getattr(cfg, k) for k in RESULT_KEYS}
    default = EvalConfig()
    got = {k: s["config"].get(k, LEGACY.get(k, getattr(default, k))) for k in RESULT_KEYS}
    if want["horizon"] <= 0:  # "from the data": compare with what it resolved to
        want["horizon"] = got["horizon"]
    if want["policy"] is None:  # the run's default loop
        want["policy"] = got["policy"] = s.get("policy", got["policy"])
    for d in (want, got):  # settings that change nothing: a servo turned off, or the thesis' loop (no servo)
        if d["keypose_far"] == 0:
            d["keypose_near"] = d["keypose_arrive"] = 0.0
        if s.get("policy") == "thesis" or d["policy"] == "thesis":
            for k in ("keypose_far", "keypose_near", "keypose_arrive", "keypose_imported"):
                d[k] = None
    if got != want or Path(s["workdir"]).resolve() != Path(c.run.workdir).resolve() or (hand and s["hand"] != hand):
        diff = {k: (got[k], want[k]) for k in RESULT_KEYS if got[k] != want[k]}
        raise ValueError(
            f"{path}: finished with other settings than this sweep asks for ({diff or 'run or hand'});"
            " give another --out"
        )


def plot_sweep(rows: list[dict[str, Any]], path: Path) -> Path:
    """Success vs yaw range per run (lines) when the sweep has several yaws, else one bar per run;
    95 % Wilson intervals as error bars."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    yaws = sorted({r["yaw_deg"] for r in rows})
    labels = list(dict.fromkeys(r["label"] for r in rows))
    fig, ax = plt.subplots(figsize=(max(5.0, 0.8 * len(labels) + 3) if len(yaws) == 1 else 6.5, 4.0))
    for j, lab in enumerate(labels):
        rs = sorted((r for r in rows if r["label"] == lab), key=lambda r: r["yaw_deg"])
        pooled = {}
        for r in rs:  # seeds of one condition pooled
            a = pooled.setdefault(r["yaw_deg"], [0, 0])
            a[0] += r["successes"]
            a[1] += r["n"]
        from .metrics import wilson

        xs = list(pooled)
        p = [100 * k / max(1, n) for k, n in pooled.values()]
        ci = [wilson(k, n) for k, n in pooled.values()]
        # clipped at 0: at 128/128 the float upper bound is 1 - 1e-16, a negative error bar matplotlib refuses
        err = [
            [max(0.0, pi - 100 * lo) for pi, (lo, _) in zip(p, ci)],
            [max(0.0, 100 * hi - pi) for pi, (_, hi) in zip(p, ci)],
        ]
        if len(yaws) > 1:
            ax.errorbar(xs, p, yerr=err, marker="o", capsize=3, label=lab)
        else:
            ax.bar(j, p[0], yerr=[[err[0][0]], [err[1][0]]], capsize=4)
    if len(yaws) > 1:
        ax.set_xlabel("spawn yaw range ± (deg)")
        ax.legend(fontsize=7)
    else:
        ax.set_xticks(range(len(labels)), labels, rotation=30, ha="right", fontsize=7)
    ax.set_ylabel("success (%) with 95 % Wilson interval")
    ax.set_ylim(0, 100)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    tmp = path.with_name(path.stem + ".tmp.png")
    fig.savefig(tmp, dpi=120)
    plt.close(fig)
    tmp.replace(path)
    return path


def format_sweep(s: dict[str, Any]) -> str:
    lines = [
        f"sweep: {s['conditions']} conditions ({s['ran_now']} run now, the rest read back) in {s['seconds']} s;"
        f" {s['out']}/sweep.json, plot {s.get('plot')}",
        f"{'condition':44s}{'task':>14s}{'conv':>8s}{'n':>7s}{'success':>9s}{'95 % CI':>15s}  outcomes",
    ]
    for r in s["rows"]:
        lo, hi = r["wilson95"]
        lines.append(
            f"{r['key'][:44]:44s}{r['task']:>14s}{r['convention']:>8s}{r['n']:>7d}{100 * r['success_rate']:>8.1f}%"
            f"{f'{100 * lo:.1f}-{100 * hi:.1f}':>15s}  {r['outcomes']}"
        )
    if s.get("missing"):
        lines.append(f"not finished (not run: --finished-only): {', '.join(s['missing'])}")
    return "\n".join(lines)
