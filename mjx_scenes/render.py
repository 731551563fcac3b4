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


class Mp4Writer:
    """Frames of `data` from `camera`, appended one per call, into an MP4 (imageio's bundled ffmpeg).
    Written to a temporary name and renamed on close, so an interrupted render leaves no half file."""

    def __init__(
        self, model, data, path: str | Path, fps: int, camera: str = "side", size: tuple[int, int] = (640, 480)
    ):
        import imageio.v2 as imageio
        import mujoco

        self.model, self.data, self.camera, self.path = model, data, camera, Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._tmp = self.path.with_name(self.path.stem + ".tmp.mp4")
        self.renderer = mujoco.Renderer(model, height=size[1], width=size[0])
        self.writer = imageio.get_writer(self._tmp, fps=fps, codec="libx264", macro_block_size=16)
        self.frames = 0

    def frame(self) -> None:
        self.renderer.update_scene(self.data, camera=self.camera)
        self.writer.append_data(self.renderer.render())
        self.frames += 1

    def close(self) -> None:
        self.writer.close()
        self.renderer.close()
        self._tmp.replace(self.path)
