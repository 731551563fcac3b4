"""Recording sessions: a glove link + the recorder + the dataset, for people and for the synthetic
demonstrator. Every finished demo is written atomically before the next begins, so a crash, Ctrl-C
or a lost glove never loses a finished one and never leaves a partial one.

Glove links: a serial device path (a real VMG30/VMG35), `emulate` (a live emulator behind a pty
that the synthetic demonstrator drives), `emulate:SCRIPT` (an emulator streaming a recorded glove
script) or `direct:SCRIPT` (the same script without the serial link, for comparison).
"""

from __future__ import annotations

import os
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mjx_scenes.scene import make_scene

from . import glove_protocol as gp
from .calibration import THESIS_CALIBRATION, Calibration
from .dataset import Dataset, DatasetError, Demo
from .glove import Glove, GloveLost
from .glove_emulator import GloveEmulator, GloveFrame
from .recorder import DirectGlove, Keys, Recorder, RecorderConfig, SerialGlove
from .synth import Demonstrator, SynthConfig, demo_spawns

SYNC_TIMEOUT_S = 5.0


@dataclass
class GloveScript:
    """What a glove and keyboard produced over one demo: per control step a frame and the keys."""

    t_ms: np.ndarray  # (K,)
    sensors: np.ndarray  # (K, 23)
    wrist_quat: np.ndarray  # (K, 4)
    keys: np.ndarray  # (K, 3) seconds held per axis
    end: np.ndarray  # (K,) bool: the end-demo key
    spawn_pos: np.ndarray
    spawn_quat: np.ndarray

    def save(self, path: str | Path) -> None:
        tmp = f"{path}.tmp.npz"
        np.savez(tmp, **asdict(self))
        os.replace(tmp, path)

    @staticmethod
    def load(path: str | Path) -> GloveScript:
        try:
            with np.load(path) as z:
                s = GloveScript(**{k: z[k] for k in GloveScript.__dataclass_fields__})
        except (OSError, KeyError, ValueError) as e:
            raise DatasetError(f"{path}: not a glove script ({e})") from None
        if s.sensors.ndim != 2 or s.sensors.shape[1] != gp.N_SENSORS or len(s.t_ms) != len(s.sensors):
            raise DatasetError(f"{path}: glove script arrays have inconsistent shapes")
        return s

    def frame(self, k: int) -> GloveFrame:
        k = min(k, len(self.t_ms) - 1)
        return GloveFrame(int(self.t_ms[k]), self.sensors[k], self.wrist_quat[k])

    def keys_at(self, k: int) -> Keys:
        if k >= len(self.t_ms):
            return Keys(np.zeros(3), True)
        return Keys(self.keys[k].astype(float), bool(self.end[k]))


def _packet(frame: GloveFrame) -> gp.SensorPacket:
    return gp.SensorPacket(
        gp.MODE_QUAT_FINGERS, 0x0035, frame.t_ms, frame.sensors, 3900, frame.wrist_quat, frame.hand_quat
    )


@dataclass
class SessionSummary:
    task: str
    hand: str
    haptic: bool
    out: str
    demos_written: int = 0
    successes: int = 0
    grasped: int = 0
    seconds: float = 0.0
    ended_by: dict[str, int] = field(default_factory=dict)
    glove: dict[str, Any] = field(default_factory=dict)
    emulator_vibrations: int | None = None
    stopped_because: str = "done"

    @property
    def success_rate(self) -> float:
        return self.successes / max(1, self.demos_written)


class _Link:
    """A glove input for the recorder plus, for the emulator, the pieces a demonstrator talks to."""

    def __init__(self, spec: str, rate_hz: float = 500.0, emulator_faults: tuple = ()):
        self.emulator: GloveEmulator | None = None
        self.glove: Glove | None = None
        self.script: GloveScript | None = None
        self.direct: DirectGlove | None = None
        self._pending: GloveFrame | None = None
        try:
            self._open(spec, rate_hz, emulator_faults)
        except BaseException:  # a glove that cannot be opened: close what was started (the emulator)
            self.close()
            raise

    def _open(self, spec: str, rate_hz: float, emulator_faults: tuple) -> None:
        kind, _, arg = spec.partition(":")
        if kind == "direct":
            self.script = GloveScript.load(arg) if arg else None
            self.direct = DirectGlove(lambda k: _packet(self.script.frame(k) if self.script else self._pending))
            self.input = self.direct
        elif kind == "emulate":
            self.script = GloveScript.load(arg) if arg else None
            self.emulator = GloveEmulator(rate_hz=rate_hz, faults=tuple(emulator_faults)).start()
            self.glove = Glove(self.emulator.port, silence_s=2.0).open()
            self.input = SerialGlove(self.glove, lockstep=True)
        else:
            self.glove = Glove(spec, silence_s=2.0, open_wait_s=4.0).open()
            self.input = SerialGlove(self.glove, lockstep=False)

    def push(self, frame: GloveFrame) -> None:
        if self.emulator is not None:
            self.emulator.push(
                GloveFrame(frame.t_ms + self.input.epoch_ms, frame.sensors, frame.wrist_quat, frame.hand_quat)
            )
        else:
            self._pending = frame

    def felt(self) -> np.ndarray:
        """The vibration levels the wearer feels now (after every command sent so far has arrived)."""
        if self.emulator is None:
            return self.direct.vibrations[-1] if self.direct.vibrations else np.zeros(5)
        deadline = time.monotonic() + SYNC_TIMEOUT_S
        while len(self.emulator.vibrations) < self.glove.stats.vibration_packets:
            if time.monotonic() > deadline:
                raise GloveLost("emulator: vibration commands did not arrive")
            time.sleep(0.0005)
        return self.emulator.vibrations[-1] if self.emulator.vibrations else np.zeros(5)

    def close(self) -> None:
        if self.glove is not None:
            self.glove.close()
        if self.emulator is not None:
            self.emulator.close()


def synth_demo(
    recorder: Recorder,
    link: _Link,
    spawn_pos: np.ndarray,
    spawn_quat: np.ndarray,
    cfg: SynthConfig,
    rng: np.random.Generator,
) -> tuple[Any, GloveScript]:
    """One synthetic demo through the link; returns the recorder's outcome and the glove script it produced."""
    agent = Demonstrator(recorder.scene, spawn_pos, spawn_quat, cfg, rng, recorder.calibration)
    frames: list[GloveFrame] = []
    keys: list[Keys] = []

    def before(k: int, sim) -> None:
        frame, key = agent.decide(k, sim, link.felt())
        frames.append(frame)
        keys.append(key)
        link.push(frame)

    out = recorder.record(spawn_pos, spawn_quat, keys_for=lambda k, sim: keys[k], before_step=before)
    script = GloveScript(
        np.array([f.t_ms for f in frames]),
        np.stack([f.sensors for f in frames]),
        np.stack([f.wrist_quat for f in frames]),
        np.stack([k.held for k in keys]),
        np.array([k.end_demo for k in keys]),
        np.asarray(spawn_pos),
        np.asarray(spawn_quat),
    )
    return out, script


def script_demo(recorder: Recorder, link: _Link) -> Any:
    """Replay a glove script through the link (emulator or direct) into the recorder."""
    s = link.script

    def before(k: int, sim) -> None:
        link.push(s.frame(k))

    return recorder.record(s.spawn_pos, s.spawn_quat, keys_for=lambda k, sim: s.keys_at(k), before_step=before)


def _demo_info(out: Any, haptic: bool) -> Demo:
    d = out.demo
    d.info.update(success=out.success, haptic=haptic, vibration_changes=out.vibration_changes)
    if not out.success:
        d.info.setdefault("notes", []).append("failed")
    return d


def _worker(
    task: str, hand: str, cfg: SynthConfig, seed: int, indices: list[int], link_spec: str, scripts_dir: str | None
) -> list[tuple[int, Demo, str]]:
    """A process' share of the demos: the same per-demo path as the serial run, its own link."""
    cache: dict[str, Any] = {}
    try:
        return [r for i in indices for r in _serial_one(task, hand, cfg, seed, i, link_spec, scripts_dir, cache)]
    finally:
        if "link" in cache:
            cache["link"].close()


def run_synth(
    task: str,
    n: int,
    out: str,
    haptic: bool = True,
    seed: int = 0,
    hand: str = "skeletal",
    link: str = "emulate",
    workers: int = 1,
    scripts_dir: str | None = None,
    progress: bool = True,
) -> SessionSummary:
    """`record synth`: n synthetic demos, written in order as they finish (parallel across processes)."""
    from tqdm import tqdm

    t0 = time.perf_counter()
    cfg = SynthConfig(haptic=haptic)
    ds = Dataset.create(
        out,
        task,
        hand,
        haptic,
        source=dict(kind="synthetic", link=link, seed=seed, config=asdict(cfg)),
        calibration=THESIS_CALIBRATION.to_json(),
    )
    if scripts_dir:
        Path(scripts_dir).mkdir(parents=True, exist_ok=True)
    summary = SessionSummary(task, hand, haptic, str(out))
    bar = tqdm(total=n, desc=f"synth {task} haptic={'on' if haptic else 'off'}", unit="demo", disable=not progress)
    done: dict[int, tuple[Demo, str]] = {}
    nxt = 0

    def flush() -> None:
        nonlocal nxt
        while nxt in done:
            demo, ended = done.pop(nxt)
            ds.add(demo)
            summary.demos_written += 1
            summary.successes += int(demo.info["success"])
            summary.grasped += int(demo.grasp_row >= 0)
            summary.ended_by[ended] = summary.ended_by.get(ended, 0) + 1
            nxt += 1
            bar.update(1)

    if workers <= 1:
        for i in range(n):  # one demo at a time: each is on disk before the next begins
            (res,) = _serial_one(task, hand, cfg, seed, i, link, scripts_dir, _cache)
            done[res[0]] = (res[1], res[2])
            flush()
    else:
        with ProcessPoolExecutor(workers) as ex:
            futs = [
                ex.submit(_worker, task, hand, cfg, seed, list(range(a, min(n, a + 8))), link, scripts_dir)
                for a in range(0, n, 8)
            ]
            for f in futs:
                for i, demo, ended in f.result():
                    done[i] = (demo, ended)
                flush()
    bar.close()
    summary.seconds = round(time.perf_counter() - t0, 2)
    return summary


_cache: dict[str, Any] = {}


def _serial_one(
    task: str,
    hand: str,
    cfg: SynthConfig,
    seed: int,
    i: int,
    link_spec: str,
    scripts_dir: str | None,
    cache: dict[str, Any],
) -> list[tuple[int, Demo, str]]:
    """One demo in this process, keeping the scene, the link and the recorder between demos."""
    key = f"{task}/{hand}/{link_spec}/{cfg.haptic}"
    if cache.get("key") != key:
        if "link" in cache:
            cache["link"].close()
        scene = make_scene(task, hand)
        link = _Link(link_spec)
        cache.update(
            key=key,
            scene=scene,
            link=link,
            rec=Recorder(scene, link.input, THESIS_CALIBRATION, RecorderConfig(haptics=cfg.haptic)),
        )
    if cache.get("spawn_key") != (key, seed) or len(cache["spawns"][0]) <= i:
        cache["spawns"] = demo_spawns(cache["scene"], max(i + 1, 256), seed)
        cache["spawn_key"] = (key, seed)
    rng = np.random.default_rng([seed, i])
    sp = cache["spawns"]
    res, script = synth_demo(cache["rec"], cache["link"], sp[0][i], sp[1][i], cfg, rng)
    if scripts_dir:
        script.save(Path(scripts_dir) / f"script_{i:05d}.npz")
    return [(i, _demo_info(res, cfg.haptic), res.ended_by)]


def close_cached_links() -> None:
    if "link" in _cache:
        _cache.pop("link").close()
        _cache.clear()


def run_session(
    task: str,
    glove: str,
    out: str,
    haptic: bool = True,
    hand: str = "skeletal",
    demos: int = 1,
    calibration: Calibration = THESIS_CALIBRATION,
    viewer: bool = False,
    emulator_faults: tuple = (),
) -> SessionSummary:
    """`record session`: demos from a glove (a person, or `emulate:SCRIPT` / `direct:SCRIPT` headless)."""
    t0 = time.perf_counter()
    scene = make_scene(task, hand)
    summary = SessionSummary(task, hand, haptic, str(out))
    link = _Link(glove, emulator_faults=emulator_faults)  # a glove that cannot be opened (GloveLost) or a
    try:  # bad script (DatasetError) ends the session before any dataset is created
        ds = Dataset.create(
            out,
            task,
            hand,
            haptic,
            source=dict(kind="session", glove=glove),
            calibration=calibration.to_json(),
            exist_ok=True,
        )
        rec = Recorder(scene, link.input, calibration, RecorderConfig(haptics=haptic))
        for _ in range(demos):
            if link.script is not None:
                res = script_demo(rec, link)
            else:
                from .viewer_session import interactive_demo

                res = interactive_demo(rec, scene, viewer=viewer)
            ds.add(_demo_info(res, haptic))
            summary.demos_written += 1
            summary.successes += int(res.success)
            summary.grasped += int(res.grasp_row >= 0)
            summary.ended_by[res.ended_by] = summary.ended_by.get(res.ended_by, 0) + 1
    except GloveLost as e:
        summary.stopped_because = f"glove lost: {e}"
    except KeyboardInterrupt:
        summary.stopped_because = "interrupted"
    finally:
        if link.glove is not None:
            summary.glove = link.glove.summary()
        if link.emulator is not None:
            summary.emulator_vibrations = len(link.emulator.vibrations)
        link.close()
    summary.seconds = round(time.perf_counter() - t0, 2)
    return summary
