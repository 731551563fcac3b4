"""The project's demonstration dataset: a folder with a versioned manifest and one file per demo.

    DATASET/
      manifest.json          schema version, task, hand, haptic, source, provenance, period,
                             frame convention, calibration, and the index of demos
      demos/demo_00000.npz   one demonstration (numpy arrays, one row per iteration)

Per iteration a demo holds the absolute world poses of hand (wrist), object and target in our
scene's frame (mjx_scenes.frames: z up, metres, quaternions w-first), the 13 glove channels as
recorded (unclamped), the phase (0 reach, 1 manip), the per-finger touch flags (-1 unknown) and
the thesis' flag column. Every write is atomic (temporary file + rename), the demo file before
the manifest entry that points to it, so an interrupted write never leaves a half demo visible
and never loses one already written.
"""

from __future__ import annotations

import io
import json
import os
import time
import zipfile
import zlib
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Iterator

import numpy as np

from mjx_scenes.hands import N_CHANNELS

SCHEMA_VERSION = 1
FRAME_CONVENTION = "mujoco world: z up, right-handed, metres; quaternions (w, x, y, z)"
PHASE_REACH, PHASE_MANIP = 0, 1
TOUCH_UNKNOWN = -1

FIELDS: dict[str, tuple[tuple[int, ...], str]] = {
    "hand_pos": ((3,), "float64"),
    "hand_quat": ((4,), "float64"),
    "object_pos": ((3,), "float64"),
    "object_quat": ((4,), "float64"),
    "target_pos": ((3,), "float64"),
    "target_quat": ((4,), "float64"),
    "channels": ((N_CHANNELS,), "float64"),
    "phase": ((), "uint8"),
    "touch": ((5,), "int8"),
    "flag": ((), "uint8"),
}


class DatasetError(ValueError):
    """A dataset or demo that is not valid; the message names the file and the problem."""


@dataclass
class Demo:
    hand_pos: np.ndarray
    hand_quat: np.ndarray
    object_pos: np.ndarray
    object_quat: np.ndarray
    target_pos: np.ndarray
    target_quat: np.ndarray
    channels: np.ndarray
    phase: np.ndarray
    touch: np.ndarray
    flag: np.ndarray
    info: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        n = None
        for name, (shape, dtype) in FIELDS.items():
            a = np.asarray(getattr(self, name), dtype=dtype)
            if a.ndim != 1 + len(shape) or a.shape[1:] != shape:
                raise DatasetError(
                    f"demo field {name!r} has shape {a.shape}, expected (n, {', '.join(map(str, shape))})"
                )
            if n is None:
                n = len(a)
            elif len(a) != n:
                raise DatasetError(f"demo field {name!r} has {len(a)} rows, others have {n}")
            if a.dtype.kind == "f" and not np.all(np.isfinite(a)):
                raise DatasetError(f"demo field {name!r} holds non-finite values")
            setattr(self, name, a)

    def __len__(self) -> int:
        return len(self.phase)

    @property
    def grasp_row(self) -> int:
        """Index of the first manipulation row, -1 if the object was never grasped."""
        idx = np.flatnonzero(self.phase == PHASE_MANIP)
        return int(idx[0]) if len(idx) else -1

    def arrays(self) -> dict[str, np.ndarray]:
        return {name: getattr(self, name) for name in FIELDS}


@dataclass
class Manifest:
    task: str
    hand: str
    haptic: bool | None
    source: dict[str, Any]
    provenance: dict[str, Any] = field(default_factory=dict)
    calibration: dict[str, Any] = field(default_factory=dict)
    sample_period: float = 0.2
    frame: str = FRAME_CONVENTION
    schema_version: int = SCHEMA_VERSION
    demos: list[dict[str, Any]] = field(default_factory=list)

    @property
    def imported(self) -> bool:
        """Converted from another VE's recordings (record import-thesis names itself the importer):
        their grasp rows were flagged by that VE's rules and geometry, not by this one's."""
        return bool(self.provenance.get("importer"))


def _atomic_write_bytes(path: Path, data: bytes) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(tmp, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


class Dataset:
    """A demonstration dataset on disk. `Dataset.create(...)` or `Dataset(path)` to open."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        mf = self.path / "manifest.json"
        if not mf.exists():
            raise DatasetError(f"{mf}: no manifest (not a dataset folder)")
        try:
            raw = json.loads(mf.read_text())
        except json.JSONDecodeError as e:
            raise DatasetError(f"{mf}: not valid JSON ({e})") from None
        if raw.get("schema_version") != SCHEMA_VERSION:
            raise DatasetError(f"{mf}: schema version {raw.get('schema_version')!r}, this code reads {SCHEMA_VERSION}")
        try:
            self.manifest = Manifest(**raw)
        except TypeError as e:
            raise DatasetError(f"{mf}: {e}") from None

    @classmethod
    def create(
        cls,
        path: str | Path,
        task: str,
        hand: str,
        haptic: bool | None,
        source: dict[str, Any],
        calibration: dict[str, Any] | None = None,
        sample_period: float = 0.2,
        exist_ok: bool = False,
    ) -> Dataset:
        """A new empty dataset; an existing one is refused unless exist_ok (then it is opened as is)."""
        from mjx_scenes.hands import get_hand
        from mjx_scenes.tasks import get_task

        path = Path(path)
        if (path / "manifest.json").exists():
            if not exist_ok:
                raise DatasetError(f"{path}: a dataset already exists here (refusing to overwrite it)")
            return cls(path)
        get_task(task), get_hand(hand)
        (path / "demos").mkdir(parents=True, exist_ok=True)
        m = Manifest(
            task=task,
            hand=hand,
            haptic=haptic,
            source=source,
            calibration=calibration or {},
            sample_period=sample_period,
            provenance=dict(created=time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), writer="glovegrasp record"),
        )
        ds = cls.__new__(cls)
        ds.path, ds.manifest = path, m
        ds._write_manifest()
        return ds

    def _write_manifest(self) -> None:
        _atomic_write_bytes(self.path / "manifest.json", json.dumps(asdict(self.manifest), indent=1).encode())

    def __len__(self) -> int:
        return len(self.manifest.demos)

    def names(self) -> list[str]:
        return [d["name"] for d in self.manifest.demos]

    def add(self, demo: Demo, name: str | None = None) -> str:
        """Write one demo (file first, then its manifest entry); returns its name."""
        name = name or f"demo_{len(self.manifest.demos):05d}"
        if name in self.names():
            raise DatasetError(f"{self.path}: demo {name!r} already exists")
        buf = io.BytesIO()
        np.savez(buf, **demo.arrays(), info=np.asarray(json.dumps(demo.info)))
        rel = f"demos/{name}.npz"
        _atomic_write_bytes(self.path / rel, buf.getvalue())
        self.manifest.demos.append(
            dict(
                name=name,
                file=rel,
                length=len(demo),
                grasp_row=demo.grasp_row,
                never_grasped=demo.grasp_row < 0,
                notes=list(demo.info.get("notes", [])),
            )
        )
        self._write_manifest()
        return name

    def load(self, key: int | str) -> Demo:
        if isinstance(key, int) and not 0 <= key < len(self.manifest.demos):
            raise DatasetError(f"{self.path}: no demo {key}; it holds {len(self)} (0..{len(self) - 1})")
        entry = self.manifest.demos[key] if isinstance(key, int) else self._entry(key)
        f = self.path / entry["file"]
        try:
            with np.load(f, allow_pickle=False) as z:
                arrays = {k: z[k] for k in FIELDS}
                info = json.loads(str(z["info"]))
        except FileNotFoundError:
            raise DatasetError(f"{f}: cannot read demo, the file is missing (the manifest lists it)") from None
        except (OSError, KeyError, ValueError, EOFError, zipfile.BadZipFile, zlib.error) as e:
            raise DatasetError(
                f"{f}: cannot read demo, the file is damaged ({type(e).__name__}: {e})" + self._check_hint()
            ) from None
        try:
            return Demo(**arrays, info=info)
        except DatasetError as e:
            raise DatasetError(f"{f}: {e}") from None

    def _check_hint(self) -> str:
        return f"; `python -m record check {self.path}` lists every damaged one"

    def check(self) -> list[dict[str, str]]:
        """Every listed demo whose file is missing, damaged or unlike its manifest entry, as
        [{demo, file, problem}] (empty when all are intact). Reads every file."""
        bad = []
        for i, entry in enumerate(self.manifest.demos):
            f = str(self.path / entry["file"])
            try:
                d = self.load(i)
            except DatasetError as e:
                bad.append(
                    dict(
                        demo=entry["name"],
                        file=f,
                        problem=str(e).removeprefix(f"{f}: ").removesuffix(self._check_hint()),
                    )
                )
                continue
            if len(d) != entry["length"] or d.grasp_row != entry["grasp_row"]:
                bad.append(
                    dict(
                        demo=entry["name"],
                        file=f,
                        problem=f"{len(d)} rows, grasp row {d.grasp_row}; the"
                        f" manifest says {entry['length']} rows, grasp row {entry['grasp_row']}",
                    )
                )
        return bad

    def _entry(self, name: str) -> dict[str, Any]:
        for d in self.manifest.demos:
            if d["name"] == name:
                return d
        raise DatasetError(f"{self.path}: no demo named {name!r}")

    def __iter__(self) -> Iterator[Demo]:
        for i in range(len(self)):
            yield self.load(i)

    def orphans(self) -> list[str]:
        """Demo files with no manifest entry (a write interrupted between file and manifest)."""
        listed = {d["file"] for d in self.manifest.demos}
        return sorted(f"demos/{p.name}" for p in (self.path / "demos").glob("*.npz") if f"demos/{p.name}" not in listed)
