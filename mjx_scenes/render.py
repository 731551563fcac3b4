"""Offscreen pictures of a scene (EGL first, then OSMesa), saved as PNG.

MuJoCo picks its GL backend from MUJOCO_GL when it is first imported, so entry points
call `choose_gl_backend()` before importing mujoco; the backend used is reported.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

_PROBE = (
    "import mujoco;m=mujoco.MjModel.from_xml_string('<mujoco><worldbody><geom size=\"1\"/></worldbody></mujoco>');"
    "r=mujoco.Renderer(m,8,8);d=mujoco.MjData(m);r.update_scene(d);r.render()"
)


def choose_gl_backend() -> str:
    """Set MUJOCO_GL to the first offscreen backend that works here ('egl', 'osmesa'), or 'none'."""
    if os.environ.get("MUJOCO_GL"):
        return os.environ["MUJOCO_GL"]
    for backend in ("egl", "osmesa"):
        env = dict(os.environ, MUJOCO_GL=backend, PYOPENGL_PLATFORM=backend)
        ok = subprocess.run([sys.executable, "-c", _PROBE], env=env, capture_output=True, timeout=120).returncode == 0
        if ok:
            os.environ["MUJOCO_GL"] = backend
            os.environ.setdefault("PYOPENGL_PLATFORM", backend)
            return backend
    return "none"


def render_png(model, data, path: str | Path, camera: str = "overview", width: int = 960, height: int = 720) -> Path:
    """Render `data` from `camera` into a PNG file at `path`."""
    import mujoco
    from PIL import Image

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with mujoco.Renderer(model, height=height, width=width) as renderer:
        mujoco.mj_forward(model, data)
        renderer.update_scene(data, camera=camera)
        pixels = renderer.render()
    tmp = path.with_suffix(".tmp.png")
    Image.fromarray(pixels).save(tmp)
    tmp.replace(path)
    return path
