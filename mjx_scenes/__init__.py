"""The virtual environment: MJCF scenes (six tasks x three hands) and the rules of the environment.

Owner of the shared conventions: frames and quaternion order (`frames`), task and hand
names (`tasks`, `hands`), the grasp/freeze/release rules (`rules`) and task success
(`success`). Everything downstream (record, train, eval) imports them from here.
"""

from .builder import SceneConfig, build_model, build_spec, to_xml
from .control import Command
from .hands import CHANNEL_NAMES, FINGERS, HANDS, N_CHANNELS, get_hand, joint_targets
from .rules import GraspRules, GraspState, update_grasp
from .scene import Scene, make_scene
from .spawn import sample_spawn, sample_spawn_np, spawn_pose
from .success import check_goal
from .tasks import TASK_NAMES, TASKS, get_task

HAND_NAMES: tuple[str, ...] = tuple(HANDS)

__all__ = [
    "SceneConfig", "build_model", "build_spec", "to_xml", "Command", "CHANNEL_NAMES", "FINGERS", "HANDS",
    "HAND_NAMES", "N_CHANNELS", "get_hand", "joint_targets", "GraspRules", "GraspState", "update_grasp", "Scene",
    "make_scene", "sample_spawn", "sample_spawn_np", "spawn_pose", "check_goal", "TASK_NAMES", "TASKS", "get_task",
]
