"""A person recording through mujoco's passive viewer: the glove drives the fingers and the wrist's
orientation, the keyboard translates the wrist (W/S along +y/-y, A/D along -x/+x, Q/E along +z/-z;
each press holds that key for one control step, 0.02 m at 0.1 m/s, as the thesis' keyboard moved),
Enter ends the demo. The recorder runs at real time.
"""

from __future__ import annotations

import threading
import time

import numpy as np

from mjx_scenes.scene import Scene

from .recorder import DemoOutcome, Keys, Recorder

# GLFW key codes (what mujoco.viewer's key_callback receives).
KEY_AXES = {
    ord("A"): (0, -1.0),
    ord("D"): (0, 1.0),
    ord("W"): (1, 1.0),
    ord("S"): (1, -1.0),
    ord("Q"): (2, 1.0),
    ord("E"): (2, -1.0),
}
KEY_ENTER = 257


class KeyboardState:
    """Key presses collected between control steps (the viewer calls `press` from its thread)."""

    def __init__(self, period: float):
        self.period = period
        self._held = np.zeros(3)
        self._end = False
        self._lock = threading.Lock()

    def press(self, keycode: int) -> None:
        with self._lock:
            if keycode in KEY_AXES:
                axis, sign = KEY_AXES[keycode]
                self._held[axis] += sign * self.period
            elif keycode == KEY_ENTER:
                self._end = True

    def take(self) -> Keys:
        """The keys of this step (each axis at most one period held); the rest waits for the next step."""
        with self._lock:
            step = np.clip(self._held, -self.period, self.period)
            self._held -= step
            keys = Keys(step, self._end)
            self._end = False
            return keys


def interactive_demo(rec: Recorder, scene: Scene, viewer: bool = True) -> DemoOutcome:
    """One demo at real time; the spawn is drawn from the task's distribution."""
    from mjx_scenes.spawn import sample_spawn_np

    kb = KeyboardState(rec.period)
    pos, quat = sample_spawn_np(np.random.default_rng(), scene.task, 1)
    handle = None
    if viewer:
        import mujoco.viewer

        before = set(threading.enumerate())
        handle = mujoco.viewer.launch_passive(rec.sim.model, rec.sim.data, key_callback=kb.press)
        viewer_threads = set(threading.enumerate()) - before
    t = [time.perf_counter()]

    def after(k: int, sim) -> None:
        if handle is not None:
            handle.sync()
        t[0] += rec.period
        time.sleep(max(0.0, t[0] - time.perf_counter()))

    try:
        return rec.record(pos[0], quat[0], keys_for=lambda k, sim: kb.take(), after_step=after)
    finally:
        if handle is not None:
            handle.close()
            # close() only asks the viewer's (daemon) thread to stop: wait until it has destroyed its window,
            # or the exit's glfw.terminate (an atexit of mujoco.viewer) races it and segfaults or hangs
            for thread in viewer_threads:
                thread.join(timeout=10.0)
