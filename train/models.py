"""The networks: one interface, window (B, 10, 20) scaled in, next iteration (B, 20) scaled out.

* `thesis_lstm`: one LSTM layer (hidden 3280 in the thesis, Table 4.3) and a dense output.
* `mlp1`: an MLP on the current iteration only; `mlp5`: on the last 5 (Zhang et al.).
* `bc_rnn`: robomimic-style BC-RNN, 2 x 400 LSTM, a dense head or a 5-mode Gaussian mixture (NLL).
The single-LSTM-without-phase-split baseline is `thesis_lstm` trained on whole demos (config).
All are flax linen modules, so `model.apply(params, x)` runs inside jax.jit / lax.scan.
"""

from __future__ import annotations

from dataclasses import dataclass

import flax.linen as nn
import jax
import jax.numpy as jnp

from .data import N_FEATURES

MODEL_KINDS = ("thesis_lstm", "mlp1", "mlp5", "bc_rnn")


@dataclass(frozen=True)
class ModelConfig:
    kind: str = "thesis_lstm"
    hidden: int = 3280  # LSTM units (thesis_lstm, bc_rnn) or MLP width
    layers: int = 1  # LSTM layers (bc_rnn: 2) or MLP hidden layers
    gmm_modes: int = 0  # bc_rnn: > 0 = Gaussian-mixture head trained by negative log-likelihood
    min_std: float = 1e-3


class LSTMNet(nn.Module):
    hidden: int
    layers: int
    out: int

    @nn.compact
    def __call__(self, x: jnp.ndarray) -> jnp.ndarray:
        h = x
        for i in range(self.layers):
            h = nn.RNN(nn.OptimizedLSTMCell(self.hidden), name=f"lstm{i}")(h)
        return nn.Dense(self.out, name="head")(h[:, -1])


class MLPNet(nn.Module):
    hidden: int
    layers: int
    last: int
    out: int

    @nn.compact
    def __call__(self, x: jnp.ndarray) -> jnp.ndarray:
        h = x[:, -self.last:].reshape(x.shape[0], -1)
        for i in range(self.layers):
            h = nn.relu(nn.Dense(self.hidden, name=f"dense{i}")(h))
        return nn.Dense(self.out, name="head")(h)


def build(cfg: ModelConfig) -> nn.Module:
    out = N_FEATURES * cfg.gmm_modes * 2 + cfg.gmm_modes if cfg.gmm_modes else N_FEATURES
    if cfg.kind in ("thesis_lstm", "bc_rnn"):
        return LSTMNet(cfg.hidden, cfg.layers, out)
    if cfg.kind in ("mlp1", "mlp5"):
        return MLPNet(cfg.hidden, cfg.layers, 1 if cfg.kind == "mlp1" else 5, out)
    raise ValueError(f"unknown model kind {cfg.kind!r}; choose one of {', '.join(MODEL_KINDS)}")


def gmm_parts(raw: jnp.ndarray, cfg: ModelConfig) -> tuple[jnp.ndarray, jnp.ndarray, jnp.ndarray]:
    k = cfg.gmm_modes
    mu = raw[:, : k * N_FEATURES].reshape(-1, k, N_FEATURES)
    std = jax.nn.softplus(raw[:, k * N_FEATURES: 2 * k * N_FEATURES].reshape(-1, k, N_FEATURES)) + cfg.min_std
    logits = raw[:, 2 * k * N_FEATURES:]
    return mu, std, logits


def predict(cfg: ModelConfig, raw: jnp.ndarray) -> jnp.ndarray:
    """The next iteration (scaled): the output itself, or the mean of the most likely mixture mode."""
    if not cfg.gmm_modes:
        return raw
    mu, _, logits = gmm_parts(raw, cfg)
    return jnp.take_along_axis(mu, jnp.argmax(logits, -1)[:, None, None], axis=1)[:, 0]


def per_example_loss(cfg: ModelConfig, raw: jnp.ndarray, y: jnp.ndarray) -> jnp.ndarray:
    """(B,) squared error averaged over the 20 features (the thesis' MSE), or the mixture's NLL."""
    if not cfg.gmm_modes:
        return jnp.mean((raw - y) ** 2, axis=-1)
    mu, std, logits = gmm_parts(raw, cfg)
    logp = -0.5 * (((y[:, None] - mu) / std) ** 2 + 2 * jnp.log(std) + jnp.log(2 * jnp.pi)).sum(-1)
    return -jax.nn.logsumexp(jax.nn.log_softmax(logits) + logp, axis=-1)
