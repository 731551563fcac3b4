"""`python -m train ...`: train the two-phase nets (or a baseline) on a dataset; sweeps.

python -m train --data DIR --config thesis --workdir W [--set model.hidden=128 ...] [--resume]
python -m train sweep --data DIR [--data DIR2 ...] --configs thesis,mlp1 --seeds 0,1 --workdir ROOT
multi-host: add --coordinator HOST:PORT --num-processes N --process-id I to every process
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from record.cli_errors import int_list, main_guard

from . import distributed


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="config override (repeatable)")
    p.add_argument("--resume", action="store_true", help="continue an interrupted run from its last checkpoint")
    distributed.add_flags(p)
    p.add_argument("--json", action="store_true")


def _format(s: dict) -> str:
    lines = [
        f"{s['data']}: {s['demos']} demos (train {s['split']['train']}, valid {s['split']['valid']},"
        f" test {s['split']['test']}); {s['devices']} {s['backend']} device(s), {s['processes']} process(es);"
        f" {s['seconds']} s",
        f"{'net':6s}{'epochs':>7s}{'best':>6s}{'stopped':>11s}{'train MSE':>11s}{'valid MSE':>11s}{'test MSE':>10s}"
        f"{'steps/s':>9s}{'time s':>8s}{'ch rmse':>9s}{'pos mm':>8s}{'rot deg':>8s}",
    ]
    for name, r in s["nets"].items():
        e = r["one_step_test"]
        lines.append(
            f"{name:6s}{r['epochs']:>7d}{r['best_epoch']:>6d}{r['stopped']:>11s}{r['final_train_loss']:>11.2e}"
            f"{r['best_valid_loss']:>11.2e}{r['test_loss']:>10.2e}{r['steps_per_s']:>9.1f}{r['seconds']:>8.1f}"
            f"{e.get('channels_rmse', float('nan')):>9.1f}{e.get('position_rmse_mm', float('nan')):>8.1f}"
            f"{e.get('rotation_mean_deg', float('nan')):>8.2f}"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    from .experiment import PRESETS, override, run_experiment

    if argv and argv[0] == "sweep":
        p = argparse.ArgumentParser(prog="python -m train sweep")
        p.add_argument("--data", action="append", required=True)
        p.add_argument("--configs", default="thesis", help=f"comma-separated presets: {', '.join(sorted(PRESETS))}")
        p.add_argument("--seeds", type=int_list, default=[0], help="comma-separated seeds")
        p.add_argument(
            "--grid",
            action="append",
            default=[],
            metavar="KEY=V1,V2",
            help="sweep a config key over values (repeatable: the product is run)",
        )
        p.add_argument("--workdir", required=True)
        _common(p)
        args = p.parse_args(argv[1:])
        configs = args.configs.split(",")
        unknown = [c for c in configs if c not in PRESETS]
        if unknown:
            p.error(f"argument --configs: unknown preset {unknown[0]!r} (choose from {', '.join(sorted(PRESETS))})")
        bad_grid = [g for g in args.grid if "=" not in g]
        if bad_grid:
            p.error(f"argument --grid: {bad_grid[0]!r}: expected KEY=V1,V2")
        import itertools

        grid = [[f"{k}={v}" for v in vals.split(",")] for k, _, vals in (g.partition("=") for g in args.grid)]
        cfgs = {}  # every condition's config, built once: a bad value is a usage error before anything trains
        for c, point in itertools.product(configs, itertools.product(*grid)):
            try:
                cfgs[c, point] = override(PRESETS[c], args.set + list(point))
            except ValueError as e:
                p.error(f"--set/--grid {e}")
        distributed.initialize(args)
        rows = []
        try:
            for data, name, point, seed in itertools.product(args.data, configs, itertools.product(*grid), args.seeds):
                cfg = override(cfgs[name, point], [f"seed={seed}"])
                cond = name + "".join(f"_{a.replace('=', '-')}" for a in point)
                wd = Path(args.workdir) / Path(data).name / cond / f"seed{seed}"
                done = wd / "summary.json"
                if done.exists() and not args.resume:
                    s = json.loads(done.read_text())  # a finished condition is not redone
                else:
                    s = run_experiment(data, cfg, str(wd), resume=args.resume, progress=not args.json)
                rows.append(dict(data=data, config=cond, seed=seed, workdir=str(wd), nets=s["nets"]))
        except (ValueError, FileNotFoundError) as e:
            print(f"error: {e}", file=sys.stderr)
            return 1
        out = dict(runs=rows)
        if args.json:
            print(json.dumps(out, indent=1, default=str))
        else:
            for r in rows:
                nets = ", ".join(
                    f"{n}: valid {v['best_valid_loss']:.2e} test {v['test_loss']:.2e}" for n, v in r["nets"].items()
                )
                print(f"{Path(r['data']).name:16s} {r['config']:12s} seed {r['seed']}: {nets}")
        return 0

    p = argparse.ArgumentParser(
        prog="python -m train", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--data", required=True, help="a dataset folder (record's format)")
    p.add_argument("--config", default="thesis", choices=sorted(PRESETS))
    p.add_argument("--workdir", required=True)
    _common(p)
    args = p.parse_args(argv)
    try:
        cfg = override(PRESETS[args.config], args.set)
    except ValueError as e:
        p.error(f"--set {e}")
    distributed.initialize(args)
    try:
        s = run_experiment(args.data, cfg, args.workdir, resume=args.resume, progress=not args.json)
    except (ValueError, FileNotFoundError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    if args.process_id == 0:
        print(json.dumps(s, indent=1, default=str) if args.json else _format(s))
    return 0


if __name__ == "__main__":
    raise SystemExit(main_guard(main))
