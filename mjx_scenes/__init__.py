"""The virtual environment: MJCF scenes (six tasks x three hands) and the rules of the environment.

Owner of the shared conventions: frames and quaternion order (`frames`), task and hand
names (`tasks`, `hands`), the grasp/freeze/release rules (`rules`) and task success
(`success`). Everything downstream (record, train, eval) imports them from here.

Exports are loaded lazily so that `mjx_scenes.gl` can choose MuJoCo's GL backend
before anything imports mujoco.
"""

from __future__ import annotations

import importlib
from typing import Any

from . import quiet as _quiet

_quiet.install()  # mujoco-mjx's "Failed to import warp" notice (Warp is an optional backend we do not use)

_EXPORTS = {
    "SceneConfig": "builder",
    "build_model": "builder",
    "build_spec": "builder",
    "to_xml": "builder",
    "Command": "control",
    "CHANNEL_NAMES": "hands",
    "FINGERS": "hands",
    "HANDS": "hands",
    "N_CHANNELS": "hands",
    "get_hand": "hands",
    "joint_targets": "hands",
    "GraspRules": "rules",
    "GraspState": "rules",
    "update_grasp": "rules",
    "Scene": "scene",
    "make_scene": "scene",
    "sample_spawn": "spawn",
    "sample_spawn_np": "spawn",
    "spawn_pose": "spawn",
    "check_goal": "success",
    "TASK_NAMES": "tasks",
    "TASKS": "tasks",
    "get_task": "tasks",
}
_EXPORTS["HAND_NAMES"] = "hands"

__all__ = list(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(importlib.import_module(f".{_EXPORTS[name]}", __name__), name)
    raise AttributeError(f"module 'mjx_scenes' has no attribute {name!r}")
