"""From a dataset to training windows: 10 iterations in, the 11th out, per phase (thesis-system.md;
the thesis' method in issue 5).

The iteration convention (`record.iteration`) is owned by record/ and imported here. The reach net
learns from the reach rows (the flagged grasp row included); the manipulation net from the manip
rows, its first windows completed by a 9-row prefix built by one of the thesis' three strategies:

  (a) "reach":   the last 9 reach iterations as they are;
  (b) "repeat":  9 copies of the first manip iteration;
  (c) "shifted": the last 9 reach iterations shifted by (first manip - last reach) on the 7 pose
                 values, removing the jump of reference frame (the thesis' choice, Fig 4.10).

Scaling is per feature to [0, 1] by the minimum and maximum over the training demos only.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from record.dataset import Dataset
from record.iteration import iteration

WINDOW = 10
N_FEATURES = 20
POSE = slice(13, 20)
PHASE_STARTS = ("reach", "repeat", "shifted")


@dataclass(frozen=True)
class DemoSeq:
    name: str
    rows: np.ndarray  # (n, 20) iterations
    grasp_row: int  # first manip row, -1 if never grasped

    @property
    def reach(self) -> np.ndarray:
        return self.rows if self.grasp_row < 0 else self.rows[: self.grasp_row]

    @property
    def manip(self) -> np.ndarray:
        return self.rows[:0] if self.grasp_row < 0 else self.rows[self.grasp_row:]


@dataclass(frozen=True)
class Scaler:
    """Per-feature min-max to [0, 1]; features that never change map to 0."""

    lo: np.ndarray
    hi: np.ndarray

    @staticmethod
    def fit(rows: np.ndarray) -> Scaler:
        return Scaler(rows.min(0).astype(np.float32), rows.max(0).astype(np.float32))

    @property
    def span(self) -> np.ndarray:
        s = self.hi - self.lo
        return np.where(s > 0, s, 1.0).astype(np.float32)

    def scale(self, x: Any, xp: Any = np) -> Any:
        return (x - xp.asarray(self.lo)) / xp.asarray(self.span)

    def unscale(self, x: Any, xp: Any = np) -> Any:
        return x * xp.asarray(self.span) + xp.asarray(self.lo)

    def to_json(self) -> dict[str, list[float]]:
        return {"lo": self.lo.tolist(), "hi": self.hi.tolist()}

    @staticmethod
    def from_json(d: dict[str, list[float]]) -> Scaler:
        return Scaler(np.asarray(d["lo"], np.float32), np.asarray(d["hi"], np.float32))


def load_sequences(path: str | Path, convention: str = "thesis", successful_only: bool = True) -> list[DemoSeq]:
    """Every demo as its 20-value iterations (synthetic demos marked failed are left out)."""
    ds = Dataset(path)
    frames = ds.manifest.provenance.get("unity_frames")
    out = []
    for entry, demo in zip(ds.manifest.demos, ds):
        if successful_only and demo.info.get("success") is False:
            continue
        out.append(DemoSeq(entry["name"], iteration(demo, convention, frames).astype(np.float64), demo.grasp_row))
    return out


def fingerprint(path: str | Path) -> str:
    """A hash of the manifest (demo names, lengths, grasp rows): a checkpoint remembers its data."""
    return hashlib.sha256((Path(path) / "manifest.json").read_bytes()).hexdigest()[:16]


def split(n: int, n_test: int, n_valid: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Train / validation / test demo indices: the thesis' 180/20 per 200 with `n_test`, and a
    validation part of the training demos for early stopping. Reproducible from the seed."""
    if n_test + n_valid >= n:
        raise ValueError(f"{n} demos cannot hold {n_test} test and {n_valid} validation demos")
    perm = np.random.default_rng(seed).permutation(n)
    return np.sort(perm[n_test + n_valid:]), np.sort(perm[n_test:n_test + n_valid]), np.sort(perm[:n_test])


def manip_prefix(seq: DemoSeq, strategy: str) -> np.ndarray:
    """The 9 rows placed before the first manip row (see the module docstring)."""
    reach, manip = seq.reach, seq.manip
    if strategy == "repeat":
        return np.repeat(manip[:1], WINDOW - 1, axis=0)
    pre = reach[-(WINDOW - 1):]
    if len(pre) < WINDOW - 1:  # a very short reach: pad with its first row
        pre = np.concatenate([np.repeat(pre[:1], WINDOW - 1 - len(pre), axis=0), pre])
    if strategy == "reach":
        return pre.copy()
    if strategy == "shifted":
        out = pre.copy()
        out[:, POSE] += manip[0, POSE] - reach[-1, POSE]
        return out
    raise ValueError(f"unknown phase-start strategy {strategy!r}; choose one of {', '.join(PHASE_STARTS)}")


def phase_rows(seq: DemoSeq, phase: str, strategy: str = "shifted") -> tuple[np.ndarray, int]:
    """The row sequence a net learns from, and the index of its first target row."""
    if phase == "reach":
        return seq.reach, WINDOW
    if phase == "manip":
        if seq.grasp_row < 0 or len(seq.manip) < 2:
            return np.zeros((0, N_FEATURES)), WINDOW
        return np.concatenate([manip_prefix(seq, strategy), seq.manip]), WINDOW
    if phase == "all":  # one net over the whole demo, no phase split (a baseline)
        return seq.rows, WINDOW
    raise ValueError(f"unknown phase {phase!r}")


def windows(seqs: list[DemoSeq], phase: str, strategy: str = "shifted") -> tuple[np.ndarray, np.ndarray]:
    """(N, 10, 20) windows and (N, 20) next iterations, unscaled."""
    xs, ys = [], []
    for s in seqs:
        rows, first = phase_rows(s, phase, strategy)
        if len(rows) <= first:
            continue
        idx = np.arange(first, len(rows))
        xs.append(np.stack([rows[i - WINDOW:i] for i in idx]))
        ys.append(rows[idx])
    if not xs:
        return np.zeros((0, WINDOW, N_FEATURES)), np.zeros((0, N_FEATURES))
    return np.concatenate(xs), np.concatenate(ys)


def scaler_rows(seqs: list[DemoSeq], phase: str) -> np.ndarray:
    """The rows the scaler of a phase's net is fitted on (its own phase's iterations)."""
    if phase == "reach":
        parts = [s.reach for s in seqs]
    elif phase == "manip":
        parts = [s.manip for s in seqs]
    else:
        parts = [s.rows for s in seqs]
    parts = [p for p in parts if len(p)]
    return np.concatenate(parts) if parts else np.zeros((1, N_FEATURES))


@dataclass
class PhaseData:
    """Scaled float32 windows of one phase for train / valid / test, and the scaler."""

    scaler: Scaler
    x: dict[str, np.ndarray]
    y: dict[str, np.ndarray]


def phase_data(seqs: list[DemoSeq], parts: dict[str, np.ndarray], phase: str, strategy: str) -> PhaseData:
    train = [seqs[i] for i in parts["train"]]
    sc = Scaler.fit(scaler_rows(train, phase))
    x, y = {}, {}
    for name, idx in parts.items():
        xi, yi = windows([seqs[i] for i in idx], phase, strategy)
        x[name] = sc.scale(xi).astype(np.float32)
        y[name] = sc.scale(yi).astype(np.float32)
    return PhaseData(sc, x, y)
