"""`python -m eval dagger`: DAgger for the manipulation net, with the demonstrations as the expert.

Why: the diagnosis (eval diagnose, per-step traces) found the manip net's failures are covariate
shift at the phase switch. Free-running from a demo's own switch window it carries the cube to the
slot; from the loop's own window (its reach history differs from the demos') it lifts too little and
crawls. DAgger (Ross et al. 2011) trains the net on the states its own closed loop visits.

The expert: each rollout starts from a training demo's own spawn and first 10 rows, so that demo is
the reference path. At every manip step the label is the demo's row after the one nearest to where
the held object is, searched from one row past the last match (the path is followed in order, and
the demo's clock moves on with the loop's): a step
back onto the demonstrated path at its own pace, and the demo's release label there. The channels
(hidden from a `pose`-input net) are the demo's grip.

`--expert planner` labels instead with the synthetic demonstrator's place rule (record/synth.py), in the
manip net's own frame and measured on the training demos (PlaceGoal): a step over the release pose, then
down onto it, and "release" there; it needs no demo to follow, so it labels any state the loop reaches.

Each iteration: roll the current pair out in CPU MuJoCo on the training demos, label, add the
windows to the manip net's training set, retrain the manip net into a new workdir. The reach net,
the scaler and the step scale are kept, so the new workdir evaluates like any other.
"""

from __future__ import annotations

import json
import shutil
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mjx_scenes.frames import quat_angle, quat_conj, quat_mean, quat_mul, quat_slerp
from record.dataset import Dataset
from record.iteration import DELTA_P, N_FEATURES, N_POSE, QUAT, iteration
from train.data import RESIDUAL, WINDOW, DemoSeq

from .flags import EXPERTS


@dataclass(frozen=True)
class DaggerConfig:
    iterations: int = 1
    expert: str = "demos"  # who labels: the rollout's own demo ("demos") or the place planner ("planner")
    search_ahead: int = 12  # demo rows the nearest-row search may move forward per step
    release_near: float = 0.01  # m: a state is labelled "release" only this near the demo's release pose
    horizon: int = 0  # control steps per rollout; 0 = the evaluator's (1.2 x the longest demo)
    seed: int = 0
    # Retrain each round's manip net from the previous round's (the run's own for round 1) instead of a
    # fresh initialisation (seed + round): a round is then not also a new draw of the seed lottery,
    # which alone spread closed-loop success 2-10/32 on the main job's data.
    fine_tune: bool = False


def nearest_ahead(path: np.ndarray, pos: np.ndarray, start: int, ahead: int) -> int:
    """The row of `path` (n, 3) nearest to `pos` among rows start..start+ahead."""
    stop = min(len(path), start + ahead + 1)
    return start + int(np.argmin(np.linalg.norm(path[start:stop] - pos, axis=1)))


def label_rollout(
    wins: list[np.ndarray], seq: DemoSeq, ahead: int, near: float = 0.01
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(windows, next iterations, release labels) for the manip steps of one rollout, labelled from
    its demo `seq` (unscaled, the trainer's layout)."""
    manip = seq.manip
    path = manip[:, DELTA_P]
    xs, ys, ls = [], [], []
    j = -1
    for w in wins:
        # the demo's clock moves on with the loop's (at least a row a step): a nearest-only match
        # would stay on the first of the demo's still rows after the grasp and label "stand still"
        j = nearest_ahead(path, w[-1, DELTA_P], min(j + 1, len(path) - 1), ahead)
        nxt = min(j + 1, len(manip) - 1)
        y = manip[nxt].copy()
        if float(np.dot(y[QUAT], w[-1, QUAT])) < 0:  # q and -q: the label on the window's side (a residual step)
            y[QUAT] = -y[QUAT]
        xs.append(w)
        ys.append(y)
        # let go where the demo let go: past its release row *and* within `near` of its pose there
        # (the clock alone labelled "release" wherever the loop's object happened to be: misplaced)
        at = seq.release_row - seq.grasp_row
        ls.append(
            float(
                seq.release_row >= 0
                and nxt >= at
                and np.linalg.norm(w[-1, DELTA_P] - path[min(at, len(path) - 1)]) < near
            )
        )
    if not xs:
        return np.zeros((0, WINDOW, N_FEATURES)), np.zeros((0, N_FEATURES)), np.zeros(0, np.float32)
    return np.stack(xs), np.stack(ys), np.asarray(ls, np.float32)


@dataclass(frozen=True)
class PlaceGoal:
    """The place planner's goal in the manip net's pose space (its frame and convention), measured on
    the training demos: where they let go, how high above it they came in, their step sizes."""

    release_dp: np.ndarray  # (3,) the median pose at the demos' release rows
    release_q: np.ndarray  # (4,)
    up: np.ndarray  # (3,) the Δp of "higher" (the thesis' Δp = p_ref - p: up is -z; the object frame's: its -z)
    approach: float  # m above the release pose where the demos were last away from it sideways
    carry: float  # m above the release pose: the demos' highest point of the carry (they lift to it first)
    carry_side: float  # m sideways from the release pose at that highest point
    step: float  # m per row: the demos' median moving step
    turn: float  # rad per row: the demos' median turning step


def _across(v: np.ndarray, up: np.ndarray) -> np.ndarray:
    """The length of v (..., 3) across `up`: how far sideways."""
    return np.linalg.norm(v - (v @ up)[..., None] * up, axis=-1)


def place_goal(seqs: list[DemoSeq]) -> PlaceGoal:
    """The training demos' release poses and pace (see PlaceGoal)."""
    rel = [s for s in seqs if s.grasp_row >= 0 and s.release_row > s.grasp_row]
    if not rel:
        raise ValueError("the place planner needs training demos that released (none did)")
    ats = [min(s.release_row - s.grasp_row, len(s.manip) - 1) for s in rel]
    dp_r = np.median(np.stack([s.manip[a, DELTA_P] for s, a in zip(rel, ats)]), 0)
    q_r = quat_mean(np.stack([s.manip[a, QUAT] for s, a in zip(rel, ats)]))
    up = np.array([0.0, 0.0, -1.0])  # Δp = p_ref - p in world (thesis) or target (object) axes: z up both
    heights, tops, steps, turns = [], [], [], []
    for s, a in zip(rel, ats):
        off = s.manip[: a + 1, DELTA_P] - s.manip[a, DELTA_P]
        rel_h, side = off @ up, _across(off, up)
        top = int(np.argmax(rel_h))
        tops.append((float(rel_h[top]), float(side[top])))
        away = np.nonzero(side > 0.01)[0]
        if len(away):
            heights.append(float(rel_h[away[-1]]))
        d = np.linalg.norm(np.diff(s.manip[:, DELTA_P], axis=0), axis=1)
        steps += d[d > 0.002].tolist()
        q = s.manip[:, QUAT]
        turns += quat_angle(quat_mul(quat_conj(q[:-1]), q[1:])).tolist()
    moving_turns = [t for t in turns if t > 1e-3]
    # the approach point stays over the release pose (2 cm at least), or far-off states would be led
    # sideways into the target
    approach = max(0.02, float(np.median(heights))) if heights else 0.05
    top_h, top_side = np.median(np.asarray(tops), axis=0)
    return PlaceGoal(
        dp_r,
        q_r,
        up,
        approach,
        max(approach, float(top_h)),
        max(0.01, float(top_side)),
        float(np.median(steps)) if steps else 0.02,
        float(np.median(moving_turns)) if moving_turns else 0.1,
    )


def planner_label(w: np.ndarray, goal: PlaceGoal, near: float, lead: int = 1) -> tuple[np.ndarray, float]:
    """The planner's next iteration from a manip window (its last row) and its release label, the
    demos' path in three legs (record/synth.py's): straight up while below the line from the demos'
    highest carry point down to the point over the release pose at their approach height, then in a
    straight line to that point (no lower than now), then straight down onto the release pose, at the
    demos' pace; let go there (within `near`).
    lead: the net's label is `lead` rows ahead (ModelConfig.lead), so the step is `lead` demo steps."""
    x, q = w[-1, DELTA_P], w[-1, QUAT]
    off = x - goal.release_dp
    side = float(_across(off, goal.up))  # off the release pose sideways
    above = goal.release_dp + goal.approach * goal.up
    # sideways far off: towards the approach point (no lower than it); aligned: down onto the release pose
    lift = max(0.0, float(np.dot(x - above, goal.up)))  # already higher than the approach: stay there
    height = float(np.dot(off, goal.up))  # above the release pose
    floor = goal.approach + (goal.carry - goal.approach) * min(1.0, side / goal.carry_side)  # the demos' carry line
    if side >= min(0.01, near) and height < floor - 0.005:  # below it (just picked up): straight up
        tgt = x + (floor - height) * goal.up
    else:
        tgt = goal.release_dp if side < min(0.01, near) else above + lift * goal.up
    d = tgt - x
    dist, step = float(np.linalg.norm(d)), lead * goal.step
    y = w[-1].copy()
    y[DELTA_P] = x + (d if dist <= step else d * step / dist)
    ang = float(quat_angle(quat_mul(quat_conj(q), goal.release_q)))
    y[QUAT] = quat_slerp(q, goal.release_q, 1.0 if ang <= lead * goal.turn else lead * goal.turn / ang)  # q's side
    return y, float(np.linalg.norm(off) < near)


def rollout_manip_windows(
    workdir: str, data: str, names: list[str], horizon: int, progress: bool = True
) -> tuple[dict[str, list[np.ndarray]], dict[str, Any]]:
    """The manip net's windows along closed-loop rollouts from each named demo's own spawn and start
    (CPU MuJoCo, the evaluator's policy and scene), until the release is decided or the horizon."""
    from tqdm import tqdm

    from mjx_scenes.cpu_sim import CpuSim

    from .reproduce import cpu_policy_step, cpu_reproduction, load_policy, policy_arrays
    from .run import EvalConfig, eval_scene

    pol = load_policy(workdir, data)
    arrays, act = policy_arrays(pol), cpu_policy_step(pol)
    ds = Dataset(data)
    frames = ds.manifest.provenance.get("unity_frames")
    sim = CpuSim(eval_scene(ds.manifest.task, ds.manifest.hand, EvalConfig()))
    out: dict[str, list[np.ndarray]] = {}
    stats = dict(rollouts=0, successes=0, grasped=0)
    all_names = ds.names()
    for name in tqdm(names, desc="dagger rollouts", unit="demo", disable=not progress):
        d = ds.load(all_names.index(name))
        it = iteration(d, pol.convention, frames)
        if d.grasp_row <= WINDOW or len(it) < WINDOW:
            continue
        wins: list[np.ndarray] = []

        def keep(carry: Any, _rep: Any, wins: list = wins) -> None:  # the manip net's window, until it lets go
            if bool(carry.phase) and not bool(carry.release):
                wins.append(np.asarray(carry.win, np.float64))

        r = cpu_reproduction(
            sim,
            pol,
            np.asarray(d.object_pos[0], float),
            np.asarray(d.object_quat[0], float),
            it[:WINDOW].astype(np.float32),
            horizon,
            act,
            arrays,
            on_step=keep,
        )
        out[name] = wins
        stats["rollouts"] += 1
        stats["grasped"] += int(r["grasp_step"] >= 0)
        stats["successes"] += int(bool(r["goal"].success))
    return out, stats


def augmented_manip_data(run: Path, data: str, extra: list[tuple[np.ndarray, np.ndarray, np.ndarray]]) -> Any:
    """The run's own manip PhaseData (its split, scaler and step scale) with the labelled rollout
    windows added to the training set, in the trainer's scaled (residual) units."""
    from train.experiment import load_config, net_model, net_phase_data, split_sequences

    cfg = load_config(run)
    seqs, parts = split_sequences(data, cfg)
    mcfg = net_model(cfg, "manip")
    pd = net_phase_data(cfg, seqs, parts, "manip")
    x = np.concatenate([e[0] for e in extra]) if extra else np.zeros((0, WINDOW, N_FEATURES))
    y = np.concatenate([e[1] for e in extra]) if extra else np.zeros((0, N_FEATURES))
    lab = np.concatenate([e[2] for e in extra]) if extra else np.zeros(0, np.float32)
    xs, ys = pd.scaler.scale(x).astype(np.float32), pd.scaler.scale(y).astype(np.float32)
    if pd.step_scale is not None:
        ys = np.where(RESIDUAL, (ys - xs[:, -1]) / pd.step_scale, ys).astype(np.float32)
        # a step back onto the path no larger than the demos' own steps (a far-off state's label
        # would otherwise be a jump no demo made, and the squared error would be all about it)
        base = pd.y["train"][:, :N_FEATURES]
        lo_, hi_ = np.nanmin(base, axis=0), np.nanmax(base, axis=0)  # NaN: unlabelled windows (far_negatives)
        ys[:, :N_FEATURES] = np.where(RESIDUAL, np.clip(ys[:, :N_FEATURES], lo_, hi_), ys[:, :N_FEATURES])
    if mcfg.event_head:
        ys = np.concatenate([ys, lab[:, None]], axis=1)
    # the experts label one step: a chunked net's later rows are left unlabelled (NaN, masked in the loss)
    ys = np.concatenate([ys, np.full((len(ys), N_POSE * (mcfg.chunk - 1)), np.nan, np.float32)], axis=1)
    pd.x["train"] = np.concatenate([pd.x["train"], xs])
    pd.y["train"] = np.concatenate([pd.y["train"], ys])
    if pd.train_weight is not None:  # the rollout windows weigh 1
        pd.train_weight = np.concatenate([pd.train_weight, np.ones(len(xs), np.float32)])
    return cfg, mcfg, pd


def dagger(
    workdir: str, data: str, out: str, cfg: DaggerConfig = DaggerConfig(), progress: bool = True
) -> dict[str, Any]:
    """`iterations` rounds of rollouts, labels and a retrained manip net; each round's workdir is
    `out`/iter_<k> (a complete run: evaluate it with `eval reproduce --workdir`)."""
    from train.experiment import load_config, load_trained, net_model, split_sequences
    from train.loop import Trainer

    from .run import auto_horizon

    t0 = time.perf_counter()
    horizon = cfg.horizon or auto_horizon(data)
    src, rounds, extra = Path(workdir), [], []
    if cfg.expert not in EXPERTS:
        raise ValueError(f"unknown DAgger expert {cfg.expert!r}; choose one of {', '.join(EXPERTS)}")
    run_cfg = load_config(src)
    seqs, parts = split_sequences(data, run_cfg)  # the same demos and split every round
    train = {seqs[i].name: seqs[i] for i in parts["train"]}
    goal = place_goal(list(train.values())) if cfg.expert == "planner" else None
    lead = net_model(run_cfg, "manip").lead
    for k in range(1, cfg.iterations + 1):
        wins, stats = rollout_manip_windows(str(src), data, list(train), horizon, progress)
        if goal is None:
            extra += [label_rollout(w, train[n], cfg.search_ahead, cfg.release_near) for n, w in wins.items() if w]
        else:
            for ws in (ws for ws in wins.values() if ws):  # one (windows, labels, events) block per rollout
                ys, labs = zip(*(planner_label(w, goal, cfg.release_near, lead) for w in ws))
                extra.append((np.stack(ws), np.stack(ys), np.asarray(labs, np.float32)))
        dst = Path(out) / f"iter_{k}"
        if dst.exists():
            shutil.rmtree(dst)
        shutil.copytree(src, dst, ignore=shutil.ignore_patterns("tensorboard"))
        shutil.rmtree(dst / "checkpoints" / "manip", ignore_errors=True)
        ecfg, mcfg, pd = augmented_manip_data(dst, data, extra)
        init = load_trained(src, "manip").params if cfg.fine_tune else None
        _, res = Trainer("manip", mcfg, ecfg.optim, pd, ecfg.seed + k, dst, progress, init_params=init).fit()
        rounds.append(
            dict(
                iteration=k,
                workdir=str(dst),
                added_windows=int(sum(len(e[0]) for e in extra)),
                rollouts=stats,
                manip_epochs=res.epochs,
                manip_valid=round(res.best_valid_loss, 5),
            )
        )
        src = dst
    summary = dict(
        workdir=str(workdir),
        data=str(data),
        out=str(out),
        horizon=horizon,
        expert=cfg.expert,
        fine_tune=cfg.fine_tune,
        place_goal=None if goal is None else {k: np.asarray(v).tolist() for k, v in asdict(goal).items()},
        rounds=rounds,
        seconds=round(time.perf_counter() - t0, 1),
    )
    Path(out).mkdir(parents=True, exist_ok=True)
    (Path(out) / "dagger.json").write_text(json.dumps(summary, indent=1))
    return summary


__all__ = [
    "EXPERTS",
    "DaggerConfig",
    "PlaceGoal",
    "place_goal",
    "planner_label",
    "dagger",
    "label_rollout",
    "nearest_ahead",
    "rollout_manip_windows",
]
