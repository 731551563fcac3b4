"""Training one net: optax Adam, minibatches sharded over every device (data parallel, parameters
replicated), validation each epoch, early stopping on a plateau, orbax checkpoints (last and best)
after every epoch so that `resume` continues exactly where a killed run stopped.

Determinism: the parameters come from the seed; epoch e's minibatch order from (seed, net, e);
nothing depends on wall time, so a resumed run ends with the same parameters as an uninterrupted one.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import optax
import orbax.checkpoint as ocp
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from .data import N_FEATURES, WINDOW, PhaseData, label_shift_of_last_row
from .models import ModelConfig, build, per_example_loss, predict


@dataclass(frozen=True)
class OptimConfig:
    lr: float = 1e-3
    batch_size: int = 256
    max_epochs: int = 200
    patience: int = 10  # epochs without a validation improvement of min_delta before stopping
    min_delta: float = 1e-6
    # Noise on the training windows (scaled units; the labels stay the demo's clean next row, as in
    # DART): a closed loop feeds the nets their own slightly-off outputs, and a net trained only on
    # clean windows echoes an offset with a gain above 1, so it compounds. Trained on perturbed
    # windows it learns to pull back towards the demonstrations. Per window (an offset of every
    # row, the drift a loop accumulates) and per value (jitter).
    input_offset_noise: float = 0.0
    input_noise: float = 0.0


@dataclass
class NetResult:
    net: str
    epochs: int
    best_epoch: int
    best_valid_loss: float
    final_train_loss: float
    stopped: str  # plateau / max_epochs
    seconds: float
    steps: int
    steps_per_s: float
    windows_train: int
    history: list[dict[str, Any]] = field(default_factory=list)


def device_mesh() -> Mesh:
    return Mesh(np.asarray(jax.devices()), ("data",))


class Trainer:
    """Trains one net on one PhaseData; state is a plain pytree so orbax saves and restores it."""

    def __init__(
        self,
        net: str,
        model_cfg: ModelConfig,
        opt: OptimConfig,
        data: PhaseData,
        seed: int,
        workdir: Path,
        progress: bool = True,
        init_params: Any = None,
    ):
        """init_params: start from these parameters (fine-tuning, eval.dagger) instead of the seed's
        initialisation; the seed still orders the minibatches."""
        self.net, self.model_cfg, self.opt, self.data, self.seed = net, model_cfg, opt, data, seed
        self.workdir, self.progress, self.init_params = Path(workdir), progress, init_params
        self.model = build(model_cfg)
        self.tx = optax.adam(opt.lr)
        self.mesh = device_mesh()
        n_dev = self.mesh.devices.size
        self.batch = max(n_dev, (opt.batch_size // n_dev) * n_dev)
        self.repl = NamedSharding(self.mesh, PartitionSpec())
        self.shard = NamedSharding(self.mesh, PartitionSpec("data"))
        self._step = jax.jit(self._train_step, donate_argnums=(0,))
        self._eval = jax.jit(self._eval_step)

    # ---- pure steps ----------------------------------------------------------------------
    def _train_step(
        self, state: dict, x: jnp.ndarray, y: jnp.ndarray, w: jnp.ndarray, key: jnp.ndarray
    ) -> tuple[dict, jnp.ndarray]:
        if self.opt.input_offset_noise > 0 or self.opt.input_noise > 0:
            k1, k2 = jax.random.split(key)
            noise = self.opt.input_offset_noise * jax.random.normal(
                k1, (x.shape[0], 1, x.shape[2]), x.dtype
            ) + self.opt.input_noise * jax.random.normal(k2, x.shape, x.dtype)
            x = x + noise
            if self.data.step_scale is not None:  # a residual label is the step from the (now noisy) last row
                y = y + label_shift_of_last_row(
                    noise[:, -1], self.data.step_scale, self.model_cfg.chunk, self.model_cfg.event_head, jnp
                )

        def loss(params):
            per = per_example_loss(self.model_cfg, self.model.apply(params, x), y)
            return jnp.sum(per * w) / jnp.maximum(jnp.sum(w), 1.0)

        val, grads = jax.value_and_grad(loss)(state["params"])
        updates, opt_state = self.tx.update(grads, state["opt_state"], state["params"])
        return dict(state, params=optax.apply_updates(state["params"], updates), opt_state=opt_state), val

    def _eval_step(self, params: Any, x: jnp.ndarray, y: jnp.ndarray, w: jnp.ndarray) -> jnp.ndarray:
        return jnp.sum(per_example_loss(self.model_cfg, self.model.apply(params, x), y) * w)

    # ---- state ---------------------------------------------------------------------------
    def init_state(self) -> dict:
        key = jax.random.fold_in(jax.random.PRNGKey(self.seed), sum(map(ord, self.net)))
        params = self.model.init(key, jnp.zeros((1, WINDOW, N_FEATURES), jnp.float32))
        if self.init_params is not None:
            if jax.tree.structure(self.init_params) != jax.tree.structure(params) or any(
                a.shape != b.shape for a, b in zip(jax.tree.leaves(self.init_params), jax.tree.leaves(params))
            ):
                raise ValueError(f"{self.net}: the parameters to fine-tune from do not fit this net's architecture")
            params = jax.tree.map(jnp.asarray, self.init_params)
        return jax.device_put(dict(params=params, opt_state=self.tx.init(params)), self.repl)

    @staticmethod
    def init_meta() -> dict:
        """Host-side bookkeeping, saved with the checkpoint (plain numpy: the same on every process)."""
        return dict(
            epoch=np.asarray(0), best_loss=np.asarray(np.inf), best_epoch=np.asarray(-1), bad_epochs=np.asarray(0)
        )

    def _put(self, a: np.ndarray) -> jax.Array:
        """A global batch from this process' rows of it (multi-host: each process holds its slice)."""
        n_proc, pid = jax.process_count(), jax.process_index()
        local = a.shape[0] // n_proc
        return jax.make_array_from_process_local_data(self.shard, a[pid * local : (pid + 1) * local], a.shape)

    def _batches(self, x: np.ndarray, y: np.ndarray, order: np.ndarray, weight: np.ndarray | None = None):
        """weight: (N,) per window (the training windows' PhaseData.train_weight), else all 1."""
        b = self.batch
        for i in range(0, len(order), b):
            idx = order[i : i + b]
            w = np.ones(b, np.float32)
            if weight is not None:
                w[: len(idx)] = weight[idx]
            if len(idx) < b:  # the last, partial batch: padded, padding weighted 0
                w[len(idx) :] = 0.0
                idx = np.concatenate([idx, np.zeros(b - len(idx), dtype=idx.dtype)])
            yield self._put(x[idx]), self._put(y[idx]), self._put(w)

    def valid_loss(self, params: Any, split: str = "valid") -> float:
        x, y = self.data.x[split], self.data.y[split]
        if len(x) == 0:
            return float("nan")
        total = sum(
            float(_host(self._eval(params, bx, by, bw))) for bx, by, bw in self._batches(x, y, np.arange(len(x)))
        )
        return total / len(x)

    # ---- run -----------------------------------------------------------------------------
    def fit(self, resume: bool = False) -> tuple[dict, NetResult]:
        from tqdm import tqdm

        x, y = self.data.x["train"], self.data.y["train"]
        if len(x) == 0:
            raise ValueError(f"net {self.net!r}: no training windows (demos too short or never grasped)")
        ck = (self.workdir / "checkpoints" / self.net).resolve()  # orbax wants absolute paths
        opts = ocp.CheckpointManagerOptions(max_to_keep=1, create=True, enable_async_checkpointing=False)
        # `last` keeps two steps: a resume whose newest step is damaged falls back to the one before
        last = ocp.CheckpointManager(
            ck / "last",
            options=ocp.CheckpointManagerOptions(max_to_keep=2, create=True, enable_async_checkpointing=False),
        )
        best = ocp.CheckpointManager(ck / "best", options=opts)
        state, meta = self.init_state(), self.init_meta()
        metrics_path = self.workdir / f"metrics_{self.net}.jsonl"
        history: list[dict[str, Any]] = []
        if resume and last.latest_step() is not None:
            ck_state = restore_last(last, dict(train=state, meta=meta))
            state, meta = ck_state["train"], {k: np.asarray(v) for k, v in ck_state["meta"].items()}
            if metrics_path.exists():  # keep the epochs the checkpoint covers
                done = int(meta["epoch"])
                history = [r for r in map(json.loads, metrics_path.read_text().splitlines()) if r["epoch"] < done]
        elif metrics_path.exists():
            metrics_path.unlink()
        metrics_path.write_text("".join(json.dumps(r) + "\n" for r in history))
        tb = _tensorboard(self.workdir / "tensorboard" / self.net)
        t0, steps0 = time.perf_counter(), 0
        stopped = "max_epochs"
        bar = tqdm(
            total=self.opt.max_epochs,
            initial=int(meta["epoch"]),
            desc=f"train {self.net}",
            unit="epoch",
            disable=not self.progress or jax.process_index() != 0,
        )
        while int(meta["epoch"]) < self.opt.max_epochs:
            if int(meta["bad_epochs"]) >= self.opt.patience:
                stopped = "plateau"
                break
            epoch = int(meta["epoch"])
            order = np.random.default_rng([self.seed, sum(map(ord, self.net)), epoch]).permutation(len(x))
            te = time.perf_counter()
            losses = []
            ekey = jax.random.fold_in(jax.random.PRNGKey(self.seed), epoch)  # reproducible, resume included
            for i, (bx, by, bw) in enumerate(self._batches(x, y, order, self.data.train_weight)):
                state, loss = self._step(state, bx, by, bw, jax.random.fold_in(ekey, i))
                losses.append(loss)  # kept on the device: no host sync per step
            steps0 += len(losses)
            train_loss = float(np.mean([_host(v) for v in losses]))
            vl = self.valid_loss(state["params"])
            improved = vl < float(meta["best_loss"]) - self.opt.min_delta
            meta = dict(
                epoch=np.asarray(epoch + 1),
                best_loss=np.asarray(vl if improved else float(meta["best_loss"])),
                best_epoch=np.asarray(epoch if improved else int(meta["best_epoch"])),
                bad_epochs=np.asarray(0 if improved else int(meta["bad_epochs"]) + 1),
            )
            last.save(epoch + 1, args=ocp.args.StandardSave(dict(train=state, meta=meta)))
            if improved:
                best.save(epoch + 1, args=ocp.args.StandardSave(state["params"]))
            last.wait_until_finished()
            best.wait_until_finished()
            rec = dict(
                net=self.net,
                epoch=epoch,
                train_loss=train_loss,
                valid_loss=vl,
                seconds=round(time.perf_counter() - te, 4),
            )
            history.append(rec)
            if jax.process_index() == 0:
                with open(metrics_path, "a") as f:
                    f.write(json.dumps(rec) + "\n")
                if tb is not None:
                    tb.add_scalar("loss/train", train_loss, epoch)
                    tb.add_scalar("loss/valid", vl, epoch)
            bar.set_postfix(train=f"{train_loss:.2e}", valid=f"{vl:.2e}")
            bar.update(1)
        else:
            stopped = "plateau" if int(meta["bad_epochs"]) >= self.opt.patience else "max_epochs"
        bar.close()
        if tb is not None:
            tb.close()
        seconds = time.perf_counter() - t0
        try:
            best_params = best.restore(best.latest_step(), args=ocp.args.StandardRestore(state["params"]))
        except Exception as e:  # orbax raises JSON, OSError, ValueError, ... on a damaged step
            raise ValueError(
                f"{best.directory / str(best.latest_step())}: damaged checkpoint ({_problem(e)});"
                f" delete {ck} to train the {self.net!r} net from scratch"
            ) from None
        res = NetResult(
            self.net,
            int(meta["epoch"]),
            int(meta["best_epoch"]),
            float(meta["best_loss"]),
            history[-1]["train_loss"] if history else float("nan"),
            stopped,
            round(seconds, 2),
            steps0,
            round(steps0 / max(seconds, 1e-9), 2),
            int(len(x)),
            history,
        )
        return best_params, res

    def predict_fn(self):
        """jit-able (params, windows scaled) -> next iteration scaled."""
        model, cfg = self.model, self.model_cfg
        return lambda params, w: predict(cfg, model.apply(params, w))


def _problem(e: BaseException) -> str:
    return f"{type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}"


def restore_last(last: ocp.CheckpointManager, target: dict) -> dict:
    """Resume: the newest intact step of a run's `last` checkpoints. A damaged step (a file emptied
    or cut short) is named on stderr and moved aside (`last-<step>-damaged` beside it, so that the
    resumed run can save that step again), and the step before it is restored; with no intact step
    a ValueError names the folder."""
    import sys

    damaged = []
    for step in sorted(last.all_steps(), reverse=True):
        path = last.directory / str(step)
        try:
            restored = last.restore(step, args=ocp.args.StandardRestore(target))
        except Exception as e:  # orbax raises JSON, OSError, ValueError, ... on a damaged step
            damaged.append(f"step {step}: {_problem(e)}")
            print(f"warning: checkpoint {path} is damaged ({_problem(e)})", file=sys.stderr)
            continue
        if damaged:
            root = Path(str(last.directory))
            if jax.process_index() == 0:
                for bad in sorted(s for s in last.all_steps() if s > step):
                    aside = root.parent / f"last-{bad}-damaged"
                    while aside.exists():
                        aside = aside.with_name(aside.name + "-again")
                    (root / str(bad)).rename(aside)
            last.reload()
            print(
                f"warning: resuming from the intact step {step} ({path}); the damaged steps are kept"
                f" beside it ({root.parent}/last-*-damaged)",
                file=sys.stderr,
            )
        return restored
    raise ValueError(
        f"{last.directory}: no intact checkpoint to resume from ({'; '.join(damaged)});"
        f" delete {last.directory.parent} to train this net from scratch"
    )


def _host(x: jax.Array) -> np.ndarray:
    """A replicated value on this host (multi-process arrays are not fully addressable)."""
    return np.asarray(x.addressable_data(0))


def _tensorboard(path: Path):
    if jax.process_index() != 0:
        return None
    from tensorboardX import SummaryWriter

    return SummaryWriter(str(path))
