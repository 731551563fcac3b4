"""`python -m eval.table`: the closed-loop results table from evaluation folders (each holding the
summary.json that `python -m eval reproduce --out` writes), one row per task, data and policy.

  python -m eval.table --row 'cube_slot|synthetic_haptic_on|grounded128|DIR|H100|COMMAND' ... --out FILE.json

Each --row is task|data|label|folder|device|command; the numbers come from the folder's summary.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any


def row_from(task: str, data: str, label: str, folder: str, device: str, command: str) -> dict[str, Any]:
    p = Path(folder) / "summary.json"
    if not p.exists():
        raise FileNotFoundError(f"{p}: no evaluation summary (python -m eval reproduce --out {folder})")
    s = json.loads(p.read_text())
    return dict(
        task=task,
        data=data,
        policy=f"{label} ({s.get('policy', 'thesis')} loop)",
        n=s["n"],
        successes=s["successes"],
        success_rate=s["success_rate"],
        wilson95=s["wilson95"],
        outcomes=s["outcomes"],
        horizon=s["config"]["horizon"],
        device=device,
        command=command,
        source=str(folder),
    )


def format_table(rows: list[dict[str, Any]]) -> str:
    lines = [f"{'task':<13} {'data':<22} {'policy':<34} {'success':>16}  outcomes"]
    for r in rows:
        lo, hi = r["wilson95"]
        lines.append(
            f"{r['task']:<13} {r['data']:<22} {r['policy']:<34} {r['successes']:>5}/{r['n']:<5}"
            f"{100 * r['success_rate']:5.1f} %  [{100 * lo:.1f}, {100 * hi:.1f}] {r['outcomes']}  ({r['device']})"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m eval.table", description=__doc__.split("\n\n")[0])
    ap.add_argument("--row", action="append", required=True, metavar="TASK|DATA|LABEL|FOLDER|DEVICE|COMMAND")
    ap.add_argument("--out", default=None, help="write {'rows': [...]} here")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    try:
        rows = []
        for spec in args.row:
            parts = spec.split("|")
            if len(parts) != 6:
                raise ValueError(f"--row {spec!r}: expected task|data|label|folder|device|command")
            rows.append(row_from(*parts))
    except (ValueError, FileNotFoundError, KeyError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(json.dumps({"rows": rows}, indent=1))
    print(json.dumps({"rows": rows}, indent=1) if args.json else format_table(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
