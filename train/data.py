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

from mjx_scenes.frames import quat_conj, quat_mean, quat_mul, quat_rotate
from mjx_scenes.rules import GraspRules, first_release_row, sum_sensors
from record.dataset import Dataset
from record.iteration import CHANNELS, DELTA_P, N_CHANNELS, N_FEATURES, N_POSE, POSE, QUAT, iteration

WINDOW = 10
PHASE_STARTS = ("reach", "repeat", "shifted")
PHASE_SEED = {"reach": 0, "manip": 1, "all": 2}  # one random stream per phase's augmentation


@dataclass(frozen=True)
class DemoSeq:
    name: str
    rows: np.ndarray  # (n, 20) iterations
    grasp_row: int  # first manip row, -1 if never grasped
    release_row: int = -1  # first row past the thesis' release (release_row_of), -1 if none
    closing_row: int = -1  # first row of the final closing before the grasp (closing_row_of), -1 if none

    @property
    def reach(self) -> np.ndarray:
        return self.rows if self.grasp_row < 0 else self.rows[: self.grasp_row]

    @property
    def manip(self) -> np.ndarray:
        return self.rows[:0] if self.grasp_row < 0 else self.rows[self.grasp_row :]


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


def release_row_of(channels: np.ndarray, touch: np.ndarray, grasp_row: int, rules: GraspRules = GraspRules()) -> int:
    """The first row at which the VE's release rule holds (`mjx_scenes.rules.first_release_row`): the channel sum of
    the fingers that touched at the grasp (all five where the data have no touch flags, as the thesis files)
    more than `release_drop` below its value at the grasp row, or below its peak since then under
    `rules.grip_ref_tracks_peak`. -1 if never (or never grasped)."""
    if grasp_row < 0:
        return -1
    t = np.asarray(touch[grasp_row])
    fingers = (t > 0) if (t >= 0).all() and (t > 0).any() else np.ones(5, bool)
    return first_release_row(sum_sensors(np.asarray(channels, float), fingers), grasp_row, rules)


GRIP_FINGERS = np.array([True, True, False, False, False])  # thumb and index: every grasp closes them


def closing_row_of(channels: np.ndarray, grasp_row: int) -> int:
    """The first reach row of the final closing: after it the thumb + index channel sum stays more
    than a quarter of the way from its value at the start to its value at the grasp row. -1 if never grasped or the
    hand did not close (a grasp with the preshape alone)."""
    if grasp_row < 1:
        return -1
    s = sum_sensors(np.asarray(channels[: grasp_row + 1], float), GRIP_FINGERS)
    if s[-1] - s[0] < 100:  # 100 glove units over two fingers: no closing to speak of
        return -1
    below = np.flatnonzero(s < s[0] + 0.25 * (s[-1] - s[0]))
    return int(below[-1] + 1) if len(below) else 0


def grip_channels(seqs: list[DemoSeq], after: int = 2) -> np.ndarray:
    """(13,) the channels a closing closes to: per channel, the most closed over demos of the rows
    `after` rows past the grasp (the grip once settled). The most closed, not the typical: a
    finger that meets the object stops there (the haptic signal), one that does not must reach on."""
    rows = [s.rows[min(s.grasp_row + after, len(s.rows) - 1), CHANNELS] for s in seqs if s.grasp_row >= 0]
    return np.max(np.stack(rows), axis=0).astype(np.float32) if rows else np.full(N_CHANNELS, 1000.0, np.float32)


@dataclass(frozen=True)
class Keypose:
    """Where the demonstrators' hand was at an event, in the reference's body frame: the grasp against
    the object (at its grasp row), the release against the target's start pose (the manip frame's
    pose, hand or held object, at the release row). The mean over the training demos, and their
    spread: tight for the synthetic demonstrator (2-12 mm), wider for a human's."""

    pos: np.ndarray  # (3,) m
    quat: np.ndarray  # (4,) w-first
    spread_mm: float  # RMS distance of the demos' event positions from `pos`
    demos: int
    # from imported demos (record.dataset.Manifest.imported): another VE flagged their grasps, and this
    # VE's hand need not grasp there (the thesis' human demos: the nets alone grasp nearer their
    # approach); the evaluator servos to such keyposes only when asked (--keypose-imported)
    imported: bool = False

    def to_json(self) -> dict[str, Any]:
        return dict(
            pos=self.pos.tolist(),
            quat=self.quat.tolist(),
            spread_mm=round(self.spread_mm, 2),
            demos=self.demos,
            imported=self.imported,
        )

    @staticmethod
    def from_json(d: dict[str, Any] | None) -> Keypose | None:
        if not d:
            return None
        return Keypose(
            np.asarray(d["pos"], np.float32),
            np.asarray(d["quat"], np.float32),
            float(d["spread_mm"]),
            int(d["demos"]),
            bool(d.get("imported", False)),
        )


def keyposes(path: str | Path, names: list[str], manip_frame: str = "hand") -> dict[str, Keypose | None]:
    """The grasp keypose (reach net) and the release keypose (manip net) of the named demos; None for
    a phase no demo reaches. The release row: the thesis' rule (release_row_of), else the last row."""
    ds = Dataset(path)
    index = {e["name"]: i for i, e in enumerate(ds.manifest.demos)}
    grasp: list[tuple[np.ndarray, np.ndarray]] = []
    release: list[tuple[np.ndarray, np.ndarray]] = []
    for name in names:
        d = ds.load(index[name])
        g = d.grasp_row
        if g < 0:
            continue
        qo = d.object_quat[g]
        grasp.append(
            (quat_rotate(quat_conj(qo), d.hand_pos[g] - d.object_pos[g]), quat_mul(quat_conj(qo), d.hand_quat[g]))
        )
        r = release_row_of(d.channels, d.touch, g)
        r = r if r >= 0 else len(d) - 1
        p, q = (d.object_pos[r], d.object_quat[r]) if manip_frame == "object" else (d.hand_pos[r], d.hand_quat[r])
        qt = d.target_quat[0]
        release.append((quat_rotate(quat_conj(qt), p - d.target_pos[0]), quat_mul(quat_conj(qt), q)))

    def mean(ev: list[tuple[np.ndarray, np.ndarray]]) -> Keypose | None:
        if not ev:
            return None
        pos = np.stack([e[0] for e in ev])
        m = pos.mean(0)
        spread = 1000.0 * float(np.sqrt(np.mean(np.sum((pos - m) ** 2, axis=1))))
        return Keypose(
            m.astype(np.float32),
            quat_mean(np.stack([e[1] for e in ev])).astype(np.float32),
            spread,
            len(ev),
            ds.manifest.imported,
        )

    return dict(reach=mean(grasp), manip=mean(release))


def load_sequences(
    path: str | Path, convention: str = "thesis", successful_only: bool = True, manip_frame: str = "hand"
) -> list[DemoSeq]:
    """Every demo as its 20-value iterations (synthetic demos marked failed are left out)."""
    ds = Dataset(path)
    frames = ds.manifest.provenance.get("unity_frames")
    out = []
    for entry, demo in zip(ds.manifest.demos, ds):
        if successful_only and demo.info.get("success") is False:
            continue
        out.append(
            DemoSeq(
                entry["name"],
                iteration(demo, convention, frames, manip_frame).astype(np.float64),
                demo.grasp_row,
                release_row_of(demo.channels, demo.touch, demo.grasp_row),
                closing_row_of(demo.channels, demo.grasp_row),
            )
        )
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
    return np.sort(perm[n_test + n_valid :]), np.sort(perm[n_test : n_test + n_valid]), np.sort(perm[:n_test])


def check_phase_start(strategy: str) -> None:
    if strategy not in PHASE_STARTS:
        raise ValueError(f"unknown phase-start strategy {strategy!r}; choose one of {', '.join(PHASE_STARTS)}")


def prefix_from_reach(pre: Any, manip_first: Any, strategy: str, xp: Any = np) -> Any:
    """The 9 rows placed before the first manip row, from the last 9 reach rows `pre` (the rows
    before the grasp row) and the grasp row in the manip frame. The one owner of this rule: the
    trainer builds its windows and the closed loop its switch window with it, so the net's first
    manip window in the loop is the kind it learned from."""
    check_phase_start(strategy)
    if strategy == "repeat":
        return xp.broadcast_to(manip_first, pre.shape)
    if strategy == "shifted":
        return pre + xp.concatenate([xp.zeros(N_CHANNELS), manip_first[POSE] - pre[-1][POSE]])
    return pre


def manip_prefix(seq: DemoSeq, strategy: str) -> np.ndarray:
    """The 9 rows placed before the first manip row (see the module docstring)."""
    reach, manip = seq.reach, seq.manip
    check_phase_start(strategy)
    pre = reach[-(WINDOW - 1) :]
    if len(pre) == 0:
        pre = manip[:1]
    if len(pre) < WINDOW - 1:  # a very short reach: pad with its first row
        pre = np.concatenate([np.repeat(pre[:1], WINDOW - 1 - len(pre), axis=0), pre])
    return np.array(prefix_from_reach(pre, manip[0], strategy), dtype=float)  # a copy: callers may write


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
    x, y, _ = labelled_windows(seqs, phase, strategy)
    return x, y


def labelled_windows(
    seqs: list[DemoSeq], phase: str, strategy: str = "shifted", lead: int = 1, chunk: int = 1
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """`windows` and (N,) event labels: 1 where the next row is at or past the phase's event (the
    reach: the final closing; the manip: the release). lead: the pose of the label is that of the
    row `lead` rows ahead (the phase's last row where it ends sooner); the channels stay the next row's.
    chunk: y gains (chunk - 1) x 7 columns, the poses of the chunk - 1 rows after the next one (the
    phase's last row where it ends sooner), unscaled (train.models.ModelConfig.chunk)."""
    if lead < 1:
        raise ValueError(f"lead {lead}: must be at least 1 row")
    if chunk < 1 or (chunk > 1 and lead > 1):
        raise ValueError(f"chunk {chunk} (lead {lead}): a chunk is at least 1 row, and a chunked label has lead 1")
    xs, ys, ls = [], [], []
    for s in seqs:
        rows, first = phase_rows(s, phase, strategy)
        if len(rows) <= first:
            continue
        idx = np.arange(first, len(rows))
        xs.append(np.stack([rows[i - WINDOW : i] for i in idx]))
        y = rows[idx].copy()
        y[:, POSE] = rows[np.minimum(idx + lead - 1, len(rows) - 1)][:, POSE]
        ahead = [rows[np.minimum(idx + k, len(rows) - 1)][:, POSE] for k in range(1, chunk)]
        ys.append(np.concatenate([y, *ahead], axis=1))
        # the row index in the demo: manip sequences start WINDOW - 1 prefix rows before the grasp row
        demo_row = idx + (s.grasp_row - (WINDOW - 1) if phase == "manip" else 0)
        event = s.release_row if phase == "manip" else s.closing_row if phase == "reach" else -1
        ls.append(((event >= 0) & (demo_row >= event)).astype(np.float32))
    if not xs:
        return (
            np.zeros((0, WINDOW, N_FEATURES)),
            np.zeros((0, N_FEATURES + N_POSE * (chunk - 1))),
            np.zeros(0, np.float32),
        )
    return np.concatenate(xs), np.concatenate(ys), np.concatenate(ls)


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
    step_scale: np.ndarray | None = None  # (20,) residual nets: y is (next - last) / step_scale, scaled units
    train_weight: np.ndarray | None = None  # (N,) per training window (approach_weights); None: all 1


def approach_weights(events: np.ndarray, rows: int, weight: float) -> np.ndarray:
    """(N,) weights for windows whose event labels are `events` (demos' windows one after another):
    `weight` for the `rows` windows before each event's first and that first one, 1 elsewhere.

    Why: the last rows before the grasp and the release are where a few millimetres decide (the
    cube's hole has 6 mm to spare); a net fitted to the whole carry with one weight per window
    stopped the held cube 2-4 cm short of the demos' release pose in closed loop and let go there.
    Measured (main job's cube demos, 5 seeds x 64 held-out spawns, CPU MuJoCo): weight 5 over 5 rows
    132/320 against 73/320; the closed-loop design's default (train.experiment.grounded)."""
    w = np.ones(len(events), np.float32)
    starts = np.flatnonzero((events[1:] > 0.5) & (events[:-1] < 0.5)) + 1
    for s in starts:
        idx = np.arange(max(0, s - rows), s + 1)
        idx = idx[(events[idx] < 0.5) | (idx == s)]  # never into the last demo's own event rows
        w[idx] = weight
    return w


RESIDUAL = np.zeros(N_FEATURES, bool)
RESIDUAL[POSE] = True  # the values a residual net predicts as a step (the channels stay absolute)


def step_scale_of(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Per feature, the spread of one step (next row - last window row) over scaled training windows,
    floored so that features that never move do not blow up; 1 where not residual."""
    if len(x) == 0:
        return np.ones(N_FEATURES, np.float32)
    s = np.maximum(np.nanstd(y[:, :N_FEATURES] - x[:, -1], axis=0), 1e-3)  # NaN: unlabelled (far_negatives)
    return np.where(RESIDUAL, s, 1.0).astype(np.float32)


def to_absolute(pred: Any, x: Any, step_scale: Any, xp: Any = np) -> Any:
    """A net's scaled output -> the next iteration, scaled (residual values are a step from the
    window's last row)."""
    if step_scale is None:
        return pred
    return xp.where(xp.asarray(RESIDUAL), x[..., -1, :] + pred * step_scale, pred)


def next_from_lead(out: Any, last: Any, lead: int, xp: Any = np) -> Any:
    """The next iteration from a prediction of the pose `lead` rows ahead: 1/lead of the way there
    (the channels are the next row's already). At a steady speed that is the demos' own step; an
    error of the far prediction reaches the hand divided by `lead`, so it compounds that much less
    when the loop feeds the hand's pose back. The loop re-predicts every step (receding horizon)."""
    if lead == 1:
        return out
    # q and -q are one rotation: blend from the last row's quaternion on the prediction's side
    flip = xp.where(xp.sum(out[..., QUAT] * last[..., QUAT], axis=-1, keepdims=True) < 0, -1.0, 1.0)
    last = xp.concatenate([last[..., : QUAT.start], last[..., QUAT] * flip], axis=-1)
    pose = xp.asarray(np.arange(N_FEATURES) >= N_CHANNELS)
    return xp.where(pose, last + (out - last) / lead, out)


def chunk_divisor(chunk: int, step_scale: Any, xp: Any = np) -> Any:
    """(chunk - 1, 7): a residual chunk's unit per later row, k + 1 steps' spread for the row k + 1
    ahead, so that each pose of the chunk is learnt at the scale of one step (a steady speed gives
    one value for all of them)."""
    k = xp.arange(2, chunk + 1, dtype=xp.float32)[:, None]
    return k * xp.asarray(step_scale)[POSE][None]


def chunk_to_absolute(pred: Any, x: Any, step_scale: Any, xp: Any = np) -> Any:
    """(B, chunk - 1, 7) scaled chunk outputs -> the poses of the rows after the next, scaled."""
    if step_scale is None:
        return pred
    return x[..., -1, None, POSE] + pred * chunk_divisor(pred.shape[-2] + 1, step_scale, xp)


def label_shift_of_last_row(shift: Any, step_scale: Any, chunk: int, event_head: bool, xp: Any = np) -> Any:
    """(B, label columns): how a residual label changes when the window's last row moves by `shift`
    (B, 20), scaled (the trainer's input noise): each step is measured from that row."""
    it = xp.where(xp.asarray(RESIDUAL), -shift / xp.asarray(step_scale), 0.0)
    parts = [it] + ([xp.zeros_like(it[:, :1])] if event_head else [])
    if chunk > 1:
        parts.append((-shift[:, None, POSE] / chunk_divisor(chunk, step_scale, xp)).reshape(shift.shape[0], -1))
    return xp.concatenate(parts, axis=1)


def held_until_release(seq: DemoSeq, hold: int) -> DemoSeq:
    """The demo as the closed loop meets it at the release: its rows end with the last held row
    (the object still in the hand, at rest where it is let go) repeated `hold` times, each past the
    release (an event label of 1, a pose label of "stay"). The rows after the release in the demo
    (the let-go object falling into the slot: 12 mm in one row for the synthetic cube) are gone; as
    labels they taught the manip net that the next pose of a held object at its release pose is
    lower down, and its event head that "release now" looks like an object already lying in its goal.
    The loop never runs the net past the release. Demos without a release, or hold < 1: unchanged.
    Measured (main job's cube demos, seed 0, hold 5): 0/64 against 5/64; the held cube stopped 8-10 cm
    short and stayed (a still window now meant "stay"). Off by default."""
    if hold < 1 or seq.grasp_row < 0 or seq.release_row <= seq.grasp_row:
        return seq
    held = seq.rows[: seq.release_row]
    rows = np.concatenate([held, np.repeat(held[-1:], hold, axis=0)])
    return DemoSeq(seq.name, rows, seq.grasp_row, seq.release_row, seq.closing_row)


def far_negatives(
    x: np.ndarray, y: np.ndarray, events: np.ndarray, copies: int, radius: tuple[float, float], rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Unscaled windows `x` (N, 10, 20), labels `y` (N, C) and event labels (N,) with, for each
    window labelled 1, `copies` copies moved as a whole by a random offset of `radius` (min, max) m in
    position: the same motion elsewhere, labelled 0, with no pose or channel label (NaN, which the
    loss leaves out: where the hand should go from there the demos do not say).

    Why: in the demos the hand (reaching) or the held object (placing) is still only where the event
    happens, so an event head can learn "still" instead of "still here". Measured in closed loop (the
    cube, CPU): the object came to rest 3-4 cm short of the demos' release pose and the head let go
    there (p 0.5-0.75): on the slot's rim. With 4 copies the heads refused there (p 0.17 at 2 cm), but
    the pose net did not bring the object nearer: 0/128 against 19/128 (2 seeds). Off by default."""
    pos = np.flatnonzero(events > 0.5)
    if copies < 1 or len(pos) == 0:
        return x, y, events
    src = np.repeat(pos, copies)
    d = rng.normal(size=(len(src), 3))
    d *= (rng.uniform(radius[0], radius[1], len(src)) / np.linalg.norm(d, axis=1))[:, None]
    xn = x[src].copy()
    xn[:, :, DELTA_P] += d[:, None, :]
    yn = np.full((len(src), y.shape[1]), np.nan)
    return np.concatenate([x, xn]), np.concatenate([y, yn]), np.concatenate([events, np.zeros(len(src), events.dtype)])


def phase_data(
    seqs: list[DemoSeq],
    parts: dict[str, np.ndarray],
    phase: str,
    strategy: str,
    event_head: bool = False,
    residual: bool = False,
    lead: int = 1,
    chunk: int = 1,
    release_hold: int = 0,
    negatives: int = 0,
    negative_radius: tuple[float, float] = (0.015, 0.06),
    seed: int = 0,
    approach: tuple[int, float] = (0, 1.0),
) -> PhaseData:
    """event_head: y gains a 21st column, the event label (unscaled 0/1). residual: y's 20
    values are the step from the window's last row, in units of the training steps' spread.
    lead: the label's pose is `lead` rows ahead (train.models.ModelConfig.lead). chunk: the poses of
    the chunk - 1 rows after the next follow (after the event label), residual as `chunk_divisor` says.
    release_hold: the manip phase's demos end held at their release (`held_until_release`).
    negatives: each event-labelled training window gains that many `far_negatives` (seeded by `seed`).
    approach: (rows, weight) of `approach_weights` for the training windows; (0, 1.0): all weigh 1."""
    if phase == "manip" and release_hold > 0:
        seqs = [held_until_release(s, release_hold) for s in seqs]
    train = [seqs[i] for i in parts["train"]]
    sc = Scaler.fit(scaler_rows(train, phase))
    lo, span = sc.lo[POSE], sc.span[POSE]
    x, y, ahead, events = {}, {}, {}, {}
    for name, idx in parts.items():
        xi, yi, events[name] = labelled_windows([seqs[i] for i in idx], phase, strategy, lead, chunk)
        if name == "train" and event_head and negatives > 0:
            xi, yi, events[name] = far_negatives(
                xi, yi, events[name], negatives, negative_radius, np.random.default_rng([seed, PHASE_SEED[phase]])
            )
        x[name] = sc.scale(xi).astype(np.float32)
        y[name] = sc.scale(yi[:, :N_FEATURES]).astype(np.float32)
        ahead[name] = ((yi[:, N_FEATURES:].reshape(len(yi), chunk - 1, N_POSE) - lo) / span).astype(np.float32)
    step = step_scale_of(x["train"], y["train"]) if residual else None
    for name in y:
        if residual:
            y[name] = np.where(RESIDUAL, (y[name] - x[name][:, -1]) / step, y[name]).astype(np.float32)
            ahead[name] = ((ahead[name] - x[name][:, -1, None, POSE]) / chunk_divisor(chunk, step)).astype(np.float32)
        cols = [y[name]] + ([events[name][:, None]] if event_head else []) + [ahead[name].reshape(len(y[name]), -1)]
        y[name] = np.concatenate(cols, axis=1).astype(np.float32)
    weight = approach_weights(events["train"], *approach) if approach[0] > 0 and approach[1] != 1.0 else None
    return PhaseData(sc, x, y, step, weight)
