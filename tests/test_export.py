"""Exporter layouts, read back with h5py / pyarrow against the layouts robomimic and LeRobot v3 document."""

import json

import h5py
import numpy as np
import pyarrow.parquet as pq
import pytest

from record.dataset import Dataset
from record.export import export_hdf5, export_lerobot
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
        total = 0
        for i, name in enumerate(demos):
            g = f["data"][name]
            n = g.attrs["num_samples"]
            total += n
            assert g["actions"].shape == (n, 20) and g["obs/iteration"].shape == (n, 20)
            assert g["obs/channels"].shape == (n, 13) and g["dones"][-1] == 1 and g["dones"][:-1].sum() == 0
            np.testing.assert_allclose(g["actions"][:-1], g["obs/iteration"][1:])  # action = next iteration
        assert f["data"].attrs["total"] == total == s["samples"]
        train = {x.decode() for x in f["mask/train"][:]}
        valid = {x.decode() for x in f["mask/valid"][:]}
        assert len(valid) == 2 and not train & valid and train | valid == set(demos)
        frames = ds.manifest.provenance["unity_frames"]
        np.testing.assert_allclose(f["data/demo_4/obs/iteration"][:],
                                   iteration(ds.load(4), "thesis", {k: np.array(v) for k, v in frames.items()}),
                                   rtol=1e-6, atol=1e-6)


def test_lerobot_v3_layout(small_dataset, tmp_path):
    out = tmp_path / "lr"
    s = export_lerobot(small_dataset, out)
    info = json.loads((out / "meta" / "info.json").read_text())
    assert info["codebase_version"] == "v3.0" and info["fps"] == 5 and info["total_episodes"] == 20
    assert info["features"]["observation.state"]["shape"] == [20] and info["features"]["action"]["shape"] == [20]
    path = out / info["data_path"].format(chunk_index=0, file_index=0)
    t = pq.read_table(path)
    assert {"observation.state", "action", "timestamp", "frame_index", "episode_index", "index",
            "task_index"} <= set(t.column_names)
    assert t.num_rows == info["total_frames"] == s["frames"]
    eps = pq.read_table(out / "meta" / "episodes" / "chunk-000" / "file-000.parquet").to_pylist()
    assert [e["episode_index"] for e in eps] == list(range(20))
    state = np.array(t.column("observation.state").to_pylist(), dtype=np.float32)
    e = eps[7]
    rows = state[e["dataset_from_index"]:e["dataset_to_index"]]
    assert len(rows) == e["length"]
    assert (np.array(t.column("episode_index").to_pylist())[e["dataset_from_index"]:e["dataset_to_index"]] == 7).all()
    action = np.array(t.column("action").to_pylist(), dtype=np.float32)
    np.testing.assert_array_equal(action[e["dataset_from_index"]:e["dataset_to_index"] - 1], rows[1:])
    tasks = pq.read_table(out / "meta" / "tasks.parquet").to_pylist()
    assert tasks[0]["task_index"] == 0 and "mug_base" in tasks[0]["task"]
    stats = json.loads((out / "meta" / "stats.json").read_text())
    assert len(stats["observation.state"]["mean"]) == 20
