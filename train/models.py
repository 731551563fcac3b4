"""The networks: one interface, window (B, 10, 20) scaled in, next iteration (B, 20) scaled out.

* `thesis_lstm`: one LSTM layer (hidden 3280 in the thesis, Table 4.3) and a dense output.
* `mlp1`: an MLP on the current iteration only; `mlp5`: on the last 5 (Zhang et al.).
* `bc_rnn`: robomimic-style BC-RNN, 2 x 400 LSTM, a dense head or a 5-mode Gaussian mixture (NLL).
The single-LSTM-without-phase-split baseline is `thesis_lstm` trained on whole demos (config).
All are flax linen modules, so `model.apply(params, x)` runs inside jax.jit / lax.scan.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import flax.linen as nn
import jax
import jax.numpy as jnp

from .data import N_FEATURES
from record.iteration import CHANNELS, N_POSE

MODEL_KINDS = ("thesis_lstm", "mlp1", "mlp5", "bc_rnn")
INPUTS = ("all", "pose")


@dataclass(frozen=True)
class ModelConfig:
    kind: str = "thesis_lstm"
    hidden: int = 3280  # LSTM units (thesis_lstm, bc_rnn) or MLP width
    layers: int = 1  # LSTM layers (bc_rnn: 2) or MLP hidden layers
    gmm_modes: int = 0  # bc_rnn: > 0 = Gaussian-mixture head trained by negative log-likelihood
    min_std: float = 1e-3
    # One more output: the logit of "release now" (the demo's next row is past its release), trained
    # by cross-entropy beside the iteration. The closed loop then opens the hand on a decision, not
    # when the predicted channels happen to drift 1000 below the grip reference (the thesis' MSE release).
    event_head: bool = False
    # Predict the step to the next iteration (in units of the training steps' spread per feature,
    # PhaseData.step_scale) instead of the next iteration itself. At 5 Hz a hand moving 9 cm/s
    # changes its 20 values by a few % of their range per step: a net fitting absolute values by MSE
    # learns "the same again" and loses the motion in the closed loop (the hand stalls while the
    # fingers close); a residual net fits the motion at its own scale.
    # (only the 7 pose values: the channels stay absolute, they hold still for most of a demo)
    residual: bool = False
    # "all" 20 values in, or "pose": the channels' own history is hidden from the net (zeroed), so
    # the fingers close as a function of where the hand is, not of what the net said last: fed back
    # in a closed loop, a channel echo with a gain above 1 compounds (+45 a step, grasping early).
    inputs: str = "all"
    event_weight: float = 0.1  # the cross-entropy's weight against the iteration loss
    # The window rows the net sees, the newest last (1..10); the older rows are replaced by the oldest
    # seen one, so the window's shape (and the thesis' 10-iteration interface) stays. With 10 the net
    # can read the hand's velocity off its history and copy it ("copycat": min-jerk demos move much
    # as they moved a step ago); in the closed loop a slight under-estimate then compounds into a
    # crawl (the cube carried at 3.5 mm a step where the demos move 15). With 1 the net is a
    # function of where the hand and the object are: a vector field that the demos' paths define.
    history: int = 10
    # The label's pose is the demo's `lead` rows ahead, and the closed loop moves 1/lead of the way
    # there each step (train.data.next_from_lead): a one-step residual's small bias compounds through
    # the fed-back pose (the carry sagged into the slot's rim); a far target divides it by `lead`.
    lead: int = 1
    # Members of an ensemble: that many nets of this architecture, initialised apart and trained side
    # by side on the same windows (one vmapped program); the prediction and the event logit are their
    # mean. A candidate against the seed lottery of closed-loop success (120 synthetic cube demos, 48
    # spawns over 12 held-out starts: 14 and 5 successes for seeds 0 and 1), measured: 3 members gave
    # 6 and 9, so it is not the default (benchmarks/results/closed_loop/candidates_cpu.json).
    members: int = 1
    # Action chunking (ACT, Zhao et al. 2023): the net also predicts the poses of the chunk - 1 rows
    # after the next one, and the closed loop executes, each step, the mean of every prediction made
    # for that step by the last `chunk` windows (temporal ensembling, eval.policies). The demos pause
    # (the synthetic cube demos hold still for two rows at the grasp, then accelerate from 1 mm a
    # step); a one-step net that reads its speed off the window then stalls there or crawls, while
    # a chunk predicted at the pause already holds the lift that follows it. 1 = off (the default:
    # measured on the main job's data, 3 seeds, the manip net's chunks gained from the training
    # starts, 34/96 against 18/96, and lost from the held-out ones, 49/192 against 62/192: they fit
    # the training trajectories; benchmarks/results/closed_loop/candidates_cpu.json).
    chunk: int = 1


def visible(x: jnp.ndarray, inputs: str, history: int) -> jnp.ndarray:
    """The (B, 10, 20) window as the net sees it: the masked inputs and the last `history` rows."""
    h = x * input_mask(inputs)
    if not 1 <= history <= x.shape[1]:
        raise ValueError(f"model history {history}: must be 1..{x.shape[1]} rows")
    if history < x.shape[1]:
        n = x.shape[1] - history
        old = jnp.broadcast_to(h[:, n : n + 1], (h.shape[0], n, h.shape[2]))
        h = jnp.concatenate([old, h[:, -history:]], axis=1)
    return h


def input_mask(inputs: str) -> jnp.ndarray:
    if inputs not in INPUTS:
        raise ValueError(f"unknown model inputs {inputs!r}; choose one of {', '.join(INPUTS)}")
    return jnp.ones(N_FEATURES).at[CHANNELS].set(0.0 if inputs == "pose" else 1.0)


class LSTMNet(nn.Module):
    hidden: int
    layers: int
    out: int
    inputs: str = "all"
    history: int = 10
    # The label's pose is the demo's `lead` rows ahead, and the closed loop moves 1/lead of the way
    # there each step (train.data.next_from_lead): a one-step residual's small bias compounds through
    # the fed-back pose (the carry sagged into the slot's rim); a far target divides it by `lead`.
    lead: int = 1

    @nn.compact
    def __call__(self, x: jnp.ndarray) -> jnp.ndarray:
        h = visible(x, self.inputs, self.history)
        for i in range(self.layers):
            h = nn.RNN(nn.OptimizedLSTMCell(self.hidden), name=f"lstm{i}")(h)
        return nn.Dense(self.out, name="head")(h[:, -1])


class MLPNet(nn.Module):
    hidden: int
    layers: int
    last: int
    out: int
    inputs: str = "all"
    history: int = 10
    # The label's pose is the demo's `lead` rows ahead, and the closed loop moves 1/lead of the way
    # there each step (train.data.next_from_lead): a one-step residual's small bias compounds through
    # the fed-back pose (the carry sagged into the slot's rim); a far target divides it by `lead`.
    lead: int = 1

    @nn.compact
    def __call__(self, x: jnp.ndarray) -> jnp.ndarray:
        h = visible(x, self.inputs, self.history)[:, -self.last :].reshape(x.shape[0], -1)
        for i in range(self.layers):
            h = nn.relu(nn.Dense(self.hidden, name=f"dense{i}")(h))
        return nn.Dense(self.out, name="head")(h)


def _n_iteration(cfg: ModelConfig) -> int:
    """The outputs that give the next iteration (the mixture's parameters, or the 20 values)."""
    return N_FEATURES * cfg.gmm_modes * 2 + cfg.gmm_modes if cfg.gmm_modes else N_FEATURES


def build(cfg: ModelConfig) -> nn.Module:
    if cfg.chunk < 1 or (cfg.chunk > 1 and (cfg.gmm_modes or cfg.lead > 1)):
        raise ValueError(f"model chunk {cfg.chunk}: must be >= 1, and a chunked net has no mixture head and lead 1")
    # the layout: the next iteration, the release logit (event_head), the chunk's later poses
    out = _n_iteration(cfg) + int(cfg.event_head) + N_POSE * (cfg.chunk - 1)
    if cfg.kind in ("thesis_lstm", "bc_rnn"):
        cls, kw = LSTMNet, dict(hidden=cfg.hidden, layers=cfg.layers, out=out, inputs=cfg.inputs, history=cfg.history)
    elif cfg.kind in ("mlp1", "mlp5"):
        cls, kw = (
            MLPNet,
            dict(
                hidden=cfg.hidden,
                layers=cfg.layers,
                last=1 if cfg.kind == "mlp1" else 5,
                out=out,
                inputs=cfg.inputs,
                history=cfg.history,
            ),
        )
    else:
        raise ValueError(f"unknown model kind {cfg.kind!r}; choose one of {', '.join(MODEL_KINDS)}")
    if cfg.members < 1:
        raise ValueError(f"model members {cfg.members}: must be >= 1")
    if cfg.members == 1:
        return cls(**kw)
    # (B, members, out): each member its own parameters (leading axis), the same window in
    return nn.vmap(
        cls, variable_axes={"params": 0}, split_rngs={"params": True}, in_axes=None, out_axes=1, axis_size=cfg.members
    )(**kw)


def _over_members(fn):
    """A function of one net's (B, out) output, applied to each member of an ensemble's (B, members,
    out) and averaged: the ensemble's prediction, event logit and loss (a sum of the members' own
    losses, so each member is trained as if alone)."""

    @functools.wraps(fn)
    def wrapped(cfg: ModelConfig, raw: jnp.ndarray, *args):
        if cfg.members == 1:
            return fn(cfg, raw, *args)
        return jnp.mean(jax.vmap(lambda r: fn(cfg, r, *args), in_axes=1)(raw), axis=0)

    return wrapped


def gmm_parts(raw: jnp.ndarray, cfg: ModelConfig) -> tuple[jnp.ndarray, jnp.ndarray, jnp.ndarray]:
    k = cfg.gmm_modes
    mu = raw[:, : k * N_FEATURES].reshape(-1, k, N_FEATURES)
    std = jax.nn.softplus(raw[:, k * N_FEATURES : 2 * k * N_FEATURES].reshape(-1, k, N_FEATURES)) + cfg.min_std
    logits = raw[:, 2 * k * N_FEATURES :]
    return mu, std, logits


def _iteration_part(cfg: ModelConfig, raw: jnp.ndarray) -> jnp.ndarray:
    return raw[:, : _n_iteration(cfg)]


def _chunk_part(cfg: ModelConfig, raw: jnp.ndarray) -> jnp.ndarray:
    start = _n_iteration(cfg) + int(cfg.event_head)
    return raw[:, start : start + N_POSE * (cfg.chunk - 1)].reshape(raw.shape[0], cfg.chunk - 1, N_POSE)


@_over_members
def event_logit(cfg: ModelConfig, raw: jnp.ndarray) -> jnp.ndarray:
    """(B,) the release head's logit; a large negative constant for nets without one (never release
    on a decision: the thesis' channel rule alone does)."""
    return raw[:, _n_iteration(cfg)] if cfg.event_head else jnp.full(raw.shape[:1], -1e9, raw.dtype)


@_over_members
def predict_chunk(cfg: ModelConfig, raw: jnp.ndarray) -> jnp.ndarray:
    """(B, chunk - 1, 7) the poses of the rows after the next (scaled; residual as train.data
    chunk_divisor says); (B, 0, 7) for an unchunked net."""
    return _chunk_part(cfg, raw)


@_over_members
def predict(cfg: ModelConfig, raw: jnp.ndarray) -> jnp.ndarray:
    """The next iteration (scaled): the output itself, or the mean of the most likely mixture mode."""
    raw = _iteration_part(cfg, raw)
    if not cfg.gmm_modes:
        return raw
    mu, _, logits = gmm_parts(raw, cfg)
    return jnp.take_along_axis(mu, jnp.argmax(logits, -1)[:, None, None], axis=1)[:, 0]


@_over_members
def per_example_loss(cfg: ModelConfig, raw: jnp.ndarray, y: jnp.ndarray) -> jnp.ndarray:
    """(B,) squared error averaged over the 20 features (the thesis' MSE), or the mixture's NLL; with
    a release head, y has a 21st column (the 0/1 label) and its cross-entropy is added."""
    it = _iteration_part(cfg, raw)
    target = y[:, :N_FEATURES]
    if not cfg.gmm_modes:
        # NaN: a value without a label (train.data.far_negatives: only the event is labelled)
        known = ~jnp.isnan(target)
        err = jnp.where(known, it - jnp.where(known, target, 0.0), 0.0)
        loss = jnp.sum(err**2, axis=-1) / jnp.maximum(jnp.sum(known, axis=-1), 1)
    else:
        mu, std, logits = gmm_parts(it, cfg)
        logp = -0.5 * (((target[:, None] - mu) / std) ** 2 + 2 * jnp.log(std) + jnp.log(2 * jnp.pi)).sum(-1)
        loss = -jax.nn.logsumexp(jax.nn.log_softmax(logits) + logp, axis=-1)
    if cfg.event_head:
        z, lab = raw[:, _n_iteration(cfg)], y[:, N_FEATURES]
        bce = jnp.maximum(z, 0) - z * lab + jnp.log1p(jnp.exp(-jnp.abs(z)))
        loss = loss + cfg.event_weight * bce
    if cfg.chunk > 1:  # the chunk's later poses, each at one step's scale: as much weight as the next row
        ahead = y[:, N_FEATURES + int(cfg.event_head) :]
        known = ~jnp.isnan(ahead)  # NaN: no chunk label (eval.dagger's windows label one step)
        err = jnp.where(known, _chunk_part(cfg, raw).reshape(ahead.shape) - jnp.where(known, ahead, 0.0), 0.0)
        loss = loss + jnp.sum(err**2, axis=-1) / jnp.maximum(jnp.sum(known, axis=-1), 1)
    return loss
