"""`python -m eval diagnose`: why reproductions fail, for a user.

1. K envs of a run, replayed in CPU MuJoCo with the run's policy function (the evaluator's own,
   eval.policies): per control step the phase, the hand's distance to its reference, the channel
   sum of the frozen fingers against the grip reference S0 and the release threshold
   S0 - release_drop, the event head's probability, beside the same step of the demo whose spawn
   is nearest; and the step where the failure begins (the closest approach for a hand that never
   grasped, the release for a drop or a misplacement, the first non-finite state).
2. The held-out demos: per net, the error of teacher-forced one-step prediction against free-running
   prediction (the net fed its own outputs, no physics) over the horizon: where the autoregression
   leaves the data.

Writes diagnose.json and diagnose.png under --out; prints a summary.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from mjx_scenes.cpu_sim import CpuSim
from mjx_scenes.rules import first_step, sum_sensors
from mjx_scenes.success import classify_outcome
from record.iteration import CHANNELS, DELTA_P, iteration
from train.data import WINDOW, load_sequences

from .reproduce import cpu_policy_step, cpu_start, cpu_step, policy_arrays, predict_next
from .run import EvalConfig, prepare


def trace_env(p: Any, i: int, act: Any, predict: Any, arrays: Any, sim: CpuSim) -> dict[str, Any]:
    """One env's reproduction in CPU MuJoCo, logged per control step."""
    pol, scene = p.policy, p.scene
    obs, carry = cpu_start(sim, pol, arrays, p.pos[i].astype(float), p.quat[i].astype(float), p.wins[i])
    rows: list[dict[str, Any]] = []
    grasped, released = [], []
    for k in range(p.cfg.horizon):
        cmd, rep, carry, obs = cpu_step(sim, act, arrays, carry, obs)
        _, z = predict(arrays, carry)  # the event head on the window act just used
        hp, op = np.asarray(obs.hand_pos, float), np.asarray(obs.obj_pos, float)
        st = sim.state
        grasped.append(rep.grasped)
        released.append(rep.released)
        phase = bool(np.asarray(carry.phase)) or bool(rep.grasped)
        ref = np.asarray(pol.target_pos) if phase else op
        s_frozen = float(sum_sensors(cmd.channels, np.asarray(st.frozen))) if bool(st.held) else None
        rows.append(
            dict(
                step=k,
                phase="manip" if phase else "reach",
                distance=float(np.linalg.norm(ref - hp)),
                object_to_target=float(np.linalg.norm(op - np.asarray(pol.target_pos))),
                channel_sum=float(np.sum(cmd.channels)),
                frozen_sum=s_frozen,
                grip_ref=float(st.grip_ref) if bool(st.held) else None,
                release_at=float(st.grip_ref) - scene.rules.release_drop if bool(st.held) else None,
                event_p=float(jax.nn.sigmoid(jnp.float32(z))),
                touch=np.asarray(rep.touch, int).tolist(),
                grasped=bool(rep.grasped),
                released=bool(rep.released),
                held=bool(st.held),
            )
        )
        if rep.numerical_failure:
            break
    g = sim.goal()
    grasp, release = first_step(grasped), first_step(released)
    outcome = classify_outcome(
        bool(g.success), grasp >= 0, release >= 0, bool(g.touching_target), bool(g.fell_off), sim.numerical_failure
    )
    if outcome == "success":
        onset = None
    elif outcome == "never_grasped":
        onset = int(np.argmin([r["distance"] for r in rows]))  # the closest approach
    elif outcome == "numerical":
        onset = len(rows) - 1
    else:
        onset = release if release >= 0 else grasp
    return dict(
        env=i,
        start_demo=p.used[p.starts[i]],
        outcome=outcome,
        grasp_step=grasp,
        release_step=release,
        failure_onset_step=onset,
        position_error=float(g.position_error),
        steps=rows,
    )


def demo_spawns(ds: Any) -> np.ndarray:
    """(n, 2) every demo's object spawn (read once per diagnosis)."""
    return np.stack([ds.load(j).object_pos[0, :2] for j in range(len(ds))])


def nearest_demo(p: Any, i: int, spawns: np.ndarray) -> dict[str, Any]:
    """The demo whose object spawn is nearest env i's, per row: distance to the reference, channel sum."""
    ds = p.ds
    j = int(np.argmin(np.linalg.norm(spawns - p.pos[i, :2], axis=1)))
    demo = ds.load(j)
    it = iteration(demo, p.policy.convention)
    return dict(
        name=ds.names()[j],
        grasp_row=demo.grasp_row,
        distance=np.linalg.norm(it[:, DELTA_P], axis=1).tolist(),
        channel_sum=it[:, CHANNELS].sum(1).tolist(),
    )


def prediction_curves(workdir: str, data: str, names: list[str], horizon: int) -> dict[str, Any]:
    """Per net, mean over the held-out demos of the teacher-forced and the free-running error at each
    step ahead: channels (RMSE, glove units) and position (mm)."""
    from train.experiment import load_trained

    out: dict[str, Any] = {}
    for net in ("reach", "manip"):
        tn = load_trained(workdir, net)
        f = jax.jit(lambda w, tn=tn: predict_next(tn, w))
        seqs = [s for s in load_sequences(data, tn.convention, manip_frame=tn.manip_frame) if s.name in set(names)]
        tf: list[list[np.ndarray]] = [[] for _ in range(horizon)]
        fr: list[list[np.ndarray]] = [[] for _ in range(horizon)]
        for s in seqs:
            rows = s.reach if net == "reach" else s.manip
            if len(rows) <= WINDOW:
                continue
            win = rows[:WINDOW].astype(np.float32)
            for k, t in enumerate(range(WINDOW, min(len(rows), WINDOW + horizon))):
                free = np.asarray(f(jnp.asarray(win)))
                forced = np.asarray(f(jnp.asarray(rows[t - WINDOW : t].astype(np.float32))))
                fr[k].append(free - rows[t])
                tf[k].append(forced - rows[t])
                win = np.concatenate([win[1:], free[None]]).astype(np.float32)

        def curve(errs: list[list[np.ndarray]], sl: slice, scale: float) -> list[float | None]:
            return [round(scale * float(np.sqrt(np.mean(np.stack(e)[:, sl] ** 2))), 3) if e else None for e in errs]

        out[net] = dict(
            demos=len(seqs),
            teacher_forced_channels=curve(tf, CHANNELS, 1.0),
            free_running_channels=curve(fr, CHANNELS, 1.0),
            teacher_forced_position_mm=curve(tf, DELTA_P, 1000.0),
            free_running_position_mm=curve(fr, DELTA_P, 1000.0),
        )
    return out


def diagnose(
    workdir: str, data: str, cfg: EvalConfig, envs: int, out: str | None, progress: bool = True
) -> dict[str, Any]:
    from tqdm import tqdm

    p = prepare(workdir, data, cfg)
    sim = CpuSim(p.scene)
    act, arrays = cpu_policy_step(p.policy), policy_arrays(p.policy)
    predict = jax.jit(p.policy.loop.predict)
    traces, spawns = [], demo_spawns(p.ds)
    for i in tqdm(range(min(envs, cfg.n)), desc="diagnose", unit="env", disable=not progress):
        t = trace_env(p, i, act, predict, arrays, sim)
        t["nearest_demo"] = nearest_demo(p, i, spawns)
        traces.append(t)
    # p.cfg, not cfg: prepare() resolves the automatic horizon (0) to the data's
    curves = prediction_curves(workdir, data, p.used, min(p.cfg.horizon, 40))
    res = dict(
        workdir=workdir,
        data=data,
        policy=p.policy.loop.name,
        horizon=p.cfg.horizon,
        release_drop=p.scene.rules.release_drop,
        envs=traces,
        prediction=curves,
    )
    if out:
        o = Path(out)
        o.mkdir(parents=True, exist_ok=True)
        (o / "diagnose.json").write_text(json.dumps(res, indent=1))
        res["plot"] = str(plot(res, o / "diagnose.png"))
    return res


def plot(res: dict[str, Any], path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 3, figsize=(15, 4))
    for t in res["envs"]:
        s = t["steps"]
        k = [r["step"] for r in s]
        (line,) = ax[0].plot(k, [r["distance"] for r in s], label=f"env {t['env']}: {t['outcome']}")
        nd = t["nearest_demo"]["distance"][WINDOW:]
        ax[0].plot(range(len(nd)), nd, ls=":", color=line.get_color())
        ax[1].plot(k, [r["frozen_sum"] if r["frozen_sum"] is not None else np.nan for r in s], color=line.get_color())
        ax[1].plot(
            k, [r["release_at"] if r["release_at"] is not None else np.nan for r in s], ls="--", color=line.get_color()
        )
        if t["failure_onset_step"] is not None:
            ax[0].axvline(t["failure_onset_step"], color=line.get_color(), alpha=0.3)
    ax[0].set(title="hand to reference (solid) vs nearest demo (dotted)", xlabel="control step", ylabel="m")
    ax[0].legend(fontsize=6)
    ax[1].set(title="frozen fingers' channel sum (solid) vs release threshold (dashed)", xlabel="control step")
    for net, c in res["prediction"].items():
        ax[2].plot(c["teacher_forced_position_mm"], label=f"{net} teacher-forced")
        ax[2].plot(c["free_running_position_mm"], ls="--", label=f"{net} free-running")
    ax[2].set(title="held-out demos: position error (mm)", xlabel="steps ahead", yscale="log")
    ax[2].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def format_diagnose(res: dict[str, Any]) -> str:
    lines = [f"diagnose {res['workdir']} ({res['policy']} loop, horizon {res['horizon']})"]
    for t in res["envs"]:
        s = t["steps"]
        closest = (
            min(r["distance"] for r in s if r["phase"] == "reach") if any(r["phase"] == "reach" for r in s) else None
        )
        lines.append(
            f"  env {t['env']:3d} from {t['start_demo']}: {t['outcome']:<14} grasp step {t['grasp_step']:4d}"
            f"  release step {t['release_step']:4d}  failure begins at {t['failure_onset_step']}"
            f"  closest reach distance {closest if closest is None else round(closest, 3)} m"
            f"  (nearest demo {t['nearest_demo']['name']}, grasp row {t['nearest_demo']['grasp_row']})"
        )
    for net, c in res["prediction"].items():

        def at(v: list, k: int) -> Any:
            return v[k] if k < len(v) else None

        lines.append(
            f"  {net} net, {c['demos']} held-out demos, position error mm at 1/5/20 steps ahead: teacher-forced "
            f"{at(c['teacher_forced_position_mm'], 0)}/{at(c['teacher_forced_position_mm'], 4)}/"
            f"{at(c['teacher_forced_position_mm'], 19)}, free-running {at(c['free_running_position_mm'], 0)}/"
            f"{at(c['free_running_position_mm'], 4)}/{at(c['free_running_position_mm'], 19)}"
        )
    if "plot" in res:
        lines.append(f"  plot: {res['plot']}")
    return "\n".join(lines)
