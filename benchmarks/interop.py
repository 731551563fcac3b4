"""`make interop`: our robomimic and LeRobot exports of a real thesis set, through the peers' own tools.

Runs in `.venv-interop` (robomimic 0.3.0, lerobot 0.7.1 and torch); the import and the exports run in
the project's venv through its CLI (`record import-thesis`, `record export`), as a user would. Checks:
robomimic's get_dataset_info script and SequenceDataset with a torch DataLoader; LeRobotDataset with a
DataLoader, the task text, its QUANTILES normaliser on our stats, dataset_tools.split_dataset (by
info.json's splits) and delete_episodes. Prints a table, writes benchmarks/results/interop.json, exits 1
if a check failed.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time
import traceback
from importlib.metadata import version
from pathlib import Path
from typing import Any, Callable

os.environ.setdefault("HF_HUB_OFFLINE", "1")  # local folders only: nothing to fetch from the hub

REPO = Path(__file__).resolve().parents[1]
LOW_DIM = [
    "channels",
    "delta_p",
    "rel_quat",
    "iteration",
    "hand_pos",
    "hand_quat",
    "object_pos",
    "object_quat",
    "phase",
]


def _cli(python: str, *args: str) -> dict[str, Any]:
    """One project CLI command with --json, from the repository root (its output is the summary)."""
    out = subprocess.run(
        [python, "-m", "record", *args, "--json"],
        cwd=REPO,
        check=True,
        capture_output=True,
        text=True,
        env={**os.environ, "JAX_PLATFORMS": "cpu"},
    )
    return json.loads(out.stdout)


def export_set(python: str, data: Path, task: str, haptic: str, work: Path) -> dict[str, Any]:
    """Import the thesis folder into a temp dataset, then export it in both formats."""
    ds = work / "dataset"
    _cli(python, "import-thesis", str(data), "--task", task, "--haptic", haptic, "-o", str(ds))
    return dict(
        hdf5=_cli(python, "export", str(ds), "--format", "hdf5", "-o", str(work / "set.hdf5")),
        lerobot=_cli(python, "export", str(ds), "--format", "lerobot", "-o", str(work / "lerobot")),
    )


def robomimic_info(h5: Path) -> dict[str, Any]:
    """robomimic/scripts/get_dataset_info.py as its users run it: it exits non-zero on actions outside [-1, 1]."""
    p = subprocess.run(
        [sys.executable, "-m", "robomimic.scripts.get_dataset_info", "--dataset", str(h5)],
        capture_output=True,
        text=True,
    )
    if p.returncode:
        raise RuntimeError(p.stderr.strip().splitlines()[-1])
    grab = {
        k: re.search(rf"{k}: (\S+)", p.stdout).group(1)
        for k in ("total transitions", "total trajectories", "action min", "action max")
    }
    keys = re.findall(r"filter key (\w+) with (\d+) demos", p.stdout)
    return dict(
        transitions=int(grab["total transitions"]),
        trajectories=int(grab["total trajectories"]),
        action_bounds=[float(grab["action min"]), float(grab["action max"])],
        filter_keys={k: int(n) for k, n in keys},
    )


def robomimic_sequence(h5: Path) -> dict[str, Any]:
    """SequenceDataset over the train mask (10-step windows, low-dim keys) and one DataLoader batch."""
    import robomimic.utils.obs_utils as ObsUtils
    import torch
    from robomimic.utils.dataset import SequenceDataset

    ObsUtils.initialize_obs_utils_with_obs_specs({"obs": {"low_dim": LOW_DIM}})
    ds = SequenceDataset(
        hdf5_path=str(h5),
        obs_keys=LOW_DIM,
        dataset_keys=("actions", "rewards", "dones"),
        seq_length=10,
        filter_by_attribute="train",
        hdf5_cache_mode="low_dim",
    )
    batch = next(
        iter(torch.utils.data.DataLoader(ds, batch_size=32, shuffle=True, generator=torch.Generator().manual_seed(0)))
    )
    return dict(
        samples=len(ds),
        demos=ds.n_demos,
        batch_actions=list(batch["actions"].shape),
        batch_iteration=list(batch["obs"]["iteration"].shape),
        batch_phase=list(batch["obs"]["phase"].shape),
        unnormalise_max_err=_unnormalise_error(h5),
    )


def _unnormalise_error(h5: Path) -> float:
    """Largest |actions * scale + offset - next iteration| over demo_0 (the scaler in the file gives units back)."""
    import h5py
    import numpy as np

    with h5py.File(h5, "r") as f:
        s = f["action_stats"]
        raw = f["data/demo_0/actions"][:] * s["scale"][:] + s["offset"][:]
        return float(np.abs(raw[:-1] - f["data/demo_0/obs/iteration"][1:]).max())


def lerobot_load(root: Path, task_text: str) -> dict[str, Any]:
    """LeRobotDataset from the folder: the task text per frame, quantile stats, one DataLoader batch."""
    import torch
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    ds = LeRobotDataset("glovegrasp/interop", root=root)
    item = ds[len(ds) // 2]
    if item["task"] != task_text:
        raise AssertionError(f"task {item['task']!r}, expected {task_text!r}")
    batch = next(
        iter(torch.utils.data.DataLoader(ds, batch_size=64, shuffle=True, generator=torch.Generator().manual_seed(0)))
    )
    return dict(
        frames=len(ds),
        episodes=ds.num_episodes,
        task=item["task"],
        splits=ds.meta.info.splits,
        batch_state=list(batch["observation.state"].shape),
        batch_action=list(batch["action"].shape),
        stats_keys=sorted(ds.meta.stats["action"]),
    )


def lerobot_quantiles(root: Path) -> dict[str, Any]:
    """lerobot's NormalizerProcessorStep in QUANTILES mode (q01/q99 -> [-1, 1]) over 1024 shuffled frames."""
    import torch
    from lerobot.configs.types import FeatureType, NormalizationMode, PolicyFeature
    from lerobot.datasets.lerobot_dataset import LeRobotDataset
    from lerobot.processor import NormalizerProcessorStep, TransitionKey

    ds = LeRobotDataset("glovegrasp/interop", root=root)
    features = {
        "observation.state": PolicyFeature(FeatureType.STATE, (20,)),
        "action": PolicyFeature(FeatureType.ACTION, (20,)),
    }
    norm = NormalizerProcessorStep.from_lerobot_dataset(
        ds, features, {FeatureType.STATE: NormalizationMode.QUANTILES, FeatureType.ACTION: NormalizationMode.QUANTILES}
    )
    batch = next(
        iter(torch.utils.data.DataLoader(ds, batch_size=1024, shuffle=True, generator=torch.Generator().manual_seed(0)))
    )
    out = norm(
        {
            TransitionKey.OBSERVATION: {"observation.state": batch["observation.state"]},
            TransitionKey.ACTION: batch["action"],
        }
    )
    inside = lambda x: round(float(((x >= -1) & (x <= 1)).float().mean()), 4)  # noqa: E731
    return dict(
        state_in_unit_range=inside(out[TransitionKey.OBSERVATION]["observation.state"]),
        action_in_unit_range=inside(out[TransitionKey.ACTION]),
    )


def _split_ranges(splits: dict[str, str]) -> dict[str, list[int]]:
    """info.json's {"train": "0:180", ...} as episode lists for split_dataset."""
    return {k: list(range(*map(int, v.split(":")))) for k, v in splits.items()}


def lerobot_split(root: Path, work: Path) -> dict[str, Any]:
    """dataset_tools.split_dataset by the exported splits; each part reloads with its tasks."""
    from lerobot.datasets.dataset_tools import split_dataset
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    ds = LeRobotDataset("glovegrasp/interop", root=root)
    parts = split_dataset(ds, _split_ranges(ds.meta.info.splits), output_dir=work / "split")
    return {k: dict(episodes=p.num_episodes, frames=len(p), task=p[0]["task"]) for k, p in parts.items()}


def lerobot_delete(root: Path, work: Path) -> dict[str, Any]:
    """dataset_tools.delete_episodes of episode 0; the result reloads."""
    from lerobot.datasets.dataset_tools import delete_episodes
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    ds = LeRobotDataset("glovegrasp/interop", root=root)
    kept = delete_episodes(ds, [0], output_dir=work / "deleted", repo_id="glovegrasp/interop_deleted")
    return dict(episodes=kept.num_episodes, frames=len(kept), task=kept[0]["task"])


def run_check(tool: str, check: str, fn: Callable[[], dict[str, Any]]) -> dict[str, Any]:
    """One row: ok and the check's numbers, or the error it raised."""
    t = time.perf_counter()
    try:
        row = dict(tool=tool, check=check, ok=True, result=fn())
    except Exception as e:  # a failing tool is a result of this benchmark, not a crash of it
        traceback.print_exc()
        row = dict(tool=tool, check=check, ok=False, result=dict(error=f"{type(e).__name__}: {e}"))
    row["seconds"] = round(time.perf_counter() - t, 2)
    return row


def print_table(rows: list[dict[str, Any]]) -> None:
    print(f"\n{'tool':<10} {'check':<34} {'ok':<4} {'s':>6}  result")
    for r in rows:
        print(
            f"{r['tool']:<10} {r['check']:<34} {'yes' if r['ok'] else 'NO':<4} {r['seconds']:>6}  "
            f"{json.dumps(r['result'])}"
        )


def _shown(path: Path) -> str:
    """The data path as the committed JSON shows it: beside the checkout (../shared/...) when it is there,
    else as given (a set elsewhere must not end the run after its checks)."""
    p = path.resolve()
    return str(p.relative_to(REPO.parent)) if p.is_relative_to(REPO.parent) else str(path)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=REPO.parent / "shared" / "thesis-demos" / "cubeFit")
    ap.add_argument("--task", default="cube_slot")
    ap.add_argument("--haptic", choices=("on", "off"), default="on")
    ap.add_argument("--project-python", default=str(REPO / ".venv" / "bin" / "python"))
    ap.add_argument("--out", type=Path, default=REPO / "benchmarks" / "results" / "interop.json")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="interop_") as tmp:
        work = Path(tmp)
        t = time.perf_counter()
        exported = export_set(args.project_python, args.data, args.task, args.haptic, work)
        export_s = round(time.perf_counter() - t, 2)
        h5, lr = work / "set.hdf5", work / "lerobot"
        task_text = f"{args.task}: grasp the object and bring it to its target"
        rows = [
            run_check("robomimic", "get_dataset_info", lambda: robomimic_info(h5)),
            run_check("robomimic", "SequenceDataset + DataLoader", lambda: robomimic_sequence(h5)),
            run_check("lerobot", "LeRobotDataset + DataLoader", lambda: lerobot_load(lr, task_text)),
            run_check("lerobot", "QUANTILES normaliser (q01/q99)", lambda: lerobot_quantiles(lr)),
            run_check("lerobot", "dataset_tools.split_dataset", lambda: lerobot_split(lr, work)),
            run_check("lerobot", "dataset_tools.delete_episodes", lambda: lerobot_delete(lr, work)),
        ]
    print_table(rows)
    report = dict(
        command="make interop",
        data=_shown(args.data),
        task=args.task,
        export=exported,
        export_seconds=export_s,
        all_ok=all(r["ok"] for r in rows),
        rows=rows,
        versions={p: version(p) for p in ("robomimic", "lerobot", "torch", "pandas", "pyarrow", "h5py")},
    )
    for fmt in ("hdf5", "lerobot"):
        report["export"][fmt]["out"] = Path(report["export"][fmt]["out"]).name  # temp paths mean nothing later
        report["export"][fmt]["dataset"] = "<temp import of --data>"
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=2) + "\n")
    print(f"\nwrote {args.out}")
    return 0 if report["all_ok"] else 1


if __name__ == "__main__":
    sys.exit(main())
