"""Command-line flags shared by `python -m eval` and `python -m eval.bench`. Nothing here imports
mujoco: the GL backend is chosen before it is."""

from __future__ import annotations

import argparse
from typing import Any

SOLVER_FLAGS = ("timestep", "solver_iterations", "ls_iterations", "carry")  # eval.run.EvalConfig fields
CARRY_MODES = ("kinematic", "weld")  # mjx_scenes.builder.CARRY_MODES (not imported: no mujoco before the GL choice)


def physics_flags(p: argparse.ArgumentParser) -> None:
    """The solver settings of eval.run.EvalConfig; left out, its defaults (the recorder's)."""
    from record.cli_errors import positive_float, positive_int

    p.add_argument("--timestep", type=positive_float, default=None,
                   help="physics step, s (divides the 0.2 s period; default 0.005)")
    p.add_argument("--solver-iterations", type=positive_int, default=None, help="default 10")
    p.add_argument("--ls-iterations", type=positive_int, default=None, help="line-search iterations (default 10)")
    p.add_argument("--carry", choices=CARRY_MODES, default=None,
                   help="how a held object follows the hand: kinematic (as Unity; default) or weld (the soft weld)")


def solver_overrides(args: argparse.Namespace) -> dict[str, Any]:
    """The solver settings given on the command line, as EvalConfig keywords."""
    return {k: getattr(args, k) for k in SOLVER_FLAGS if getattr(args, k) is not None}


# The closed-loop policy families (eval.policies owns them; named here so that the CLI can offer
# them without importing mujoco before the GL backend is chosen).
POLICIES = ("grounded", "thesis")
EXPERTS = ("demos", "planner")  # who labels the loop's states in eval dagger (eval.dagger)

# Whose first 10 rows start the reproductions (eval.run.EvalConfig.starts): a run's held-out test demos
# report results; its training or validation demos judge candidates (eval.select), never the test ones.
START_SETS = ("test", "valid", "train")
SELECT_STARTS = ("train", "valid")


# The grounded loop's keypose servo (eval.policies.GroundedLoop.keypose_*): far, near, arrive in m.
# Far 20 cm, chosen from the training starts (`eval reproduce --starts train --n 32`, 200 synthetic demos):
# 10 cm left the bottle at 20/32 and the 40-demo mug at 23/32 (the carried object crawled outside it),
# 20 cm gave 32/32 and 29/32, and 32/32 on all six tasks
KEYPOSE_DEFAULT = (0.20, 0.03, 0.005)
# --keypose only: the servo within a kilometre, i.e. everywhere: straight to the grasp keypose, then to
# the release keypose, the nets' poses unused (their heads may still decide): what the nets add is
# measured against it
KEYPOSE_ONLY = (1000.0, 999.0, KEYPOSE_DEFAULT[2])


# eval select --servo: the loop settings a candidate is also judged under. default: as configured; off: the
# nets alone (--keypose off); imported: the servo on the keyposes of imported demos too (--keypose-imported).
# On the thesis' human sets the servo helps some tasks and hurts others (knife 0 -> 16 of 64, hammer 51 -> 21),
# so which one a run gets is chosen by rollouts from its training starts, as candidates are
SERVO_CHOICES = ("default", "off", "imported")
SERVO_FLAGS = {"default": "", "off": "--keypose off", "imported": "--keypose-imported"}


def check_keypose(far: float, near: float, arrive: float) -> None:
    """The servo's distances: all finite and >= 0, and near < far unless far is 0 (off)."""
    import math

    if not all(math.isfinite(v) and v >= 0 for v in (far, near, arrive)):
        raise ValueError(f"keypose servo (far {far}, near {near}, arrive {arrive}): distances must be finite and >= 0 m")
    if far > 0 and not near < far:
        raise ValueError(f"keypose servo: near ({near} m) must be less than far ({far} m); far 0 turns it off")
