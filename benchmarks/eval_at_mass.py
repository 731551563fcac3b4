"""`python -m eval` with one task's object at another mass, for the evaluation alone (the nets, their data and the
task table as they are): how the 24th session traced the closed-loop loss of the 1 kg experiment to the mass the eval
runs at or to the recordings the nets learned from (README, closed-loop section). Measurement only.

    python benchmarks/eval_at_mass.py TASK KG reproduce --workdir W --data D --backend cpu --n 24 [--json --out DIR]
"""

from __future__ import annotations

import os
import runpy
import sys
from dataclasses import replace
from pathlib import Path

os.environ.setdefault("JAX_PLATFORMS", "cpu")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def main() -> None:
    if len(sys.argv) < 4:
        sys.exit(__doc__.split("\n\n")[1].strip().join(("usage: ", "")))
    task, kg = sys.argv[1], sys.argv[2]
    import mjx_scenes.tasks as tasks

    try:
        mass = float(kg)
    except ValueError:
        sys.exit(f"error: mass {kg!r} is not a number of kg")
    try:  # the table's own check of the task and the mass (tasks.with_object_mass)
        at_mass = tasks.get_task(tasks.with_object_mass(task, mass))
    except ValueError as e:
        sys.exit(f"error: {e}")
    # the eval builds its scene from the workdir's task name, so that entry itself is replaced, in this process only
    tasks.TASKS[task] = replace(at_mass, name=task)
    sys.argv = ["python -m eval"] + sys.argv[3:]
    runpy.run_module("eval", run_name="__main__")


if __name__ == "__main__":
    main()
