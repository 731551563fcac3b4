"""The main job, end to end on built-in defaults: scenes -> record -> train -> eval.

1. every scene built and the scripted grasp-and-place of each task (record.demo, pictures);
2. synthetic demonstrations of one task through the glove emulator and the recorder (record synth);
3. both nets trained on them, a small LSTM on CPU with the closed-loop design (train, preset "small");
4. closed-loop reproductions of the trained pair in MJX from held-out starts, driven by the grounded
   loop (eval.policies), over a horizon fitted to the demos' length (eval reproduce).

`python -m eval pipeline [--task cube_slot] [--demos 40] [--reproductions 16] [--out outputs/pipeline]`
writes each stage's output under --out and one summary.json. Sizes are small so it runs on a laptop;
the flags scale it up.
"""

from __future__ import annotations

import json
import os
import shutil
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any


@dataclass(frozen=True)
class PipelineConfig:
    task: str = "cube_slot"
    demos: int = 40
    epochs: int = 80
    hidden: int = 64
    reproductions: int = 16
    horizon: int = 0  # control steps; 0 = from the data (eval.run.auto_horizon)
    seed: int = 0
    # Nets trained per job, initialised apart (seeds seed..seed+k-1) on one split; the one that succeeds
    # most from the select_starts is evaluated on the test starts (eval.select). 1: no selection.
    candidates: int = 1
    select_reproductions: int = 8  # reproductions a candidate
    select_starts: str = "train"  # whose starts judge the candidates: "train" or "valid" demos (never test)
    backend: str = "auto"  # eval.run.EvalConfig.backend: CPU MuJoCo where there is no GPU
    out: str = "outputs/pipeline"
    pictures: bool = True


def run_pipeline(cfg: PipelineConfig, progress: bool = True) -> dict[str, Any]:
    from mjx_scenes.gl import choose_gl_backend
    from mjx_scenes.tasks import get_task

    get_task(cfg.task)  # up front, not after the scenes stage (a ValueError that lists the tasks)
    for name in ("demos", "epochs", "hidden", "reproductions", "candidates", "select_reproductions"):
        if getattr(cfg, name) < 1:
            raise ValueError(f"pipeline: {name} must be at least 1, got {getattr(cfg, name)}")
    if cfg.horizon < 0:
        raise ValueError(f"pipeline: horizon must be 0 (from the demos) or more, got {cfg.horizon}")

    gl = choose_gl_backend()  # before anything imports mujoco
    from record.demo import DemoConfig, run_demo
    from record.session import close_cached_links, run_synth
    from train.experiment import PRESETS, override, run_experiment

    from .run import EvalConfig, evaluate

    t0 = time.perf_counter()
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    stages: dict[str, Any] = {}

    t = time.perf_counter()
    demo = run_demo(
        DemoConfig(
            hands=("skeletal",), out_dir=str(out / "scenes"), render=cfg.pictures and gl != "none", gl_backend=gl
        )
    )
    stages["scenes"] = dict(
        seconds=round(time.perf_counter() - t, 2),
        placed=sum(r["success"] for r in demo["results"]),
        tasks=len(demo["results"]),
        gl_backend=gl,
        pictures=len(demo["pictures"]),
    )

    t = time.perf_counter()
    data = out / "data" / cfg.task
    if data.exists():
        shutil.rmtree(data)  # a fresh dataset each run: the job is reproducible from the seed
    syn = run_synth(
        cfg.task,
        cfg.demos,
        str(data),
        haptic=True,
        seed=cfg.seed,
        workers=min(2, os.cpu_count() or 1),
        progress=progress,
    )
    close_cached_links()
    stages["record"] = dict(
        seconds=round(time.perf_counter() - t, 2), demos=syn.demos_written, successes=syn.successes, dataset=str(data)
    )

    t = time.perf_counter()
    root = out / "run"
    if root.exists():
        shutil.rmtree(root)
    runs, trained = [], []
    for k in range(cfg.candidates):
        tcfg = override(
            PRESETS["small"],
            [
                f"model.hidden={cfg.hidden}",
                f"optim.max_epochs={cfg.epochs}",
                f"seed={cfg.seed + k}",
                f"split_seed={cfg.seed}",
            ],
        )
        run = root if cfg.candidates == 1 else root / f"seed_{cfg.seed + k}"
        trained.append(run_experiment(str(data), tcfg, str(run), progress=progress))
        runs.append(run)
    stages["train"] = dict(seconds=round(time.perf_counter() - t, 2), workdir=str(root), candidates=cfg.candidates)

    ecfg = EvalConfig(
        n=cfg.reproductions, batch=cfg.reproductions, horizon=cfg.horizon, seed=cfg.seed, backend=cfg.backend
    )
    run = runs[0]
    if cfg.candidates > 1:
        from .select import select_by_rollout

        t = time.perf_counter()
        sel = select_by_rollout(
            [str(r) for r in runs],
            str(data),
            replace(ecfg, n=cfg.select_reproductions, batch=cfg.select_reproductions, starts=cfg.select_starts),
            out=str(out / "select"),
            progress=progress,
        )
        run = Path(sel["chosen"])
        stages["select"] = dict(
            seconds=round(time.perf_counter() - t, 2),
            chosen=sel["chosen"],
            starts=sel["starts"],
            ranking=[
                {k: r[k] for k in ("workdir", "successes", "n", "mean_position_error", "outcomes")}
                for r in sel["ranking"]
            ],
        )

    stages["train"]["nets"] = {
        n: dict(epochs=r["epochs"], valid_mse=r["best_valid_loss"], test_mse=r["test_loss"])
        for n, r in trained[runs.index(run)]["nets"].items()
    }  # the chosen candidate's

    t = time.perf_counter()
    ev = evaluate(str(run), str(data), ecfg, out=str(out / "eval"), progress=progress)
    ev.pop("records")
    stages["eval"] = dict(
        seconds=round(time.perf_counter() - t, 2),
        workdir=str(run),
        **{k: ev[k] for k in ("n", "successes", "success_rate", "wilson95", "outcomes", "compile_s", "backend")},
    )
    summary = dict(job="pipeline", config=asdict(cfg), stages=stages, seconds=round(time.perf_counter() - t0, 2))
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    return summary


def format_pipeline(s: dict[str, Any]) -> str:
    st = s["stages"]
    e = st["eval"]
    lines = [
        f"main job: scenes -> record -> train -> eval ({s['seconds']} s); outputs in {s['config']['out']}",
        f"  scenes: scripted grasp-and-place placed {st['scenes']['placed']}/{st['scenes']['tasks']} tasks"
        f" (skeletal hand), pictures via {st['scenes']['gl_backend']} ({st['scenes']['seconds']} s)",
        f"  record: {st['record']['demos']} synthetic {s['config']['task']} demos through the glove emulator,"
        f" {st['record']['successes']} successful ({st['record']['seconds']} s)",
        "  train:  "
        + "; ".join(
            f"{n} net {v['epochs']} epochs, valid MSE {v['valid_mse']:.2e}" for n, v in st["train"]["nets"].items()
        )
        + f" ({st['train']['seconds']} s)",
        *(
            [
                f"  select: {len(st['select']['ranking'])} candidates (seeds), {st['select']['starts']}-start successes "
                + ", ".join(f"{r['successes']}/{r['n']}" for r in st["select"]["ranking"])
                + f" (best first); chosen {st['select']['chosen']} ({st['select']['seconds']} s)"
            ]
            if "select" in st
            else []
        ),
        f"  eval:   {e['successes']}/{e['n']} closed-loop reproductions succeeded ({100 * e['success_rate']:.0f} %,"
        f" 95 % CI {100 * e['wilson95'][0]:.0f}-{100 * e['wilson95'][1]:.0f} %), outcomes {e['outcomes']}"
        f" ({st['eval']['seconds']} s, MJX on {e['backend']})",
    ]
    return "\n".join(lines)
