"""Offscreen pictures of a scene, saved as PNG (atomically: temporary file + rename).

MuJoCo picks its GL backend from MUJOCO_GL when first imported: entry points call
`mjx_scenes.gl.choose_gl_backend()` before importing mujoco.
"""

from __future__ import annotations

from pathlib import Path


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
