"""Exporters of our dataset format. `thesis`: back to reachN.txt / manipN.txt (§1), exactly; `hdf5`: robomimic
0.3's layout; `lerobot`: LeRobot v3.0's layout. The last two are checked with the peers' own tools by
`make interop` (benchmarks/interop.py), not only by their loaders."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from .dataset import PHASE_MANIP, Dataset, Demo
from .iteration import DELTA_P, N_CHANNELS, N_FEATURES, QUAT, iteration, to_unity
from .thesis_format import write_thesis_file


def thesis_rows(demo: Demo, unity_frames: dict[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    """(reach rows with the leading zero row, manip rows) as the thesis wrote them (21 values)."""
    frames = {k: np.asarray(v, dtype=float) for k, v in (unity_frames or {}).items()}
    rows = np.concatenate([to_unity(iteration(demo, "thesis", frames)), demo.flag[:, None].astype(float)], axis=1)
    manip = demo.phase == PHASE_MANIP
    return np.concatenate([np.zeros((1, rows.shape[1])), rows[~manip]]), rows[manip]


def export_thesis(dataset: str | Path, out: str | Path) -> dict[str, Any]:
    """Write every demo of `dataset` as a thesis reach/manip pair into the folder `out`."""
    ds = Dataset(dataset)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    frames = ds.manifest.provenance.get("unity_frames", {})
    written = []
    for entry in ds.manifest.demos:
        demo = ds.load(entry["name"])
        number = demo.info.get("source_number", len(written) + 1)
        reach, manip = thesis_rows(demo, frames)
        write_thesis_file(out / f"reach{number}.txt", reach)
        write_thesis_file(out / f"manip{number}.txt", manip)
        written.append(number)
    return dict(dataset=str(dataset), out=str(out), format="thesis", demos=len(written))


def _split(n: int, seed: int, valid_fraction: float) -> np.ndarray:
    """Boolean validation mask over n demos (the thesis held out 20 of 200)."""
    rng = np.random.default_rng(seed)
    valid = np.zeros(n, dtype=bool)
    valid[rng.permutation(n)[: int(round(valid_fraction * n))]] = True
    return valid


def _obs(demo: Demo, frames: dict[str, Any]) -> dict[str, np.ndarray]:
    """Per-row observations, each (T, D) as robomimic's low-dim keys are (phase too: (T, 1))."""
    it = iteration(demo, "thesis", {k: np.asarray(v) for k, v in frames.items()})
    return dict(
        channels=demo.channels.astype(np.float32),
        delta_p=it[:, DELTA_P].astype(np.float32),
        rel_quat=it[:, QUAT].astype(np.float32),
        iteration=it.astype(np.float32),
        iteration_object_frame=iteration(demo, "object").astype(np.float32),
        hand_pos=demo.hand_pos.astype(np.float32),
        hand_quat=demo.hand_quat.astype(np.float32),
        object_pos=demo.object_pos.astype(np.float32),
        object_quat=demo.object_quat.astype(np.float32),
        phase=demo.phase.astype(np.int64)[:, None],
    )


def _next(it: np.ndarray) -> np.ndarray:
    """Actions = the next iteration (the thesis' prediction target); the last row repeats itself."""
    return np.concatenate([it[1:], it[-1:]], axis=0)


# robomimic.envs.env_base.EnvType: ROBOSUITE_TYPE = 1, GYM_TYPE = 2, IG_MOMART_TYPE = 3. Ours is no
# robosuite or iGibson env; GYM_TYPE is what robomimic files of other simulators carry.
ROBOMIMIC_GYM_TYPE = 2


def action_scaler(actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(offset, scale) per dimension mapping [min, max] onto [-1, 1] (robomimic rejects other bounds);
    a constant dimension gets scale 1. raw = normalised * scale + offset."""
    lo, hi = actions.min(0).astype(np.float64), actions.max(0).astype(np.float64)
    scale = (hi - lo) / 2
    return (hi + lo) / 2, np.where(scale > 0, scale, 1.0)


def _write_action_stats(f: Any, raw: np.ndarray, offset: np.ndarray, scale: np.ndarray, normalized: bool) -> None:
    """Top-level `action_stats` group (robomimic reads only data/ and mask/): raw statistics and the scaler."""
    g = f.create_group("action_stats")
    for k, v in dict(
        min=raw.min(0), max=raw.max(0), mean=raw.mean(0), std=raw.std(0), offset=offset, scale=scale
    ).items():
        g.create_dataset(k, data=np.asarray(v, dtype=np.float64))
    g.attrs["normalized"] = normalized
    g.attrs["formula"] = "raw = actions * scale + offset" if normalized else "actions are raw"


def _env_args(ds: Dataset) -> str:
    """robomimic env meta: env_name, type (an EnvType integer), env_kwargs (our scene's arguments)."""
    import json

    m = ds.manifest
    return json.dumps(
        dict(
            env_name=m.task,
            type=ROBOMIMIC_GYM_TYPE,
            env_kwargs=dict(
                task=m.task,
                hand=m.hand,
                haptic=m.haptic,
                sample_period=m.sample_period,
                frame=m.frame,
                simulator="mujoco_glovegrasp",
            ),
        )
    )


def _write_demo(g: Any, obs: dict[str, np.ndarray], actions: np.ndarray) -> None:
    """One robomimic trajectory: obs/next_obs keys, actions, zero rewards, dones on the last row."""
    for k, v in obs.items():
        g.create_dataset(f"obs/{k}", data=v)
        g.create_dataset(f"next_obs/{k}", data=_next(v))
    g.create_dataset("actions", data=actions.astype(np.float32))
    g.create_dataset("rewards", data=np.zeros(len(actions), dtype=np.float32))
    dones = np.zeros(len(actions), dtype=np.int64)
    dones[-1] = 1
    g.create_dataset("dones", data=dones)
    g.attrs["num_samples"] = len(actions)


def export_hdf5(
    dataset: str | Path, out: str | Path, seed: int = 0, valid_fraction: float = 0.1, normalize_actions: bool = True
) -> dict[str, Any]:
    """robomimic layout: data/demo_N/{obs/<key>, next_obs/<key>, actions, rewards, dones}, mask/{train, valid},
    env meta in data.attrs["env_args"] (type = EnvType.GYM_TYPE), action_stats/{min, max, mean, std, offset, scale}.

    Actions are the next iteration (13 channels 0..1000, position step in metres, quaternion). By default
    they are min-max normalised per dimension to [-1, 1] over the whole file, because robomimic's tools
    (get_dataset_info, its policies' tanh heads) require that; `raw = actions * scale + offset` with the
    scaler in `action_stats`. `normalize_actions=False` keeps raw units (get_dataset_info then refuses)."""
    import h5py

    ds = Dataset(dataset)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    frames = ds.manifest.provenance.get("unity_frames", {})
    demos = [ds.load(i) for i in range(len(ds))]
    obs = [_obs(d, frames) for d in demos]
    raw = [_next(o["iteration"]).astype(np.float64) for o in obs]
    offset, scale = action_scaler(np.concatenate(raw))
    if not normalize_actions:
        offset, scale = np.zeros_like(offset), np.ones_like(scale)
    valid = _split(len(ds), seed, valid_fraction)
    names = [f"demo_{i}" for i in range(len(ds))]
    tmp = out.with_name(f".{out.name}.tmp")
    with h5py.File(tmp, "w") as f:
        data = f.create_group("data")
        for i, entry in enumerate(ds.manifest.demos):
            g = data.create_group(names[i])
            _write_demo(g, obs[i], np.clip((raw[i] - offset) / scale, -1.0, 1.0) if normalize_actions else raw[i])
            g.attrs["source_demo"] = entry["name"]
            g.attrs["grasp_row"] = demos[i].grasp_row
        total = sum(len(r) for r in raw)
        data.attrs["total"] = total
        data.attrs["env_args"] = _env_args(ds)
        _write_action_stats(f, np.concatenate(raw), offset, scale, normalize_actions)
        mask = f.create_group("mask")
        mask.create_dataset("train", data=np.array([n for n, v in zip(names, valid) if not v], dtype="S"))
        mask.create_dataset("valid", data=np.array([n for n, v in zip(names, valid) if v], dtype="S"))
    tmp.replace(out)
    return dict(
        dataset=str(dataset),
        out=str(out),
        format="hdf5",
        demos=len(names),
        samples=total,
        normalized_actions=normalize_actions,
    )


# LeRobot v3.0 as lerobot 0.7.1's own writer lays it out (LeRobotDatasetMetadata.save_episode, write_tasks,
# compute_stats). The quantiles are exact here (np.quantile); lerobot's writer approximates them by histogram.
LEROBOT_QUANTILES = (0.01, 0.10, 0.50, 0.90, 0.99)
LEROBOT_STATE_NAMES = [f"channel_{k}" for k in range(N_CHANNELS)] + ["dp_x", "dp_y", "dp_z", "q_w", "q_x", "q_y", "q_z"]


def feature_stats(values: np.ndarray) -> dict[str, list]:
    """min, max, mean, std, count and q01..q99 of one feature over its rows (quantile normalisers read q01/q99)."""
    v = np.asarray(values, dtype=np.float64).reshape(len(values), -1)
    stats = dict(
        min=v.min(0).tolist(),
        max=v.max(0).tolist(),
        mean=v.mean(0).tolist(),
        std=v.std(0).tolist(),
        count=[int(len(v))],
    )
    for q in LEROBOT_QUANTILES:
        stats[f"q{int(round(q * 100)):02d}"] = np.quantile(v, q, axis=0).tolist()
    return stats


def _lerobot_frames(ds: Dataset, order: list[int], fps: int) -> dict[str, np.ndarray]:
    """Every frame column, episodes in `order` (episode k = source demo order[k])."""
    frames = ds.manifest.provenance.get("unity_frames", {})
    its = [_obs(ds.load(i), frames)["iteration"] for i in order]
    n = [len(it) for it in its]
    return {
        "observation.state": np.concatenate(its).astype(np.float32),
        "action": np.concatenate([_next(it) for it in its]).astype(np.float32),
        "timestamp": np.concatenate([np.arange(k, dtype=np.float32) / fps for k in n]),
        "frame_index": np.concatenate([np.arange(k) for k in n]).astype(np.int64),
        "episode_index": np.repeat(np.arange(len(n)), n).astype(np.int64),
        "index": np.arange(sum(n), dtype=np.int64),
        "task_index": np.zeros(sum(n), dtype=np.int64),
    }


def _lerobot_episodes(cols: dict[str, np.ndarray], task_text: str) -> list[dict[str, Any]]:
    """meta/episodes rows with the columns lerobot's writer puts there (dataset_tools needs the
    meta/episodes/* and data/* indices), per-episode stats/<feature>/<stat> included."""
    ends = np.flatnonzero(np.diff(np.append(cols["episode_index"], -1))) + 1
    rows, start = [], 0
    for e, end in enumerate(ends):
        row = dict(
            episode_index=e,
            tasks=[task_text],
            length=int(end - start),
            **{"data/chunk_index": 0, "data/file_index": 0},
            dataset_from_index=int(start),
            dataset_to_index=int(end),
        )
        for k, v in cols.items():
            row.update({f"stats/{k}/{s}": x for s, x in feature_stats(v[start:end]).items()})
        rows.append({**row, "meta/episodes/chunk_index": 0, "meta/episodes/file_index": 0})
        start = end
    return rows


def _tasks_table(tasks: list[str]) -> Any:
    """meta/tasks.parquet as pandas writes `DataFrame({"task_index": ...}, index=pd.Index(tasks, name="task"))`:
    LeRobot reads the task text from the pandas index, so the schema names `task` as the index column."""
    import json

    import pyarrow as pa

    meta = dict(
        index_columns=["task"],
        column_indexes=[
            dict(
                name=None, field_name=None, pandas_type="unicode", numpy_type="object", metadata=dict(encoding="UTF-8")
            )
        ],
        columns=[
            dict(name="task_index", field_name="task_index", pandas_type="int64", numpy_type="int64", metadata=None),
            dict(name="task", field_name="task", pandas_type="unicode", numpy_type="object", metadata=None),
        ],
        attributes={},
        creator=dict(library="pyarrow", version=pa.__version__),
        pandas_version="2.2.3",
    )
    table = pa.table({"task_index": pa.array(range(len(tasks)), pa.int64()), "task": pa.array(tasks, pa.string())})
    return table.replace_schema_metadata({b"pandas": json.dumps(meta).encode()})


def _lerobot_info(ds: Dataset, cols: dict[str, np.ndarray], fps: int, n_train: int) -> dict[str, Any]:
    """meta/info.json with only DatasetInfo's fields; the held-out demos are the `test` split at the end."""
    vec = dict(dtype="float32", shape=[N_FEATURES], names=LEROBOT_STATE_NAMES)
    scalar = {
        k: dict(dtype=str(cols[k].dtype), shape=[1], names=None)
        for k in ("timestamp", "frame_index", "episode_index", "index", "task_index")
    }
    splits = dict(train=f"0:{n_train}")
    if n_train < len(ds):
        splits["test"] = f"{n_train}:{len(ds)}"
    return dict(
        codebase_version="v3.0",
        fps=fps,
        features={"observation.state": vec, "action": vec, **scalar},
        total_episodes=len(ds),
        total_frames=len(cols["index"]),
        total_tasks=1,
        chunks_size=1000,
        data_files_size_in_mb=100,
        video_files_size_in_mb=200,
        data_path="data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet",
        video_path=None,
        robot_type=f"glovegrasp_{ds.manifest.hand}_hand",
        splits=splits,
    )


def _frames_table(cols: dict[str, np.ndarray]) -> Any:
    """The data parquet: vectors as fixed-size lists (the HF `List(length=20)` feature)."""
    import pyarrow as pa

    return pa.table(
        {
            k: pa.FixedSizeListArray.from_arrays(pa.array(v.ravel()), v.shape[1]) if v.ndim == 2 else pa.array(v)
            for k, v in cols.items()
        }
    )


def export_lerobot(dataset: str | Path, out: str | Path, seed: int = 0, valid_fraction: float = 0.1) -> dict[str, Any]:
    """LeRobot v3.0 layout: data/chunk-000/file-000.parquet, meta/{info.json, tasks.parquet, stats.json,
    episodes/chunk-000/file-000.parquet}; fps 5, observation.state [20] = the iteration, action [20] = the next.

    Episodes are ordered training demos first, then the seeded held-out demos (the same ones as the hdf5
    `valid` mask for the same seed), so info.json's `splits` can say {"train": "0:k", "test": "k:n"};
    meta/glovegrasp.json maps each episode to its source demo (LeRobot ignores the file)."""
    import json

    import pyarrow as pa
    import pyarrow.parquet as pq

    ds = Dataset(dataset)
    out = Path(out)
    fps = int(round(1.0 / ds.manifest.sample_period))
    task_text = f"{ds.manifest.task}: grasp the object and bring it to its target"
    valid = _split(len(ds), seed, valid_fraction)
    order = [int(i) for i in np.flatnonzero(~valid)] + [int(i) for i in np.flatnonzero(valid)]
    cols = _lerobot_frames(ds, order, fps)
    (out / "data" / "chunk-000").mkdir(parents=True, exist_ok=True)
    (out / "meta" / "episodes" / "chunk-000").mkdir(parents=True, exist_ok=True)
    pq.write_table(_frames_table(cols), out / "data" / "chunk-000" / "file-000.parquet")
    pq.write_table(
        pa.Table.from_pylist(_lerobot_episodes(cols, task_text)),
        out / "meta" / "episodes" / "chunk-000" / "file-000.parquet",
    )
    pq.write_table(_tasks_table([task_text]), out / "meta" / "tasks.parquet")
    info = _lerobot_info(ds, cols, fps, int((~valid).sum()))
    (out / "meta" / "info.json").write_text(json.dumps(info, indent=2))
    (out / "meta" / "stats.json").write_text(json.dumps({k: feature_stats(v) for k, v in cols.items()}))
    source = [ds.manifest.demos[i]["name"] for i in order]
    (out / "meta" / "glovegrasp.json").write_text(
        json.dumps(dict(dataset=str(dataset), seed=seed, splits=info["splits"], source_demos=source))
    )
    return dict(
        dataset=str(dataset),
        out=str(out),
        format="lerobot",
        demos=len(ds),
        frames=len(cols["index"]),
        splits=info["splits"],
    )
