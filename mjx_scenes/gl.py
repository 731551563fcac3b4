"""Pick MuJoCo's offscreen GL backend before mujoco is imported (it reads MUJOCO_GL once, at import).

Kept free of mujoco imports on purpose: entry points call `choose_gl_backend()` first.
"""

from __future__ import annotations

import os
import subprocess
import sys

_PROBE = (
    "import mujoco;m=mujoco.MjModel.from_xml_string('<mujoco><worldbody><geom size=\\'1\\'/></worldbody></mujoco>');"
    "r=mujoco.Renderer(m,8,8);d=mujoco.MjData(m);r.update_scene(d);r.render()"
)
BACKENDS = ("egl", "osmesa")


def choose_gl_backend() -> str:
    """Set MUJOCO_GL to the first offscreen backend that renders here ('egl', then 'osmesa').

    Returns the backend, or 'none' when neither works (rendering is then skipped and said so).
    A MUJOCO_GL already set by the user is kept.
    """
    if os.environ.get("MUJOCO_GL"):
        return os.environ["MUJOCO_GL"]
    for backend in BACKENDS:
        env = dict(os.environ, MUJOCO_GL=backend, PYOPENGL_PLATFORM=backend)
        try:
            ok = (
                subprocess.run([sys.executable, "-c", _PROBE], env=env, capture_output=True, timeout=120).returncode
                == 0
            )
        except subprocess.TimeoutExpired:
            ok = False
        if ok:
            os.environ["MUJOCO_GL"] = backend
            os.environ.setdefault("PYOPENGL_PLATFORM", backend)
            return backend
    return "none"
