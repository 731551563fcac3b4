"""`python -m train.bench`: training throughput and time to the plateau on real datasets.

  python -m train.bench --data DIR [--data DIR ...] [--config thesis] [--set model.hidden=3280]
                        [--steps 20] [--to-plateau] [--out benchmarks/results/train_cpu.json] [--json]

Per dataset and net: compile time, train steps/s and windows/s (measured after the compile, each
step waited for), and with --to-plateau the full experiment (both nets until early stopping) with
its wall time. Writes the rows to --out after every dataset.
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import asdict
from pathlib import Path

import jax
import numpy as np


def bench_steps(data: str, cfg, steps: int, workdir: Path) -> list[dict]:
    from .data import load_sequences, phase_data, split
    from .experiment import _split_sizes
    from .loop import Trainer

    seqs = load_sequences(data, cfg.convention)
    n_test, n_valid = _split_sizes(cfg, len(seqs))
    tr, va, te = split(len(seqs), n_test, n_valid, cfg.seed)
    rows = []
    for net in ("reach", "manip") if cfg.phase_split else ("all",):
        pd = phase_data(seqs, dict(train=tr, valid=va, test=te), net, cfg.phase_start)
        t = Trainer(net, cfg.model, cfg.optim, pd, cfg.seed, workdir, progress=False)
        state = t.init_state()
        x, y = pd.x["train"], pd.y["train"]
        order = np.random.default_rng(0).permutation(len(x))
        batches = list(t._batches(x, y, np.resize(order, t.batch * (steps + 1))))
        t0 = time.perf_counter()
        state, loss = t._step(state, *batches[0])
        jax.block_until_ready(loss)
        compile_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        for b in batches[1 : steps + 1]:
            state, loss = t._step(state, *b)
        jax.block_until_ready(loss)
        dt = time.perf_counter() - t0
        epoch_steps = int(np.ceil(len(x) / t.batch))
        rows.append(
            dict(
                data=Path(data).name,
                net=net,
                windows_train=int(len(x)),
                batch=t.batch,
                hidden=cfg.model.hidden,
                kind=cfg.model.kind,
                compile_s=round(compile_s, 2),
                steps_per_s=round(steps / dt, 2),
                windows_per_s=round(steps * t.batch / dt, 1),
                epoch_s_est=round(epoch_steps * dt / steps, 3),
            )
        )
    return rows


def main(argv: list[str] | None = None) -> int:
    from .experiment import PRESETS, override, run_experiment

    p = argparse.ArgumentParser(prog="python -m train.bench")
    p.add_argument("--data", action="append", required=True)
    p.add_argument("--config", default="thesis", choices=sorted(PRESETS))
    p.add_argument("--set", action="append", default=[])
    p.add_argument("--steps", type=int, default=20)
    p.add_argument("--to-plateau", action="store_true")
    p.add_argument("--workdir", default="outputs/train_bench")
    p.add_argument("--out", default=None)
    p.add_argument("--json", action="store_true")
    args = p.parse_args(argv)
    cfg = override(PRESETS[args.config], args.set)
    dev = jax.devices()[0]
    res = dict(
        backend=jax.default_backend(),
        device=str(getattr(dev, "device_kind", dev.platform)),
        devices=jax.device_count(),
        config=args.config,
        resolved=asdict(cfg),
        steps=[],
        plateau=[],
    )
    for data in args.data:
        wd = Path(args.workdir) / Path(data).name
        res["steps"] += bench_steps(data, cfg, args.steps, wd / "steps")
        if args.to_plateau:
            s = run_experiment(data, cfg, str(wd / "plateau"), progress=False)
            res["plateau"].append(
                dict(
                    data=Path(data).name,
                    seconds=s["seconds"],
                    nets={
                        n: dict(
                            epochs=r["epochs"],
                            best_epoch=r["best_epoch"],
                            seconds=r["seconds"],
                            stopped=r["stopped"],
                            train_mse=r["final_train_loss"],
                            valid_mse=r["best_valid_loss"],
                            test_mse=r["test_loss"],
                            one_step_test=r["one_step_test"],
                        )
                        for n, r in s["nets"].items()
                    },
                )
            )
        if args.out:
            Path(args.out).parent.mkdir(parents=True, exist_ok=True)
            Path(args.out).write_text(json.dumps(res, indent=1))
    if args.json:
        print(json.dumps(res, indent=1))
    else:
        print(
            f"{res['device']} ({res['backend']}, {res['devices']} device(s)); config {args.config}, hidden {cfg.model.hidden}"
        )
        print(
            f"{'data':14s}{'net':7s}{'windows':>9s}{'batch':>7s}{'compile s':>11s}{'steps/s':>9s}{'windows/s':>11s}{'epoch s':>9s}"
        )
        for r in res["steps"]:
            print(
                f"{r['data']:14s}{r['net']:7s}{r['windows_train']:>9d}{r['batch']:>7d}{r['compile_s']:>11.2f}"
                f"{r['steps_per_s']:>9.2f}{r['windows_per_s']:>11.1f}{r['epoch_s_est']:>9.3f}"
            )
        for r in res["plateau"]:
            nets = "; ".join(
                f"{n}: {v['epochs']} epochs ({v['stopped']}) {v['seconds']} s, valid {v['valid_mse']:.2e}"
                for n, v in r["nets"].items()
            )
            print(f"{r['data']}: both nets {r['seconds']} s — {nets}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
