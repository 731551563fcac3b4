"""Exporters of our dataset format. `thesis`: back to reachN.txt / manipN.txt (§1), exactly."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from .dataset import PHASE_MANIP, Dataset, Demo
from .iteration import iteration, to_unity
from .thesis_format import write_thesis_file


def thesis_rows(demo: Demo, unity_frames: dict[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    """(reach rows with the leading zero row, manip rows) as the thesis wrote them (21 values)."""
    frames = {k: np.asarray(v, dtype=float) for k, v in (unity_frames or {}).items()}
    rows = np.concatenate([to_unity(iteration(demo, "thesis", frames)), demo.flag[:, None].astype(float)], axis=1)
    manip = demo.phase == PHASE_MANIP
    return np.concatenate([np.zeros((1, 21)), rows[~manip]]), rows[manip]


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
    it = iteration(demo, "thesis", {k: np.asarray(v) for k, v in frames.items()})
    return dict(channels=demo.channels.astype(np.float32), delta_p=it[:, 13:16].astype(np.float32),
                rel_quat=it[:, 16:20].astype(np.float32), iteration=it.astype(np.float32),
                iteration_object_frame=iteration(demo, "object").astype(np.float32),
                hand_pos=demo.hand_pos.astype(np.float32), hand_quat=demo.hand_quat.astype(np.float32),
                object_pos=demo.object_pos.astype(np.float32), object_quat=demo.object_quat.astype(np.float32),
                phase=demo.phase.astype(np.int64))


def _next(it: np.ndarray) -> np.ndarray:
    """Actions = the next iteration (the thesis' prediction target); the last row repeats itself."""
    return np.concatenate([it[1:], it[-1:]], axis=0)


def export_hdf5(dataset: str | Path, out: str | Path, seed: int = 0, valid_fraction: float = 0.1) -> dict[str, Any]:
    """robomimic layout: data/demo_N/{obs/<key>, actions, rewards, dones}, mask/{train, valid}, env meta in attrs."""
    import json

    import h5py

    ds = Dataset(dataset)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    frames = ds.manifest.provenance.get("unity_frames", {})
    valid = _split(len(ds), seed, valid_fraction)
    tmp = out.with_name(f".{out.name}.tmp")
    total = 0
    with h5py.File(tmp, "w") as f:
        data = f.create_group("data")
        names = []
        for i, entry in enumerate(ds.manifest.demos):
            demo = ds.load(i)
            g = data.create_group(f"demo_{i}")
            obs = _obs(demo, frames)
            for k, v in obs.items():
                g.create_dataset(f"obs/{k}", data=v)
                g.create_dataset(f"next_obs/{k}", data=_next(v))
            g.create_dataset("actions", data=_next(obs["iteration"]))
            g.create_dataset("rewards", data=np.zeros(len(demo), dtype=np.float32))
            dones = np.zeros(len(demo), dtype=np.int64)
            dones[-1] = 1
            g.create_dataset("dones", data=dones)
            g.attrs["num_samples"] = len(demo)
            g.attrs["source_demo"] = entry["name"]
            g.attrs["grasp_row"] = demo.grasp_row
            names.append(f"demo_{i}")
            total += len(demo)
        data.attrs["total"] = total
        data.attrs["env_args"] = json.dumps(dict(env_name=ds.manifest.task, type="mujoco_glovegrasp",
                                                 env_kwargs=dict(task=ds.manifest.task, hand=ds.manifest.hand,
                                                                 haptic=ds.manifest.haptic,
                                                                 sample_period=ds.manifest.sample_period,
                                                                 frame=ds.manifest.frame)))
        mask = f.create_group("mask")
        mask.create_dataset("train", data=np.array([n for n, v in zip(names, valid) if not v], dtype="S"))
        mask.create_dataset("valid", data=np.array([n for n, v in zip(names, valid) if v], dtype="S"))
    tmp.replace(out)
    return dict(dataset=str(dataset), out=str(out), format="hdf5", demos=len(names), samples=total)


def export_lerobot(dataset: str | Path, out: str | Path, seed: int = 0, valid_fraction: float = 0.1) -> dict[str, Any]:
    """LeRobot v3.0 layout: data/chunk-000/file-000.parquet, meta/{info.json, tasks.parquet, stats.json,
    episodes/chunk-000/file-000.parquet}; fps 5, observation.state [20] = the iteration, action [20] = the next."""
    import json

    import pyarrow as pa
    import pyarrow.parquet as pq

    ds = Dataset(dataset)
    out = Path(out)
    frames = ds.manifest.provenance.get("unity_frames", {})
    fps = int(round(1.0 / ds.manifest.sample_period))
    task_text = f"{ds.manifest.task}: grasp the object and bring it to its target"
    states, actions, ep_idx, frame_idx, ts, episodes = [], [], [], [], [], []
    start = 0
    for i in range(len(ds)):
        it = _obs(ds.load(i), frames)["iteration"]
        n = len(it)
        states.append(it)
        actions.append(_next(it))
        ep_idx.append(np.full(n, i))
        frame_idx.append(np.arange(n))
        ts.append(np.arange(n, dtype=np.float32) / fps)
        episodes.append(dict(episode_index=i, length=n, dataset_from_index=start, dataset_to_index=start + n,
                             tasks=[task_text], **{"data/chunk_index": 0, "data/file_index": 0}))
        start += n
    state = np.concatenate(states).astype(np.float32)
    action = np.concatenate(actions).astype(np.float32)
    total = len(state)
    (out / "data" / "chunk-000").mkdir(parents=True, exist_ok=True)
    (out / "meta" / "episodes" / "chunk-000").mkdir(parents=True, exist_ok=True)
    table = pa.table({
        "observation.state": pa.FixedSizeListArray.from_arrays(pa.array(state.ravel()), 20),
        "action": pa.FixedSizeListArray.from_arrays(pa.array(action.ravel()), 20),
        "timestamp": pa.array(np.concatenate(ts)), "frame_index": pa.array(np.concatenate(frame_idx)),
        "episode_index": pa.array(np.concatenate(ep_idx)), "index": pa.array(np.arange(total)),
        "task_index": pa.array(np.zeros(total, dtype=np.int64)),
    })
    pq.write_table(table, out / "data" / "chunk-000" / "file-000.parquet")
    pq.write_table(pa.Table.from_pylist(episodes), out / "meta" / "episodes" / "chunk-000" / "file-000.parquet")
    pq.write_table(pa.table({"task_index": [0], "task": [task_text]}), out / "meta" / "tasks.parquet")
    names = [f"channel_{k}" for k in range(13)] + ["dp_x", "dp_y", "dp_z", "q_w", "q_x", "q_y", "q_z"]
    valid = _split(len(ds), seed, valid_fraction)
    info = dict(codebase_version="v3.0", robot_type=f"glovegrasp_{ds.manifest.hand}_hand", total_episodes=len(ds),
                total_frames=total, total_tasks=1, chunks_size=1000, data_files_size_in_mb=100, fps=fps,
                splits=dict(train=f"0:{len(ds)}"),
                held_out_episodes=[int(i) for i in np.flatnonzero(valid)],  # our seeded train/valid split
                data_path="data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet", video_path=None,
                features={
                    "observation.state": dict(dtype="float32", shape=[20], names=names),
                    "action": dict(dtype="float32", shape=[20], names=names),
                    "timestamp": dict(dtype="float32", shape=[1], names=None),
                    "frame_index": dict(dtype="int64", shape=[1], names=None),
                    "episode_index": dict(dtype="int64", shape=[1], names=None),
                    "index": dict(dtype="int64", shape=[1], names=None),
                    "task_index": dict(dtype="int64", shape=[1], names=None),
                })
    (out / "meta" / "info.json").write_text(json.dumps(info, indent=2))
    stats = {k: dict(min=v.min(0).tolist(), max=v.max(0).tolist(), mean=v.mean(0).tolist(), std=v.std(0).tolist(),
                     count=[int(len(v))]) for k, v in (("observation.state", state), ("action", action))}
    (out / "meta" / "stats.json").write_text(json.dumps(stats))
    return dict(dataset=str(dataset), out=str(out), format="lerobot", demos=len(ds), frames=total)
