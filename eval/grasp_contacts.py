"""Where grasp-quality contacts come from: the contacts the grasp rule saw when it fired, in CPU MuJoCo
(replayed recorded or synthetic demos) or batched MJX (the evaluator's reproductions), reduced to the
hand-object pairs and expressed in the object frame about its centre of mass, normals into the object.
"""

from __future__ import annotations

import time
from dataclasses import asdict
from typing import Any

import numpy as np

from mjx_scenes.scene import Scene

from .grasp_quality import THESIS_EDGES, THESIS_MU, Closure, grasp_closure, summarize_closures

# m: a hand-object contact pair this close counts in the closure. The rules' fingertip test is wider
# (SceneConfig.touch_distance, 5 mm, by distance and without a contact), so since the 25th session a grasp can fire
# with a tip up to 5 mm off the object, and its snapshot then holds fewer hand-object contacts than tips that touched.
TOUCH_MARGIN = 1e-3


def hand_geom_mask(scene: Scene) -> np.ndarray:
    m = scene.model
    root = m.body_rootid
    return root[m.geom_bodyid] == root[scene.hand_body]


def object_radius(scene: Scene) -> float:
    """The object's characteristic radius: the farthest reach of its geoms from its centre of mass
    (bounding spheres), the torque scale's denominator."""
    m = scene.model
    ids = np.flatnonzero(scene.object_geom_mask)
    ipos = m.body_ipos[scene.object_body]
    return float(max(np.linalg.norm(m.geom_pos[g] - ipos) + m.geom_rbound[g] for g in ids))


def object_frame_contacts(
    scene: Scene, snap: dict[str, np.ndarray], margin: float = TOUCH_MARGIN
) -> tuple[np.ndarray, np.ndarray]:
    """Hand-object contacts of a snapshot -> points relative to the centre of mass and inward unit
    normals, both in the object frame."""
    geom, dist = np.asarray(snap["geom"]).reshape(-1, 2), np.asarray(snap["dist"]).reshape(-1)
    obj, hand = scene.object_geom_mask, hand_geom_mask(scene)
    valid = (geom >= 0).all(1) & (dist <= margin)
    g = np.where(valid[:, None], geom, 0)
    obj_second = valid & obj[g[:, 1]] & hand[g[:, 0]]
    obj_first = valid & obj[g[:, 0]] & hand[g[:, 1]]
    keep = obj_second | obj_first
    n = np.asarray(snap["normal"]).reshape(-1, 3)[keep] * np.where(obj_first[keep], -1.0, 1.0)[:, None]
    rot = np.asarray(snap["rot"]).reshape(3, 3)
    p = (np.asarray(snap["pos"]).reshape(-1, 3)[keep] - np.asarray(snap["com"])) @ rot
    return p, n @ rot


def snap_closure(
    scene: Scene,
    snap: dict[str, np.ndarray] | None,
    mu: float = THESIS_MU,
    k: int = THESIS_EDGES,
    radius: float | None = None,
) -> tuple[Closure, int]:
    if snap is None:
        return Closure(False, 0.0, 0.0, 0, 6, "no grasp"), 0
    p, n = object_frame_contacts(scene, snap)
    scale = 1.0 / (radius or object_radius(scene))
    return grasp_closure(p, n, np.zeros(3), mu, k, scale), len(p)


def dataset_grasp_quality(
    path: str,
    mu: float = THESIS_MU,
    k: int = THESIS_EDGES,
    pin_until_grasp: bool = True,
    demos: list[int] | None = None,
    progress: bool = True,
    keep_contacts: bool = False,
) -> dict[str, Any]:
    """Replay each demo in CPU MuJoCo up to its grasp and judge the contacts there: the rule's grasp
    if it fired by the recorded grasp row, else the contacts at the recorded grasp row itself."""
    from tqdm import tqdm

    from mjx_scenes.builder import SceneConfig
    from mjx_scenes.control import Command
    from mjx_scenes.cpu_sim import CpuSim
    from mjx_scenes.scene import make_scene
    from record.dataset import Dataset

    ds = Dataset(path)
    scene = make_scene(ds.manifest.task, ds.manifest.hand, SceneConfig(control_period=ds.manifest.sample_period))
    sim = CpuSim(scene, pin_until_grasp=pin_until_grasp)
    radius = object_radius(scene)
    idx = list(range(len(ds))) if demos is None else demos
    rows, closures, judge_s, contacts = [], [], 0.0, []
    for i in tqdm(idx, desc=f"grasp quality {scene.task.name}", unit="demo", disable=not progress):
        d = ds.load(i)
        if d.grasp_row < 0:
            continue
        sim.reset(np.asarray(d.info["spawn_pos"]), np.asarray(d.info["spawn_quat"]))
        last = max(0, d.grasp_row - 1)  # the flagged last reach row: where the thesis' grasp fired
        for r in range(last + 1):
            sim.control_step(Command(d.hand_pos[r], d.hand_quat[r], d.channels[r]))
            if sim.grasp_snap is not None or sim.numerical_failure:
                break
        snap, source = sim.grasp_snap, "rule"
        if snap is None:
            snap, source = sim.contact_snapshot(), "recorded_row"
        if keep_contacts:
            contacts.append(object_frame_contacts(scene, snap))
        t0 = time.perf_counter()
        cl, m = snap_closure(scene, snap, mu, k, radius)
        judge_s += time.perf_counter() - t0
        closures.append(cl)
        rows.append(dict(demo=ds.names()[i], source=source, contacts=m, **asdict(cl)))
    extra = dict(contacts=contacts) if keep_contacts else {}
    return dict(
        dataset=str(path),
        task=scene.task.name,
        haptic=ds.manifest.haptic,
        mu=mu,
        edges=k,
        torque_scale=1.0 / radius,
        **extra,
        pin_until_grasp=pin_until_grasp,
        from_rule=sum(r["source"] == "rule" for r in rows),
        **summarize_closures(closures),
        judge_seconds_per_10k=round(1e4 * judge_s / max(1, len(rows)), 2),
        per_demo=rows,
    )


def batch_snaps(snap: Any, k: int) -> list[dict[str, np.ndarray] | None]:
    """A batched ContactSnap (host arrays, leading env axis) -> one dict per env (None: never grasped)."""
    return [
        dict(
            pos=snap.pos[i],
            normal=snap.normal[i],
            geom=snap.geom[i],
            dist=snap.dist[i],
            com=snap.com[i],
            rot=snap.rot[i],
        )
        if bool(snap.valid[i])
        else None
        for i in range(k)
    ]
