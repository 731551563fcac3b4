"""Exporter layouts, read back with h5py / pyarrow against what robomimic 0.3.0 and lerobot 0.7.1's own tools
read (their writer's columns, get_dataset_info's action bounds, LeRobot's task index). The tools themselves
run in `make interop` (benchmarks/interop.py); these tests need neither installed."""

import json

import h5py
import numpy as np
import pyarrow.parquet as pq
import pytest

from record.dataset import Dataset
from record.export import LEROBOT_QUANTILES, ROBOMIMIC_GYM_TYPE, _split, export_hdf5, export_lerobot, feature_stats
from record.import_thesis import import_thesis
from record.iteration import iteration

from .paths import thesis_demos


@pytest.fixture(scope="module")
def small_dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("exp")
    src = root / "src"
    src.mkdir()
    for n in range(1, 21):
        for kind in ("reach", "manip"):
            (src / f"{kind}{n}.txt").write_bytes((thesis_demos() / "mugPlace" / f"{kind}{n}.txt").read_bytes())
    import_thesis(src, root / "ds", "mug_base", haptic=True, progress=False)
    return root / "ds"


def test_robomimic_hdf5_layout(small_dataset, tmp_path):
    out = tmp_path / "mug.hdf5"
    s = export_hdf5(small_dataset, out, seed=3)
    ds = Dataset(small_dataset)
    with h5py.File(out, "r") as f:
        demos = sorted(f["data"].keys(), key=lambda k: int(k.split("_")[1]))
        assert demos == [f"demo_{i}" for i in range(20)]
        env = json.loads(f["data"].attrs["env_args"])
        assert env["env_name"] == "mug_base" and env["env_kwargs"]["haptic"] is True
        assert env["type"] == ROBOMIMIC_GYM_TYPE == 2  # robomimic's EnvType is an integer
        offset, scale = f["action_stats/offset"][:], f["action_stats/scale"][:]
        total = 0
        for name in demos:
            g = f["data"][name]
            n = g.attrs["num_samples"]
            total += n
            assert g["actions"].shape == (n, 20) and g["obs/iteration"].shape == (n, 20)
            assert g["obs/channels"].shape == (n, 13) and g["dones"][-1] == 1 and g["dones"][:-1].sum() == 0
            assert g["obs/phase"].shape == g["next_obs/phase"].shape == (n, 1)  # robomimic wants (T, D)
            assert -1.0 <= g["actions"][:].min() and g["actions"][:].max() <= 1.0  # get_dataset_info's bounds
            raw = g["actions"][:] * scale + offset  # the scaler in the file gives the units back
            assert (np.abs(raw[:-1] - g["obs/iteration"][1:]) <= 1e-6 * scale + 1e-6).all()  # the next iteration
        assert f["data"].attrs["total"] == total == s["samples"]
        everything = np.concatenate([f["data"][d]["actions"][:] for d in demos])
        varying = f["action_stats/max"][:] > f["action_stats/min"][:]
        np.testing.assert_allclose(everything.min(0)[varying], -1)  # each varying dimension spans [-1, 1]
        np.testing.assert_allclose(everything.max(0)[varying], 1)
        np.testing.assert_allclose(f["action_stats/max"][:], f["action_stats/offset"][:] + scale, rtol=1e-9)
        train = {x.decode() for x in f["mask/train"][:]}
        valid = {x.decode() for x in f["mask/valid"][:]}
        assert len(valid) == 2 and not train & valid and train | valid == set(demos)
        frames = ds.manifest.provenance["unity_frames"]
        np.testing.assert_allclose(
            f["data/demo_4/obs/iteration"][:],
            iteration(ds.load(4), "thesis", {k: np.array(v) for k, v in frames.items()}),
            rtol=1e-6,
            atol=1e-6,
        )


def test_lerobot_v3_layout(small_dataset, tmp_path):
    out = tmp_path / "lr"
    s = export_lerobot(small_dataset, out)
    info = json.loads((out / "meta" / "info.json").read_text())
    assert info["codebase_version"] == "v3.0" and info["fps"] == 5 and info["total_episodes"] == 20
    assert info["features"]["observation.state"]["shape"] == [20] and info["features"]["action"]["shape"] == [20]
    path = out / info["data_path"].format(chunk_index=0, file_index=0)
    t = pq.read_table(path)
    assert {"observation.state", "action", "timestamp", "frame_index", "episode_index", "index", "task_index"} <= set(
        t.column_names
    )
    assert t.num_rows == info["total_frames"] == s["frames"]
    eps = pq.read_table(out / "meta" / "episodes" / "chunk-000" / "file-000.parquet").to_pylist()
    assert [e["episode_index"] for e in eps] == list(range(20))
    state = np.array(t.column("observation.state").to_pylist(), dtype=np.float32)
    e = eps[7]
    rows = state[e["dataset_from_index"] : e["dataset_to_index"]]
    assert len(rows) == e["length"]
    assert (np.array(t.column("episode_index").to_pylist())[e["dataset_from_index"] : e["dataset_to_index"]] == 7).all()
    action = np.array(t.column("action").to_pylist(), dtype=np.float32)
    np.testing.assert_array_equal(action[e["dataset_from_index"] : e["dataset_to_index"] - 1], rows[1:])
    tasks = pq.read_table(out / "meta" / "tasks.parquet").to_pylist()
    assert tasks[0]["task_index"] == 0 and "mug_base" in tasks[0]["task"]
    stats = json.loads((out / "meta" / "stats.json").read_text())
    assert len(stats["observation.state"]["mean"]) == 20


def test_hdf5_raw_actions_option(small_dataset, tmp_path):
    out = tmp_path / "raw.hdf5"
    assert export_hdf5(small_dataset, out, normalize_actions=False)["normalized_actions"] is False
    with h5py.File(out, "r") as f:
        np.testing.assert_array_equal(f["data/demo_3/actions"][:-1], f["data/demo_3/obs/iteration"][1:])
        assert f["data/demo_3/actions"][:].max() > 100  # glove units: what get_dataset_info refuses
        assert not f["action_stats"].attrs["normalized"]


# lerobot 0.7.1's DatasetInfo fields (anything else draws "Unknown fields in DatasetInfo")
DATASET_INFO_FIELDS = {
    "codebase_version",
    "fps",
    "features",
    "total_episodes",
    "total_frames",
    "total_tasks",
    "chunks_size",
    "data_files_size_in_mb",
    "video_files_size_in_mb",
    "data_path",
    "video_path",
    "storage_format",
    "robot_type",
    "splits",
    "tools",
}
STAT_NAMES = {"min", "max", "mean", "std", "count"} | {f"q{int(round(q * 100)):02d}" for q in LEROBOT_QUANTILES}


def tasks_as_lerobot_reads(path) -> dict[str, int]:
    """task text -> task_index the way LeRobot gets it: `pd.read_parquet(...)` restores the index column the
    pandas metadata names, and LeRobot takes the task text from that index (here with pyarrow alone)."""
    t = pq.read_table(path)
    (index_col,) = t.schema.pandas_metadata["index_columns"]  # a RangeIndex here made the task '0'
    return dict(zip(t.column(index_col).to_pylist(), t.column("task_index").to_pylist()))


def test_lerobot_tasks_read_by_index(small_dataset, tmp_path):
    out = tmp_path / "lr"
    export_lerobot(small_dataset, out)
    assert tasks_as_lerobot_reads(out / "meta" / "tasks.parquet") == {
        "mug_base: grasp the object and bring it to its target": 0
    }


def test_lerobot_meta_as_its_writer(small_dataset, tmp_path):
    out = tmp_path / "lr"
    s = export_lerobot(small_dataset, out, seed=3)
    info = json.loads((out / "meta" / "info.json").read_text())
    assert set(info) <= DATASET_INFO_FIELDS
    assert info["splits"] == s["splits"] == {"train": "0:18", "test": "18:20"}
    eps = pq.read_table(out / "meta" / "episodes" / "chunk-000" / "file-000.parquet")
    needed = {
        "episode_index",
        "tasks",
        "length",
        "data/chunk_index",
        "data/file_index",
        "dataset_from_index",
        "dataset_to_index",
        "meta/episodes/chunk_index",
        "meta/episodes/file_index",
    }
    needed |= {f"stats/{k}/{x}" for k in info["features"] for x in STAT_NAMES}  # what dataset_tools copies
    assert needed <= set(eps.column_names)
    stats = json.loads((out / "meta" / "stats.json").read_text())
    assert set(stats) == set(info["features"]) and all(set(v) == STAT_NAMES for v in stats.values())
    data = pq.read_table(out / info["data_path"].format(chunk_index=0, file_index=0))
    state = np.array(data.column("observation.state").to_pylist())
    q = np.array(stats["observation.state"]["q01"]), np.array(stats["observation.state"]["q99"])
    assert ((state >= q[0]) & (state <= q[1])).mean() > 0.95  # the q01..q99 band a QUANTILES normaliser uses
    e = eps.slice(5, 1).to_pylist()[0]
    rows = state[e["dataset_from_index"] : e["dataset_to_index"]]
    np.testing.assert_allclose(e["stats/observation.state/q50"], feature_stats(rows)["q50"])
    np.testing.assert_allclose(e["stats/observation.state/mean"], rows.mean(0))


def test_lerobot_test_split_is_the_hdf5_valid_mask(small_dataset, tmp_path):
    """Episodes go training demos first, then the held-out ones: LeRobot's `splits` ranges then name the
    same demos as robomimic's `valid` mask for the same seed."""
    export_lerobot(small_dataset, tmp_path / "lr", seed=3)
    export_hdf5(small_dataset, tmp_path / "m.hdf5", seed=3)
    side = json.loads((tmp_path / "lr" / "meta" / "glovegrasp.json").read_text())
    ds = Dataset(small_dataset)
    with h5py.File(tmp_path / "m.hdf5", "r") as f:
        valid = {f["data"][x.decode()].attrs["source_demo"] for x in f["mask/valid"][:]}
    mask = _split(len(ds), 3, 0.1)
    held = [ds.manifest.demos[i]["name"] for i in np.flatnonzero(mask)]
    kept = [ds.manifest.demos[i]["name"] for i in np.flatnonzero(~mask)]
    assert side["source_demos"] == kept + held and set(held) == valid
    data = pq.read_table(tmp_path / "lr" / "data" / "chunk-000" / "file-000.parquet")
    ep = np.array(data.column("episode_index").to_pylist())
    first_test = np.array(data.column("observation.state").to_pylist())[ep == 18][0]
    frames = ds.manifest.provenance["unity_frames"]
    expected = iteration(ds.load(held[0]), "thesis", {k: np.array(v) for k, v in frames.items()})[0]
    np.testing.assert_allclose(first_test, expected, rtol=1e-5, atol=1e-5)
