"""Glove calibration: per-sensor offset (open hand) and max (fist), and the thesis' eq. 4.4 mapping
raw sensor values to the 13 channels (thesis-system.md §2.4, §1.2).

channel = trunc(1000 (raw - offset) / (max - offset)), not clamped, as the thesis recorded; column 12
is the mean of the three calibrated abduction sensors 20, 21, 22.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .glove_protocol import N_SENSORS

# The thesis' constants (Calibrator.cs at the thesis' HEAD): their one owner (the recorder, the
# synthetic demonstrator and the thesis importer's manifest all use THESIS_CALIBRATION).
# Which glove sensor feeds channels 0..11 (column 12 = mean of 20, 21, 22).
CHANNEL_SENSORS = (0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 19)
ABDUCTION_MEAN_SENSORS = (20, 21, 22)
THESIS_OFFSET = (260, 200, 400, 260, 265, 300, 280, 330, 280, 330, 300, 0, 0, 0, 0, 0, 0, 0, 0, 600, 930, 880, 770)
THESIS_MAX = (760, 490, 770, 520, 740, 700, 780, 620, 600, 600, 810) + (1000,) * 8 + (1000, 1000, 1000, 1000)
USED_SENSORS = CHANNEL_SENSORS + ABDUCTION_MEAN_SENSORS


class CalibrationError(ValueError):
    pass


@dataclass(frozen=True)
class Calibration:
    offset: tuple[float, ...]  # 23 raw values at the open hand
    max: tuple[float, ...]  # 23 raw values at the fist
    source: str = "thesis"

    def __post_init__(self) -> None:
        if len(self.offset) != N_SENSORS or len(self.max) != N_SENSORS:
            raise CalibrationError(f"calibration needs {N_SENSORS} offsets and maxima")
        span = np.asarray(self.max, float) - np.asarray(self.offset, float)
        bad = [i for i in USED_SENSORS if span[i] == 0]
        if bad:
            raise CalibrationError(f"calibration: sensors {bad} have max == offset")

    def channels(self, raw: np.ndarray) -> np.ndarray:
        """Raw sensors (..., 23) -> the 13 channels (float64, integer valued), eq. 4.4."""
        raw = np.asarray(raw, dtype=float)
        off, mx = np.asarray(self.offset, float), np.asarray(self.max, float)
        cal = np.trunc(1000.0 * (raw - off) / (mx - off))
        out = cal[..., list(CHANNEL_SENSORS)]
        abd = cal[..., list(ABDUCTION_MEAN_SENSORS)].mean(-1, keepdims=True)
        return np.concatenate([out, abd], -1)

    def raw_for(self, channels: np.ndarray) -> np.ndarray:
        """Raw sensor values (23,) whose calibrated channels come closest to `channels` (13,).

        For emulating a glove from channel scripts: the glove's integer resolution means the round
        trip is exact only up to one raw step; abduction sensors 20-22 all get the column-12 value.
        """
        ch = np.asarray(channels, dtype=float)
        off, mx = np.asarray(self.offset, float), np.asarray(self.max, float)
        raw = off.copy()
        for c, s in enumerate(CHANNEL_SENSORS):
            raw[s] = off[s] + ch[c] * (mx[s] - off[s]) / 1000.0
        for s in ABDUCTION_MEAN_SENSORS:
            raw[s] = off[s] + ch[12] * (mx[s] - off[s]) / 1000.0
        return np.clip(np.ceil(raw - 1e-9), 0, 65535).astype(np.int64)

    def to_json(self) -> dict:
        return {"offset": list(self.offset), "max": list(self.max), "source": self.source}

    @staticmethod
    def from_json(d: dict, where: str = "calibration") -> Calibration:
        try:
            return Calibration(
                tuple(float(v) for v in d["offset"]), tuple(float(v) for v in d["max"]), str(d.get("source", where))
            )
        except (KeyError, TypeError, ValueError) as e:
            raise CalibrationError(f"{where}: not a calibration ({e})") from None

    def save(self, path: str | Path) -> None:
        tmp = f"{path}.tmp"
        with open(tmp, "w") as f:
            json.dump(self.to_json(), f, indent=1)
        os.replace(tmp, path)

    @staticmethod
    def load(path: str | Path) -> Calibration:
        try:
            with open(path) as f:
                return Calibration.from_json(json.load(f), str(path))
        except json.JSONDecodeError as e:
            raise CalibrationError(f"{path}: not JSON ({e})") from None


THESIS_CALIBRATION = Calibration(tuple(float(v) for v in THESIS_OFFSET), tuple(float(v) for v in THESIS_MAX))


def calibrate(
    open_samples: np.ndarray, fist_samples: np.ndarray, base: Calibration = THESIS_CALIBRATION, min_span: float = 20.0
) -> Calibration:
    """The open-hand / fist procedure: offset = median raw with the hand open, max = median with a fist,
    for the flex, palm-arch and abduction sensors the channels use; other sensors keep `base`.

    A sensor that barely moves between the two poses (span < min_span raw units) keeps its base
    constants, so a dead sensor can never divide by ~0.
    """
    op, fi = np.median(np.asarray(open_samples, float), 0), np.median(np.asarray(fist_samples, float), 0)
    if op.shape != (N_SENSORS,) or fi.shape != (N_SENSORS,):
        raise CalibrationError(f"calibration samples must be (n, {N_SENSORS})")
    off, mx = list(base.offset), list(base.max)
    for s in USED_SENSORS:
        if abs(fi[s] - op[s]) >= min_span:
            off[s], mx[s] = float(op[s]), float(fi[s])
    return Calibration(tuple(off), tuple(mx), source="open-fist")
