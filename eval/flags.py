"""Command-line flags shared by `python -m eval` and `python -m eval.bench`. Nothing here imports
mujoco: the GL backend is chosen before it is."""

from __future__ import annotations

import argparse
from typing import Any

SOLVER_FLAGS = (
    "timestep",
    "solver_iterations",
    "ls_iterations",
    "carry",
    "release_clear_s",
)  # eval.run.EvalConfig fields
CARRY_MODES = ("kinematic", "weld")  # mjx_scenes.builder.CARRY_MODES (not imported: no mujoco before the GL choice)


def physics_flags(p: argparse.ArgumentParser) -> None:
    """The solver settings of eval.run.EvalConfig; left out, its defaults (the recorder's)."""
    from record.cli_errors import nonnegative_float, positive_float, positive_int

    p.add_argument(
        "--timestep",
        type=positive_float,
        default=None,
        help="physics step, s (divides the 0.2 s period; default 0.005)",
    )
    p.add_argument("--solver-iterations", type=positive_int, default=None, help="default 10")
    p.add_argument("--ls-iterations", type=positive_int, default=None, help="line-search iterations (default 10)")
    p.add_argument(
        "--carry",
        choices=CARRY_MODES,
        default=None,
        help="how a held object follows the hand: kinematic (as Unity; default) or weld (the soft weld)",
    )
    p.add_argument(
        "--release-clear",
        type=nonnegative_float,
        default=None,
        dest="release_clear_s",
        help="s after the release during which the hand touches nothing, so the released object drops clear of it "
        "(default 0.2; 0: the hand's contacts stay on)",
    )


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
# nets alone (--keypose off); imported[:FAR]: the servo on the keyposes of imported demos too
# (--keypose-imported), from FAR m (default KEYPOSE_DEFAULT's); only: the keyposes alone, imported ones too.
# On the thesis' human sets each helps some tasks and hurts others (from the training starts: the knife
# 0 / 7 / 12 of 32 off / imported / imported:0.3, the mug 0 / 1 / 8 with only, the hammer 25 / 13 / 14
# off / imported / only), so which one a run gets is chosen by rollouts from its training starts
SERVO_CHOICES = ("default", "off", "imported", "only")


KEYPOSE_OFF = (0.0, 0.0, 0.0)  # --keypose off: the nets alone


def keypose_dict(k: tuple[float, float, float]) -> dict[str, float]:
    """EvalConfig's servo fields from (far, near, arrive)."""
    return dict(keypose_far=k[0], keypose_near=k[1], keypose_arrive=k[2])


def servo_fields(name: str, near: float = 0.0, arrive: float = 0.0) -> dict[str, Any]:
    """One --servo setting as EvalConfig field overrides; imported:FAR keeps the config's near and arrive."""
    base, sep, far = name.strip().lower().partition(":")
    if base not in SERVO_CHOICES or (sep and base != "imported"):
        raise ValueError(f"unknown servo setting {name!r}; choose from {', '.join(SERVO_CHOICES)} (imported:FAR too)")
    if base == "default":
        return {}
    if base == "off":
        return dict(keypose_dict(KEYPOSE_OFF), keypose_imported=False)  # no servo: whose keyposes is moot
    if base == "only":
        return dict(keypose_dict(KEYPOSE_ONLY), keypose_imported=True)
    if not sep:
        return dict(keypose_imported=True)
    try:
        f = float(far)
        if not f > 0:
            raise ValueError("FAR must be > 0 (off is its own setting)")
        check_keypose(f, near, arrive)
    except ValueError as e:
        why = str(e) if "keypose" in str(e) or "FAR" in str(e) else "FAR must be a distance in m"
        raise ValueError(f"servo setting {name!r}: {why}") from None
    return dict(keypose_far=f, keypose_imported=True)


def keypose_flags(far: float, near: float, arrive: float, imported: bool) -> str:
    """The eval reproduce flags that give these servo fields whatever else was given: the whole servo state
    (an exact repr, so the distances round-trip)."""
    k = (far, near, arrive)
    if far == 0:
        return "--keypose off"
    s = (
        ""
        if k == KEYPOSE_DEFAULT
        else "--keypose only"
        if k == KEYPOSE_ONLY
        else "--keypose " + ",".join(repr(float(v)) for v in k)
    )
    return f"{s} --keypose-imported".strip() if imported else s


def check_keypose(far: float, near: float, arrive: float) -> None:
    """The servo's distances: all finite and >= 0, and near < far unless far is 0 (off)."""
    import math

    if not all(math.isfinite(v) and v >= 0 for v in (far, near, arrive)):
        raise ValueError(
            f"keypose servo (far {far}, near {near}, arrive {arrive}): distances must be finite and >= 0 m"
        )
    if far > 0 and not near < far:
        raise ValueError(f"keypose servo: near ({near} m) must be less than far ({far} m); far 0 turns it off")
