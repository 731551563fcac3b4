"""`python -m eval reproduce`: N closed-loop reproductions of a trained pair, in MJX chunks of B sharded
over every device (and every host under jax.distributed), with per-env records (parquet) and a summary
(success with a 95 % Wilson interval, outcomes); optionally the CPU MuJoCo reference on the same spawns
and MP4s of a few envs."""

from __future__ import annotations

import json
import math
import time
from collections import Counter
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import jax
import numpy as np
from jax.sharding import NamedSharding
from jax.sharding import PartitionSpec as P

from mjx_scenes.builder import SceneConfig
from mjx_scenes.rules import first_step
from mjx_scenes.scene import Scene, make_scene
from mjx_scenes.spawn import grid_samples, sample_spawn, spawn_pose
from mjx_scenes.success import classify_outcome
from record.dataset import Dataset
from record.iteration import iteration
from train import distributed
from train.data import WINDOW

from .flags import KEYPOSE_DEFAULT, START_SETS
from .grasp_contacts import batch_snaps, object_radius, snap_closure
from .grasp_quality import summarize_closures
from .metrics import wilson
from .reproduce import ENV_RESULT_FIELDS, BatchedReproduction, Policy, PolicyArrays, load_policy, policy_arrays


@dataclass(frozen=True)
class EvalConfig:
    n: int = 64  # reproductions
    batch: int = 64  # envs per jitted chunk (rounded up to a multiple of the device count)
    # control steps (0.2 s each); 0 = from the data: 1.2 x the longest demo, less the start window
    # (a fixed 20 s cut a 28 s synthetic cube demo short of its release: a success was impossible)
    horizon: int = 0
    policy: str | None = None  # eval.policies: "grounded", "thesis"; None = grounded where the nets allow
    event_threshold: float = 0.5  # the grounded loop: the event heads' probability that decides
    temporal_ensemble: bool = False  # chunked nets: ACT's temporal ensembling (eval.policies.ThesisLoop)
    latch_close: bool = False  # the grounded loop keeps its decisions (eval.policies.GroundedLoop.latch_*)
    latch_release: bool = False
    # the grounded loop's keypose servo (eval.policies.GroundedLoop.keypose_*): from `keypose_far` m of
    # the demos' event pose the wrist blends to it, fully from `keypose_near`; within `keypose_arrive`
    # and still the event is decided. keypose_far 0: off, the nets alone
    keypose_far: float = KEYPOSE_DEFAULT[0]
    keypose_near: float = KEYPOSE_DEFAULT[1]
    keypose_arrive: float = KEYPOSE_DEFAULT[2]
    keypose_imported: bool = False  # servo to the keyposes of imported demos too (train.data.Keypose.imported)
    yaw_deg: float = 0.0  # spawn yaw range ±
    pos_range: float | None = None  # spawn position range ± (default: the task's 0.1 m)
    seed: int = 0
    spawn: str = "uniform"  # or "grid" (a fixed lattice over the same ranges)
    # How fast the wrist may follow the policy's commands (mjx_scenes.control.wrist_waypoint). A net
    # can command steps no human made (19 cm in one 0.2 s iteration); snapped to by the stiff wrist
    # weld, they fling the object. inf snaps, as the thesis' replay (and the recorder) did.
    wrist_max_speed: float = 1.0  # m/s; the human demos' 99th percentile is below 0.5
    wrist_max_turn_deg: float = 360.0  # deg/s; theirs is below 200
    # The solver settings trade accuracy for speed (a GPU's cost is per physics step, and the batched
    # solver loop runs until its slowest env converges); the defaults are the recorder's.
    timestep: float = SceneConfig.timestep  # s; the control period (0.2 s) must be a whole number of them
    solver_iterations: int = SceneConfig.iterations
    ls_iterations: int = SceneConfig.ls_iterations
    carry: str = SceneConfig.carry  # how a held object follows the hand (SceneConfig.carry: kinematic / weld)
    release_clear_s: float = SceneConfig.release_clear_s  # s the released object drops clear of the hand
    # the simulator: "mjx" (batched, jitted: GPUs), "cpu" (CPU MuJoCo one env at a time, the same
    # policy function: eval.cpu_backend), "auto" = mjx on an accelerator, cpu where JAX has only the CPU
    backend: str = "mjx"
    # Whose first 10 rows start the reproductions: the run's held-out "test" demos (results), or its
    # "valid" or "train" demos (choosing among candidates, eval.select, without looking at the test starts).
    starts: str = "test"


BACKENDS = ("auto", "mjx", "cpu")


def resolve_backend(name: str) -> str:
    if name not in BACKENDS:
        raise ValueError(f"unknown backend {name!r}; choose one of {', '.join(BACKENDS)}")
    if name == "auto":
        return "cpu" if jax.default_backend() == "cpu" else "mjx"
    return name


def auto_horizon(data: str) -> int:
    """Control steps that give every demo of the dataset's length room: 1.2 x the longest, less the
    start window the reproduction begins with."""
    lengths = [int(d.get("length", 0)) for d in Dataset(data).manifest.demos]
    return max(WINDOW, math.ceil(1.2 * max(lengths, default=100)) - WINDOW)


def eval_scene(task: str, hand: str, cfg: EvalConfig) -> Scene:
    """The scene reproductions run in: the recorder's, with the evaluator's wrist speed limits and
    solver settings (the turn limit in deg/s, as the scene's SceneConfig.wrist_max_turn_deg and the CLI's
    --wrist-max-turn). The limits are controller settings: scenes that differ only
    in them share one MjModel (builder.CONTROLLER_FIELDS), not one compiled program (reproduction_for)."""
    if not (cfg.wrist_max_speed > 0 and cfg.wrist_max_turn_deg > 0):  # also catches NaN
        raise ValueError(
            f"wrist limits must be > 0 (inf snaps): speed {cfg.wrist_max_speed} m/s, "
            f"turn {cfg.wrist_max_turn_deg} deg/s"
        )
    period = SceneConfig.control_period
    per = period / cfg.timestep if cfg.timestep > 0 else float("nan")
    if not (per >= 1 and abs(per - round(per)) < 1e-6):
        raise ValueError(f"timestep {cfg.timestep} s: must be > 0 and divide the control period ({period} s)")
    if cfg.solver_iterations < 1 or cfg.ls_iterations < 1:
        raise ValueError(f"solver iterations must be >= 1: {cfg.solver_iterations} (line search {cfg.ls_iterations})")
    return make_scene(
        task,
        hand,
        SceneConfig(
            wrist_max_speed=float(cfg.wrist_max_speed),
            wrist_max_turn_deg=float(cfg.wrist_max_turn_deg),
            timestep=float(cfg.timestep),
            iterations=int(cfg.solver_iterations),
            ls_iterations=int(cfg.ls_iterations),
            carry=cfg.carry,
            release_clear_s=float(cfg.release_clear_s),
        ),
    )


_REPROS: dict[tuple, BatchedReproduction] = {}


def reproduction_for(scene: Scene, policy: Policy, horizon: int) -> BatchedReproduction:
    """One compiled program per scene (task, hand, physics settings such as the wrist limits),
    architecture pair, convention, phase start and horizon in this process: runs that differ only in
    trained numbers (seeds, datasets) share it."""
    key = (scene.task.name, scene.hand.name, scene.config, policy.loop, horizon)
    if key not in _REPROS:
        _REPROS[key] = BatchedReproduction(scene, policy.loop, horizon, NamedSharding(env_mesh(), P()))
    return _REPROS[key]


def spawns(scene: Scene, cfg: EvalConfig) -> tuple[np.ndarray, np.ndarray]:
    if cfg.spawn == "grid":
        pos, quat = spawn_pose(scene.task, grid_samples(cfg.n), cfg.yaw_deg, cfg.pos_range)
    elif cfg.spawn == "uniform":
        pos, quat = sample_spawn(jax.random.PRNGKey(cfg.seed), scene.task, cfg.n, cfg.yaw_deg, cfg.pos_range)
    else:
        raise ValueError(f"spawn {cfg.spawn!r}: choose uniform or grid")
    return np.asarray(pos, np.float32), np.asarray(quat, np.float32)


def start_windows(data: str, names: list[str], convention: str) -> tuple[np.ndarray, list[str]]:
    """The first 10 iterations of each held-out demo (reach rows), the thesis' reproduction starts."""
    ds = Dataset(data)
    frames = ds.manifest.provenance.get("unity_frames")
    wins, used = [], []
    for name in names:
        d = ds.load(name)
        it = iteration(d, convention, frames)
        if (d.grasp_row < 0 or d.grasp_row > WINDOW) and len(it) >= WINDOW:
            wins.append(it[:WINDOW])
            used.append(name)
    if not wins:
        raise ValueError(f"{data}: none of the {len(names)} test demos has {WINDOW} reach rows to start from")
    return np.stack(wins).astype(np.float32), used


def env_mesh() -> jax.sharding.Mesh:
    """This process's devices, one env axis. Under jax.distributed each process runs its own slice of
    every chunk: a batch sharded across processes puts an all-reduce in every solver iteration of
    mjx.step's while loops (the batched loop condition), and over gloo those deadlocked."""
    return jax.make_mesh(
        (jax.local_device_count(),), ("env",), axis_types=(jax.sharding.AxisType.Auto,), devices=jax.local_devices()
    )


def _global(x: np.ndarray, sharding: NamedSharding) -> jax.Array:
    return jax.device_put(x, sharding)  # this process's devices only (env_mesh)


def _gather_processes(tree: Any) -> Any:
    """Every process's (b, ...) host arrays -> the (P b, ...) concatenation in process order, on every
    process: the whole tree packed into one array, so one collective per chunk."""
    if jax.process_count() == 1:
        return tree
    from jax.experimental import multihost_utils

    leaves, treedef = jax.tree.flatten(tree)
    wide = np.float64  # integers and flags stay exact
    flat = np.concatenate([np.asarray(x).reshape(len(x), -1).astype(wide) for x in leaves], axis=1)
    flat = np.asarray(multihost_utils.process_allgather(flat, tiled=True))
    out, at = [], 0
    for x in leaves:
        w = int(np.prod(x.shape[1:], dtype=np.int64))
        out.append(flat[:, at : at + w].reshape((len(flat),) + x.shape[1:]).astype(x.dtype))
        at += w
    return jax.tree.unflatten(treedef, out)


def process0_says(key: str, flag: bool) -> bool:
    """Process 0's value of `flag` on every process (e.g. "this condition is finished": hosts need not
    share a file system), through the coordinator's key-value store rather than a device collective:
    with a collective here, gloo deadlocked on the next gather."""
    if jax.process_count() == 1:
        return flag
    client, k = distributed.key_value_store(), f"eval/process0_says/{key}"
    if jax.process_index() == 0:
        client.key_value_set(k, "1" if flag else "0")
    return client.blocking_key_value_get(k, 3_600_000) == "1"


def run_batches(
    repro: BatchedReproduction,
    arrays: PolicyArrays,
    pos: np.ndarray,
    quat: np.ndarray,
    wins: np.ndarray,
    batch: int,
    keep_qpos: int = 0,
    progress: bool = True,
    desc: str = "reproduce",
) -> dict[str, np.ndarray]:
    """All N envs in chunks of `batch` (padded to the compiled size, sharded over the env axis of
    every device): per-env end results as host arrays, the first `keep_qpos` envs' state logs too."""
    from tqdm import tqdm

    mesh = env_mesh()
    env_sh, rep_sh = NamedSharding(mesh, P("env")), NamedSharding(mesh, P())
    nproc, pid, ldev = jax.process_count(), jax.process_index(), jax.local_device_count()
    per = ldev * math.ceil(batch / (ldev * nproc))  # this process's envs per chunk (the compiled size)
    batch = per * nproc
    arr = jax.tree.map(lambda x: _global(np.asarray(x), rep_sh), arrays)
    n = len(pos)
    out: dict[str, list] = {k: [] for k in (*ENV_RESULT_FIELDS, "qpos", "snap")}
    compiled_before = sum(repro.compile_s.values())
    t0 = time.perf_counter()
    bar = tqdm(total=n, desc=desc, unit="env", disable=not progress or pid != 0)
    for a in range(0, n, batch):
        idx = np.arange(a, min(n, a + batch))
        mine = np.resize(idx, batch)[pid * per : (pid + 1) * per]  # every chunk has the compiled size
        args = (arr, _global(pos[mine], env_sh), _global(quat[mine], env_sh), _global(wins[mine], env_sh))
        env, logs, goal = repro.execute(*args)
        k = len(idx)
        want = max(0, min(keep_qpos - a, k))
        h = jax.tree.map(
            np.asarray,
            dict(
                grasped=logs.grasped,
                released=logs.released,
                goal=goal,
                numerical=env.numerical_failure,
                snap=env.snap,
                qpos=logs.qpos if want else None,
            ),
        )
        h = jax.tree.map(lambda x: x[:k], _gather_processes(h))
        out["grasp_step"].append(first_step(h["grasped"]))
        out["release_step"].append(first_step(h["released"]))
        for f in ("success", "position_error", "tilt_deg", "touching_target", "fell_off"):
            out[f].append(getattr(h["goal"], f))
        out["numerical"].append(h["numerical"])
        out["snap"].append(h["snap"])
        if want:
            out["qpos"].append(h["qpos"][:want])
        bar.update(k)
    bar.close()
    snaps = out.pop("snap")
    res = {f: np.concatenate(v) for f, v in out.items() if v}
    res["snap"] = jax.tree.map(lambda *x: np.concatenate(x), *snaps) if snaps else None
    res["compile_s"] = np.asarray(sum(repro.compile_s.values()) - compiled_before)
    res["run_s"] = np.asarray(time.perf_counter() - t0 - res["compile_s"])  # chunks run, results on the host
    return res


@dataclass
class Prepared:
    """One condition, ready to run: its policy, scene, spawns and start windows."""

    cfg: EvalConfig
    workdir: str
    data: str
    policy: Policy
    ds: Dataset
    scene: Scene
    wins: np.ndarray  # (n, WINDOW, 20): each env's start window
    used: list[str]  # the test demos the windows came from
    starts: np.ndarray  # (n,): each env's index into `used`
    pos: np.ndarray
    quat: np.ndarray

    @property
    def repro(self) -> BatchedReproduction:
        return reproduction_for(self.scene, self.policy, self.cfg.horizon)


def keypose_of(cfg: EvalConfig) -> tuple[float, float, float] | None:
    """The servo's distances for make_policy; None where they are the grounded loop's defaults (the
    thesis loop has no servo and refuses settings other than those)."""
    k = (cfg.keypose_far, cfg.keypose_near, cfg.keypose_arrive)
    return None if k == KEYPOSE_DEFAULT else k


def prepare(workdir: str, data: str, cfg: EvalConfig, hand: str | None = None) -> Prepared:
    summary_path = Path(workdir) / "summary.json"
    if not summary_path.exists():
        raise FileNotFoundError(f"{summary_path}: not a finished training workdir (python -m train)")
    if cfg.starts not in START_SETS:
        raise ValueError(f"starts must be one of {', '.join(START_SETS)}, got {cfg.starts!r}")
    key = f"{cfg.starts}_demos"
    start_names = json.loads(summary_path.read_text()).get(key)
    if not start_names:
        raise ValueError(
            f"{summary_path}: no {key} (a run trained before they were listed, or with none); "
            f"retrain it to start reproductions from them"
        )
    policy: Policy = load_policy(
        workdir,
        data,
        cfg.policy,
        cfg.event_threshold,
        cfg.temporal_ensemble,
        (cfg.latch_close, cfg.latch_release),
        keypose_of(cfg),
        cfg.keypose_imported,
    )
    if cfg.horizon <= 0:
        cfg = replace(cfg, horizon=auto_horizon(data))
    ds = Dataset(data)
    scene = eval_scene(ds.manifest.task, hand or ds.manifest.hand, cfg)
    wins, used = start_windows(data, start_names, policy.convention)
    pos, quat = spawns(scene, cfg)
    starts = np.arange(cfg.n) % len(wins)
    return Prepared(cfg, str(workdir), str(data), policy, ds, scene, wins[starts], used, starts, pos, quat)


def evaluate(
    workdir: str,
    data: str,
    cfg: EvalConfig,
    out: str | None = None,
    progress: bool = True,
    hand: str | None = None,
    cpu_reference: int = 0,
    render: int = 0,
    trajectories: int = 0,
) -> dict[str, Any]:
    """cpu_reference: also run the first k spawns in CPU MuJoCo (same policy code) and compare outcomes.
    render: MP4s of the first k envs (CPU MuJoCo replaying the MJX states) under `out`.
    trajectories: the first k envs' states per control step, with the recorded demo of the nearest
    spawn beside each, in `out`/trajectories.npz (a human demo vs a reproduction, the thesis' Fig 5.4)."""
    t0 = time.perf_counter()
    p = prepare(workdir, data, cfg, hand)
    keep = max(render, trajectories) if out else 0
    if resolve_backend(cfg.backend) == "cpu":
        from .cpu_backend import run_cpu

        r = run_cpu(
            p.scene,
            p.policy,
            policy_arrays(p.policy),
            p.pos,
            p.quat,
            p.wins,
            p.cfg.horizon,
            keep,
            progress,
            desc=f"reproduce {p.scene.task.name} (CPU MuJoCo)",
        )
    else:
        r = run_batches(
            p.repro,
            policy_arrays(p.policy),
            p.pos,
            p.quat,
            p.wins,
            cfg.batch,
            keep_qpos=keep,
            progress=progress,
            desc=f"reproduce {p.scene.task.name}",
        )
    return finish(p, r, time.perf_counter() - t0, out, cpu_reference, render, trajectories)


def evaluate_packed(
    workdir: str,
    data: str,
    cfgs: list[EvalConfig],
    outs: list[str | None],
    progress: bool = True,
    hand: str | None = None,
) -> list[dict[str, Any]]:
    """Several conditions of one trained run that differ only in their spawns (yaw range, seed) in one
    stream of chunks: a sweep with n below the batch fills each chunk instead of running a part-empty
    one per condition. Envs do not interact, so each condition gets the records it gets alone."""
    t0 = time.perf_counter()
    ps = [prepare(workdir, data, c, hand) for c in cfgs]
    repro = ps[0].repro
    if any(p.repro is not repro for p in ps) or len({c.batch for c in cfgs}) != 1:
        raise ValueError("evaluate_packed: the conditions must share one compiled program and batch")
    cat = lambda f: np.concatenate([getattr(p, f) for p in ps])  # noqa: E731
    r = run_batches(
        repro,
        policy_arrays(ps[0].policy),
        cat("pos"),
        cat("quat"),
        cat("wins"),
        cfgs[0].batch,
        progress=progress,
        desc=f"reproduce {ps[0].scene.task.name} x{len(ps)}",
    )
    total = sum(c.n for c in cfgs)
    res, at = [], 0
    for p, out in zip(ps, outs):
        n, share = p.cfg.n, p.cfg.n / total
        part = {k: v[at : at + n] for k, v in r.items() if k not in ("snap", "compile_s", "run_s")}
        part["snap"] = jax.tree.map(lambda x: x[at : at + n], r["snap"])  # noqa: B023
        part["compile_s"] = r["compile_s"] if at == 0 else np.asarray(0.0)  # the program, compiled once
        part["run_s"] = r["run_s"] * share  # the chunks' time, shared by env count
        at += n
        s = finish(p, part, (time.perf_counter() - t0) * share, out)  # its share of the wall time so far
        s["packed_with"] = len(ps)
        res.append(s)
    return res


def finish(
    p: Prepared,
    r: dict[str, Any],
    elapsed: float,
    out: str | None,
    cpu_reference: int = 0,
    render: int = 0,
    trajectories: int = 0,
) -> dict[str, Any]:
    """Per-env records and the summary of one condition's results (`elapsed`: seconds it took so far);
    written to `out`, the summary last."""
    t0 = time.perf_counter() - elapsed
    cfg, scene, policy, pos, quat, used, starts = p.cfg, p.scene, p.policy, p.pos, p.quat, p.used, p.starts
    compile_s, run_s = float(r["compile_s"]), float(r["run_s"])
    tq = time.perf_counter()
    radius = object_radius(scene)
    snaps = r["snaps"] if r.get("snaps") is not None else batch_snaps(r["snap"], cfg.n)
    quality = [snap_closure(scene, sn, radius=radius) for sn in snaps]
    quality_s = time.perf_counter() - tq
    records: list[dict[str, Any]] = []
    for i in range(cfg.n):
        gs, rs = int(r["grasp_step"][i]), int(r["release_step"][i])
        records.append(
            dict(
                env=i,
                spawn_x=float(pos[i, 0]),
                spawn_y=float(pos[i, 1]),
                spawn_yaw_deg=float(np.degrees(2 * np.arctan2(quat[i, 3], quat[i, 0]))),
                start_demo=used[starts[i]],
                grasp_step=gs,
                release_step=rs,
                position_error=float(r["position_error"][i]),
                tilt_deg=float(r["tilt_deg"][i]),
                grasp_contacts=quality[i][1],
                force_closure=quality[i][0].force_closure,
                epsilon=quality[i][0].epsilon,
                hull_volume=quality[i][0].volume,
                outcome=classify_outcome(
                    bool(r["success"][i]),
                    gs >= 0,
                    rs >= 0,
                    bool(r["touching_target"][i]),
                    bool(r["fell_off"][i]),
                    bool(r["numerical"][i]),
                ),
            )
        )
    seconds = time.perf_counter() - t0
    res = summarize(records)
    grasped = [q for q, rec in zip(quality, records) if rec["grasp_step"] >= 0]
    res["grasp_quality"] = dict(
        summarize_closures([q[0] for q in grasped]),
        mu=0.5,
        edges=4,
        torque_scale=round(1.0 / radius, 3),
        seconds=round(quality_s, 3),
    )
    res.update(
        task=scene.task.name,
        hand=scene.hand.name,
        workdir=p.workdir,
        data=p.data,
        config=asdict(cfg),
        start_demos=len(used),
        phase_start=policy.phase_start,
        convention=policy.convention,
        policy=policy.loop.name,
        # whether each net (reach, manip) had a keypose to servo to: a run trained before keyposes were
        # stored gets them from its training demos, where the dataset still holds them
        keypose_used=[
            bool(policy.loop.name == "grounded" and cfg.keypose_far > 0 and n.keypose is not None)
            for n in (policy.reach, policy.manip)
        ],
        model=policy.reach.model_cfg.kind,
        devices=jax.device_count(),
        backend=r.get("backend", jax.default_backend()),
        processes=jax.process_count(),
        seconds=round(seconds, 2),
        compile_s=round(compile_s, 2),
        run_s=round(run_s, 3),
        reproductions_per_s=round(len(records) / max(run_s, 1e-9), 2),
        env_steps_per_s=round(len(records) * cfg.horizon * scene.control_period_steps / max(run_s, 1e-9), 1),
    )
    if cpu_reference:
        res["cpu_reference"] = _cpu_reference(scene, policy, pos, quat, p.wins, records, cfg, cpu_reference)
    if out and jax.process_index() == 0:
        o = Path(out)
        o.mkdir(parents=True, exist_ok=True)
        if render:
            res["videos"] = render_envs(scene, r["qpos"][:render], o, [rec["outcome"] for rec in records])
        if trajectories:
            save_trajectories(o / "trajectories.npz", scene, p.ds, r["qpos"][:trajectories], pos, records)
        write_records(records, o / "records.parquet")
        tmp = o / ".summary.json.tmp"
        tmp.write_text(json.dumps(res, indent=1))
        tmp.replace(o / "summary.json")  # last: a summary on disk means the condition is complete
    res["records"] = records
    return res


def summarize(records: list[dict[str, Any]]) -> dict[str, Any]:
    """Success with its Wilson interval, the outcomes, and success per start demo: the envs of one start
    window mostly share their fate whatever their spawn (the loop runs in the object's and the target's
    frames: the main job's nets over 64 spawns gave one outcome to 14-16 of the 16 envs of 3 of its 4
    starts), so the starts, not the envs, are the sample size a comparison can trust."""
    n = len(records)
    n_ok = sum(r["outcome"] == "success" for r in records)
    lo, hi = wilson(n_ok, n)
    per: dict[str, list[int]] = {}
    for r in records:
        c = per.setdefault(r["start_demo"], [0, 0])
        c[0] += r["outcome"] == "success"
        c[1] += 1
    return dict(
        n=n,
        successes=n_ok,
        success_rate=round(n_ok / max(1, n), 4),
        wilson95=[round(lo, 4), round(hi, 4)],
        outcomes=dict(Counter(r["outcome"] for r in records)),
        by_start=per,
        starts_succeeding=sum(ok > 0 for ok, _ in per.values()),
    )


def write_records(records: list[dict[str, Any]], path: Path) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    tmp = path.with_name("." + path.name + ".tmp")
    pq.write_table(pa.Table.from_pylist(records), tmp)
    tmp.replace(path)


def save_trajectories(
    path: Path, scene: Scene, ds: Dataset, qpos: np.ndarray, pos: np.ndarray, records: list[dict[str, Any]]
) -> None:
    demos = [ds.load(i) for i in range(len(ds))]
    starts = np.stack([d.object_pos[0] for d in demos])
    k = len(qpos)
    near = [int(np.argmin(np.linalg.norm(starts[:, :2] - pos[i, :2], axis=1))) for i in range(k)]
    length = max(len(demos[j]) for j in near) if k else 0
    d_hand = np.full((k, length, 3), np.nan)
    d_obj = np.full((k, length, 3), np.nan)
    for i, j in enumerate(near):
        n = len(demos[j])
        d_hand[i, :n], d_obj[i, :n] = demos[j].hand_pos, demos[j].object_pos
    tmp = path.with_name(".trajectories.tmp.npz")
    np.savez_compressed(
        tmp,
        qpos=qpos,
        hand_qpos=int(scene.hand_qpos[0]),
        object_qpos=np.asarray(scene.object_qpos),
        spawn=pos[:k],
        outcome=np.array([r["outcome"] for r in records[:k]]),
        demo=np.array([ds.names()[j] for j in near]),
        demo_hand_pos=d_hand,
        demo_object_pos=d_obj,
        control_period=scene.config.control_period,
    )
    tmp.replace(path)


def render_envs(scene: Scene, qpos: np.ndarray, out: Path, outcomes: list[str]) -> list[str]:
    """CPU MuJoCo replays the states MJX reached, one frame per control step, into env_<i>.mp4."""
    import mujoco

    from mjx_scenes.render import Mp4Writer

    m, d = scene.model, mujoco.MjData(scene.model)
    paths = []
    for i, traj in enumerate(qpos):
        p = out / f"env_{i:04d}_{outcomes[i]}.mp4"
        w = Mp4Writer(m, d, p, fps=int(round(1.0 / scene.config.control_period)))
        for q in traj:
            d.qpos[:] = q
            mujoco.mj_forward(m, d)
            w.frame()
        w.close()
        paths.append(str(p))
    return paths


def _cpu_reference(scene, policy: Policy, pos, quat, wins, records, cfg: EvalConfig, k: int) -> dict[str, Any]:
    from mjx_scenes.cpu_sim import CpuSim

    from .reproduce import cpu_policy_step, cpu_reproduction

    sim = CpuSim(scene)
    act, arrays = cpu_policy_step(policy), policy_arrays(policy)
    t0 = time.perf_counter()
    cpu, steps = [], []
    for i in range(min(k, len(records))):
        r = cpu_reproduction(
            sim, policy, pos[i].astype(float), quat[i].astype(float), wins[i], cfg.horizon, act, arrays
        )
        g = r["goal"]
        cpu.append(
            classify_outcome(
                bool(g.success),
                r["grasp_step"] >= 0,
                r["release_step"] >= 0,
                bool(g.touching_target),
                bool(g.fell_off),
                r["numerical"],
            )
        )
        steps.append(r["grasp_step"])
    n = len(cpu)
    agree = sum(c == rec["outcome"] for c, rec in zip(cpu, records))
    grasp_agree = sum(
        (a < 0) == (rec["grasp_step"] < 0) and abs(a - rec["grasp_step"]) <= 1 for a, rec in zip(steps, records)
    )
    ok = sum(c == "success" for c in cpu)
    lo, hi = wilson(ok, n)
    return dict(
        n=n,
        outcomes=cpu,
        grasp_steps=steps,
        agreement=round(agree / max(1, n), 4),
        grasp_step_agreement=round(grasp_agree / max(1, n), 4),
        success_rate=round(ok / max(1, n), 4),
        wilson95=[round(lo, 4), round(hi, 4)],
        seconds=round(time.perf_counter() - t0, 2),
        reproductions_per_s=round(n / max(time.perf_counter() - t0, 1e-9), 3),
    )
