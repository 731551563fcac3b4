"""Closed-loop policies as functions the evaluator takes (Brax's `eval_policy_fn`): a new policy
family plugs in here and needs no new evaluator.

A policy is a hashable object (it keys the compiled program) with two pure functions of arrays:

* `init(params, win0) -> carry`: the policy's own state from an env's start window;
* `act(params, carry, obs) -> (Command, carry)`: once per 0.2 s control step, the wrist pose and
  13 glove channels to apply, from what the env measured after the last step.

`params` is a pytree of the trained numbers (`PolicyArrays`), passed as a program argument so runs
that differ only in trained numbers share one compile. The same functions run batched in MJX
(vmapped) and one env at a time in the CPU MuJoCo reference (jitted), so the two evaluators cannot
drift apart.

Two families over the same trained pair of nets (reach, manip):

* `ThesisLoop`: the thesis' online loop. Each step the net of the current phase predicts the next
  iteration from its window; the prediction's pose becomes a wrist target through the current
  reference, its channels are the glove command, and the measured iteration (the pose reached, the
  channels asked for) joins the window. The release happens when the predicted channels of the
  frozen fingers drift 1000 below the grip reference S0, the tightest grip since the grasp (the VE's rule).
* `GroundedLoop` (the default): the same nets and windows; the two moments where a drifting
  regression fails in closed loop become decisions of the nets' event heads (train.models):
  1. reaching, the wrist follows the reach net and the fingers keep their start preshape until the
     reach net decides to close; then the wrist holds still and the fingers close towards the
     training demos' grip (half the remaining way each step), each finger stopping once it touches
     the object (the haptic signal, as the demonstrator's fingers did), until the grasp fires. The
     channels are then no longer an echo of the net's own outputs, which compounded (a gain above 1
     a step: the hand closed early and far from the object);
  2. after the grasp the fingers keep the grip they closed with until the manip net decides to
     let go, then open to the most open channels of its data, and below them where the grip was
     too light for those to end 1000 under it (`mjx_scenes.rules.letting_go_channels`): the
     release is a decision, not an MSE drift of the channels 1000 below the grip;
  3. once released, the wrist holds still (the demonstrations end at the release; the nets never
     saw what comes after, and a wandering open hand knocks the placed object);
  4. the keypose servo: near the demos' grasp pose (in the object's frame) and release pose (in the
     target's), learnt from the training demos (train.data.keyposes), the wrist goes there, and a
     hand arrived there and still decides the event. Reaching, the wrist goes where the net says
     and the object stands still, so the reach is the net's own autoregression; its fixed point was
     centimetres off the grasp (and circled there) for every task but the cube.
  The poses the nets predict are clipped to the range they were trained on.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, NamedTuple, Protocol

import jax
import jax.numpy as jnp

from mjx_scenes.control import Command
from mjx_scenes.frames import IDENTITY_QUAT, quat_conj, quat_mul, quat_rotate, quat_slerp
from mjx_scenes.rules import FINGER_CHANNEL_MATRIX, letting_go_channels
from record.iteration import CHANNELS, N_CHANNELS, N_POSE, POSE, hand_pose_from_iteration, iteration_from_poses
from train.data import WINDOW, chunk_to_absolute, next_from_lead, prefix_from_reach, to_absolute
from train.models import ModelConfig, build, event_logit, predict, predict_chunk

from .flags import KEYPOSE_DEFAULT, POLICIES, check_keypose


class Observation(NamedTuple):
    """What an env measured after a control step (per env; batched under vmap)."""

    hand_pos: Any  # (3,) world
    hand_quat: Any  # (4,) world, w-first
    obj_pos: Any
    obj_quat: Any
    grasped: Any  # bool: the grasp fired during the last control step
    held: Any  # bool: the object is attached to the hand now
    touch: Any  # (5,) bool: the haptic signal
    channels: Any  # (13,) the glove channels applied in the last step


class PolicyFn(Protocol):
    name: str

    def init(self, params: Any, win0: Any) -> Any: ...

    def act(self, params: Any, carry: Any, obs: Observation) -> tuple[Command, Any]: ...


def net_outputs(cfg: ModelConfig, params: Any, lo: Any, span: Any, step: Any, win: Any) -> tuple[Any, Any, Any]:
    """One window (10, 20) -> the next iteration, unscaled (the Scaler's arithmetic, traceable; a
    residual net's step added to the last row), the release head's logit (-1e9 without one), and the
    (chunk, 7) poses it predicts for the next `cfg.chunk` rows (the first is the next iteration's)."""
    x = ((win - lo) / span)[None].astype(jnp.float32)
    raw = build(cfg).apply(params, x)
    st = step if cfg.residual else None
    out = to_absolute(predict(cfg, raw)[0], x[0], st, jnp) * span + lo
    out = next_from_lead(out, win[-1], cfg.lead, jnp)
    later = chunk_to_absolute(predict_chunk(cfg, raw)[0], x[0], st, jnp) * span[POSE] + lo[POSE]
    return out, event_logit(cfg, raw)[0], jnp.concatenate([out[None, POSE], later], axis=0)


def net_output(cfg: ModelConfig, params: Any, lo: Any, span: Any, step: Any, win: Any) -> tuple[Any, Any]:
    """`net_outputs` without the chunk: the next iteration and the release logit."""
    return net_outputs(cfg, params, lo, span, step, win)[:2]


def ensemble_plan(plan: Any, weight: Any, chunk: Any, valid: Any) -> tuple[Any, Any, Any]:
    """ACT's temporal ensembling, one control step: the running sums of the poses predicted for the
    next rows (`plan` (C, 7), `weight` (C,)) move on a row, the new chunk (C, 7; `valid` (C,) masks a
    shorter net's padding) joins them, and the pose for the next row is the mean of every prediction
    made for it (its rotation: the sign-aligned quaternion mean, renormalised)."""
    plan = jnp.concatenate([plan[1:], jnp.zeros_like(plan[:1])])
    weight = jnp.concatenate([weight[1:], jnp.zeros_like(weight[:1])])
    q = chunk[:, 3:]
    q = jnp.where(jnp.sum(q * plan[:, 3:], axis=-1, keepdims=True) < 0, -q, q)
    plan = plan + valid[:, None] * jnp.concatenate([chunk[:, :3], q], axis=1)
    weight = weight + valid
    mean = plan[0] / jnp.maximum(weight[0], 1e-9)
    quat = mean[3:] / jnp.maximum(jnp.linalg.norm(mean[3:]), 1e-9)
    return jnp.concatenate([mean[:3], quat]), plan, weight


def switch_window(win: Any, it_manip: Any, strategy: str, xp: Any = jnp) -> Any:
    """The manip net's first window at the grasp, built as the trainer builds it: the phase-start
    prefix of the 9 rows before the grasp row, then the grasp row in the manip frame."""
    return xp.concatenate([prefix_from_reach(win[1:], it_manip, strategy, xp), it_manip[None]], axis=0)


class LoopCarry(NamedTuple):
    win: Any  # (10, 20) the current net's window
    phase: Any  # bool: manipulating (the grasp fired)
    fresh: Any  # bool: no step taken yet (the start window is already complete)
    grip: Any  # (13,) the channels at the grasp
    close: Any  # bool: the closing was decided (reach)
    release: Any  # bool: the release was decided (manip)
    hold_pos: Any  # (3,) the wrist pose held since the last decision
    hold_quat: Any  # (4,)
    rel_pos: Any  # (3,) the object in the hand frame at the grasp (manip_frame "object")
    rel_quat: Any  # (4,)
    last_hand: Any  # (3,) the hand's and the object's positions a step ago (is it still moving?)
    last_obj: Any
    plan: Any  # (C, 7) chunked nets: the sums of the poses predicted for the next C rows (ensemble_plan)
    plan_weight: Any  # (C,) how many predictions each sum holds
    armed: Any  # (2,) bool: the close, the release was decided and latched (GroundedLoop.latch_close, latch_release)


@dataclass(frozen=True)
class ThesisLoop:
    """The thesis' online loop (see the module docstring)."""

    reach_cfg: ModelConfig
    manip_cfg: ModelConfig
    convention: str
    phase_start: str
    manip_frame: str = "hand"  # whose pose the manip net's iterations give (record.iteration)
    # Chunked nets (train.models.ModelConfig.chunk): execute the mean of every chunk's prediction for
    # the step (ACT's temporal ensembling) rather than the newest window's next pose. Measured on the
    # main job's cube demos, 32 training starts: ensembled 0/32 (the carry slows and stops 8-24 cm
    # short: the far predictions' shrinkage reaches the hand), the newest prediction 18/32 (the
    # chunk then only shapes what the net learnt; from held-out starts that net is no better than
    # an unchunked one). Off by default.
    temporal_ensemble: bool = False
    name: str = "thesis"

    def init(self, params: Any, win0: Any) -> LoopCarry:
        f = jnp.float32
        no, one = jnp.asarray(False), jnp.asarray(IDENTITY_QUAT, f)
        far = jnp.full(3, 1e3, f)
        return LoopCarry(
            win0.astype(f),
            no,
            jnp.asarray(True),
            jnp.zeros(N_CHANNELS, f),
            no,
            no,
            jnp.zeros(3, f),
            one,
            jnp.zeros(3, f),
            one,
            far,
            far,
            jnp.zeros((self.n_plan, N_POSE), f),
            jnp.zeros(self.n_plan, f),
            jnp.zeros(2, bool),
        )

    @property
    def n_plan(self) -> int:
        """The rows ahead the chunked nets predict (1: no chunks, each step acts on its own prediction)."""
        return max(self.reach_cfg.chunk, self.manip_cfg.chunk)

    def observe(self, a: Any, c: LoopCarry, obs: Observation) -> LoopCarry:
        """The measured iteration joins the window (in the manip frame once grasped; at the grasp the
        window is rebuilt by the phase start)."""
        conv = self.convention
        it_r = iteration_from_poses(
            obs.channels, obs.hand_pos, obs.hand_quat, obs.obj_pos, obs.obj_quat, a.c_obj, conv, jnp
        )
        m_pos, m_quat = (obs.obj_pos, obs.obj_quat) if self.manip_frame == "object" else (obs.hand_pos, obs.hand_quat)
        it_m = iteration_from_poses(obs.channels, m_pos, m_quat, a.target_pos, a.target_quat, a.c_tgt, conv, jnp)
        switch = obs.grasped & ~c.phase & ~c.fresh
        phase = c.phase | switch
        normal = jnp.concatenate([c.win[1:], jnp.where(phase, it_m, it_r)[None]], axis=0)
        win = jnp.where(c.fresh, c.win, jnp.where(switch, switch_window(c.win, it_m, self.phase_start), normal))
        grip = jnp.where(switch, obs.channels, c.grip)
        rel_quat = quat_mul(quat_conj(obs.hand_quat, jnp), obs.obj_quat, jnp)
        rel_pos = quat_rotate(quat_conj(obs.hand_quat, jnp), obs.obj_pos - obs.hand_pos, jnp)
        return c._replace(
            win=win.astype(c.win.dtype),
            phase=phase,
            fresh=jnp.asarray(False),
            grip=grip,
            rel_pos=jnp.where(switch, rel_pos, c.rel_pos),
            rel_quat=jnp.where(switch, rel_quat, c.rel_quat),
            # a new phase, a new frame: the reach net's plans do not carry over
            plan=jnp.where(switch, 0.0, c.plan),
            plan_weight=jnp.where(switch, 0.0, c.plan_weight),
        )

    def predict_all(self, a: Any, c: LoopCarry) -> tuple[Any, Any, Any, Any]:
        """The current phase's net: the next iteration, the event logit, its chunk padded to (C, 7)
        and the chunk's valid rows (C,)."""
        n = self.n_plan

        def one(cfg: ModelConfig, params: Any, lo: Any, span: Any, step: Any) -> tuple[Any, Any, Any, Any]:
            it, z, chunk = net_outputs(cfg, params, lo, span, step, c.win)
            pad = jnp.broadcast_to(chunk[-1:], (n - cfg.chunk, N_POSE))
            return it, z, jnp.concatenate([chunk, pad]), jnp.arange(n) < cfg.chunk

        m = one(self.manip_cfg, a.manip, a.manip_lo, a.manip_span, a.manip_step)
        r = one(self.reach_cfg, a.reach, a.reach_lo, a.reach_span, a.reach_step)
        return tuple(jnp.where(c.phase, mi, ri) for mi, ri in zip(m, r))

    def predict(self, a: Any, c: LoopCarry) -> tuple[Any, Any]:
        return self.predict_all(a, c)[:2]

    def planned(self, a: Any, c: LoopCarry) -> tuple[Any, Any, LoopCarry]:
        """The next iteration and event logit; with chunked nets its pose is the temporal ensemble."""
        it, z, chunk, valid = self.predict_all(a, c)
        if self.n_plan == 1 or not self.temporal_ensemble:
            return it, z, c
        pose, plan, weight = ensemble_plan(c.plan, c.plan_weight, chunk, valid.astype(chunk.dtype))
        return jnp.concatenate([it[: POSE.start], pose]), z, c._replace(plan=plan, plan_weight=weight)

    def frame_pose(self, a: Any, c: LoopCarry, it: Any, obs: Observation) -> tuple[Any, Any]:
        """The world pose an iteration asks for: the hand's while reaching; after the grasp the manip
        frame's (the hand's, or the held object's)."""
        ref_pos, ref_quat = self.reference(a, c, obs)
        c_ref = jnp.where(c.phase, a.c_tgt, a.c_obj)
        return hand_pose_from_iteration(it, ref_pos, ref_quat, c_ref, self.convention, jnp)

    def reference(self, a: Any, c: LoopCarry, obs: Observation) -> tuple[Any, Any]:
        """The current phase's reference pose: the object reaching, the target's start pose after."""
        return jnp.where(c.phase, a.target_pos, obs.obj_pos), jnp.where(c.phase, a.target_quat, obs.obj_quat)

    def to_hand(self, c: LoopCarry, p: Any, q: Any) -> tuple[Any, Any]:
        """The wrist pose that puts the manip frame at (p, q)."""
        if self.manip_frame != "object":
            return p, q
        q_h = quat_mul(
            q, quat_conj(c.rel_quat, jnp), jnp
        )  # the held object's pose asked for: the hand that puts it there
        p_h = p - quat_rotate(q_h, c.rel_pos, jnp)
        return jnp.where(c.phase, p_h, p), jnp.where(c.phase, q_h, q)

    def wrist(self, a: Any, c: LoopCarry, it: Any, obs: Observation) -> tuple[Any, Any]:
        return self.to_hand(c, *self.frame_pose(a, c, it, obs))

    def act(self, a: Any, carry: LoopCarry, obs: Observation) -> tuple[Command, LoopCarry]:
        it, _, c = self.planned(a, self.observe(a, carry, obs))
        hp, hq = self.wrist(a, c, it, obs)
        return Command(hp, hq, it[CHANNELS]), c


@dataclass(frozen=True)
class GroundedLoop(ThesisLoop):
    """The default closed loop (see the module docstring)."""

    threshold: float = 0.5  # the event heads' probability that decides
    close_rate: float = 0.5  # share of the way to the grip closed per step once closing
    # an event fires once the hand (reaching) or the held object has come to rest: moved less than
    # this in the last step. The demonstrators stop, then close; stop, then let go (the synthetic
    # cube demos hold still two rows at 3.6 cm above the slot); a net's rising probability alone
    # let go while still descending, 6-7 cm up, onto the slot's rim.
    settle: float = 0.003  # m per control step (1.5 cm/s)
    # latch: the event head's decision is kept once made, and the wrist holds from it until the
    # hand (reaching) or the held object has settled, then the event fires. Without it a decision
    # made while the hand still moves is lost when the probability falls again, and some nets circle
    # the object or the target (approach, overshoot, back off). Measured (main job's cube demos, 4
    # seeds x 64): latching the close grasps where one seed circled, and that seed then never lets go
    # (52 -> 52 successes); latching the release too lets go where the head first passes the
    # threshold, short of the slot (52 -> 34). Both off.
    latch_close: bool = False
    latch_release: bool = False
    # The keypose servo: where the event happens is known from the demos (train.data.keyposes: the
    # hand's pose at the grasp in the object's frame, at the release in the target's, 2-12 mm of spread
    # over the synthetic demos). Within `keypose_far` of it the wrist blends from the net's pose to the
    # keypose, fully from `keypose_near`; arrived within `keypose_arrive` and still, the event is decided
    # (as the head would). Why: the reach is the net's own autoregression (the wrist goes where it is
    # told and the object stands still), and its fixed point need not be the grasp: a hammer net settled
    # 3 cm off the handle in every env (object frame [-30, 1, 13] mm) and circled there (±4 cm, period
    # ~28 steps); the fingers then closed on air. keypose_far 0: off (the nets alone).
    keypose_far: float = KEYPOSE_DEFAULT[0]  # m (eval.flags owns the defaults: the CLI parses them without mujoco)
    keypose_near: float = KEYPOSE_DEFAULT[1]
    keypose_arrive: float = KEYPOSE_DEFAULT[2]  # 0: the heads alone decide
    name: str = "grounded"

    def keypose(self, a: Any, c: LoopCarry, obs: Observation) -> tuple[Any, Any, Any]:
        """The current phase's keypose in the world, and whether there is one to servo to."""
        ref_pos, ref_quat = self.reference(a, c, obs)
        key = jnp.where(c.phase, a.manip_key, a.reach_key)
        on = (jnp.where(c.phase, a.key_on[1], a.key_on[0]) > 0) & (self.keypose_far > 0)
        return ref_pos + quat_rotate(ref_quat, key[:3], jnp), quat_mul(ref_quat, key[3:], jnp), on

    def servo(self, p: Any, q: Any, kp: Any, kq: Any, on: Any) -> tuple[Any, Any]:
        """The net's frame pose (p, q) blended towards the keypose (kp, kq) by how near it is."""
        far, near = self.keypose_far, self.keypose_near
        w = jnp.where(on, jnp.clip((far - jnp.linalg.norm(p - kp)) / max(far - near, 1e-9), 0.0, 1.0), 0.0)
        return p + w * (kp - p), quat_slerp(q, kq, w, jnp)

    def act(self, a: Any, carry: LoopCarry, obs: Observation) -> tuple[Command, LoopCarry]:
        it, z, c = self.planned(a, self.observe(a, carry, obs))
        lo = jnp.where(c.phase, a.manip_lo, a.reach_lo)
        it = jnp.clip(it, lo, lo + jnp.where(c.phase, a.manip_span, a.reach_span))
        kp, kq, on = self.keypose(a, c, obs)
        hp, hq = self.to_hand(c, *self.servo(*self.frame_pose(a, c, it, obs), kp, kq, on))
        # where the manip frame is against the phase's keypose: arrived within keypose_arrive decides the
        # event; with a keypose the heads decide only within keypose_far of it (on a hammer spawned turned
        # 30 deg the manip net's first window was new to it, and its release head fired at the grasp + 1)
        frame_pos = jnp.where(c.phase & (self.manip_frame == "object"), obs.obj_pos, obs.hand_pos)
        to_key = jnp.linalg.norm(frame_pos - kp)
        arrived = on & (self.keypose_arrive > 0) & (to_key < self.keypose_arrive)
        fire = (jax.nn.sigmoid(z) > self.threshold) & (~on | (to_key < self.keypose_far))
        still = lambda now, last: jnp.sum((now - last) ** 2) < self.settle**2  # noqa: E731
        latch = jnp.asarray([self.latch_close, self.latch_release])
        armed = c.armed | (latch & jnp.stack([~c.phase & fire, c.phase & fire]))
        decided = armed | jnp.stack([fire, fire]) | arrived
        close = c.close | (~c.phase & decided[0] & still(obs.hand_pos, c.last_hand))
        release = c.release | (c.phase & decided[1] & still(obs.obj_pos, c.last_obj))
        # closing, a finger that touches the object stops (the haptic signal), the others close on
        touching = (obs.touch.astype(jnp.float32) @ jnp.asarray(FINGER_CHANNEL_MATRIX, jnp.float32)) > 0
        closing = obs.channels + self.close_rate * (a.grip - obs.channels)
        reach_ch = jnp.where(close & ~touching, closing, obs.channels)
        manip_ch = jnp.where(release, letting_go_channels(c.grip, a.manip_lo[CHANNELS], xp=jnp), c.grip)
        ch = jnp.where(c.phase, manip_ch, reach_ch)
        # the wrist holds from a decision on: where it was when the closing, then the release, was
        # decided (latched: when the head decided; else when the event fired)
        holding = lambda cl, rel, arm: ((cl | arm[0]) & ~c.phase) | rel | (arm[1] & c.phase)  # noqa: E731
        held = holding(close, release, armed)
        newly = held & ~holding(c.close, c.release, c.armed)
        hold_pos = jnp.where(newly, obs.hand_pos, c.hold_pos)
        hold_quat = jnp.where(newly, obs.hand_quat, c.hold_quat)
        hp, hq = jnp.where(held, hold_pos, hp), jnp.where(held, hold_quat, hq)
        return Command(hp, hq, ch), c._replace(
            close=close,
            release=release,
            hold_pos=hold_pos,
            hold_quat=hold_quat,
            last_hand=obs.hand_pos,
            last_obj=obs.obj_pos,
            armed=armed,
        )


def make_policy(
    name: str,
    reach_cfg: ModelConfig,
    manip_cfg: ModelConfig,
    convention: str,
    phase_start: str,
    manip_frame: str = "hand",
    threshold: float = GroundedLoop.threshold,
    temporal_ensemble: bool = False,
    latch: tuple[bool, bool] = (False, False),
    keypose: tuple[float, float, float] | None = None,
) -> ThesisLoop:
    """latch: (close, release) decisions kept once made (GroundedLoop.latch_close, latch_release).
    keypose: (far, near, arrive) of the grounded loop's keypose servo; None: its defaults."""
    if name == "thesis":
        if any(latch):
            raise ValueError("--latch-close / --latch-release: only the grounded loop decides by event heads")
        if keypose is not None:
            raise ValueError("--keypose: only the grounded loop servos to the demos' keyposes")
        return ThesisLoop(reach_cfg, manip_cfg, convention, phase_start, manip_frame, temporal_ensemble)
    if name == "grounded":
        if not 0.0 < threshold < 1.0:
            raise ValueError(f"event threshold {threshold}: must be a probability strictly between 0 and 1")
        far, near, arrive = KEYPOSE_DEFAULT if keypose is None else keypose
        check_keypose(far, near, arrive)
        return GroundedLoop(
            reach_cfg,
            manip_cfg,
            convention,
            phase_start,
            manip_frame,
            temporal_ensemble,
            threshold=threshold,
            latch_close=bool(latch[0]),
            latch_release=bool(latch[1]),
            keypose_far=float(far),
            keypose_near=float(near),
            keypose_arrive=float(arrive),
        )
    raise ValueError(f"unknown policy {name!r}; choose one of {', '.join(POLICIES)}")


def default_policy(manip_cfg: ModelConfig) -> str:
    """The grounded loop where the nets have event heads to decide with, else the thesis'."""
    return "grounded" if manip_cfg.event_head else "thesis"


__all__ = [
    "POLICIES",
    "WINDOW",
    "GroundedLoop",
    "LoopCarry",
    "Observation",
    "PolicyFn",
    "ThesisLoop",
    "default_policy",
    "ensemble_plan",
    "make_policy",
    "net_output",
    "net_outputs",
    "switch_window",
]
