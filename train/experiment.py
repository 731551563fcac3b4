"""One training experiment: a dataset, a config, a workdir -> both nets (reach, manip) or one
(no phase split), checkpoints, metrics, the resolved config and a summary with one-step test errors.
"""

from __future__ import annotations

import dataclasses
import json
import time
import typing
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import orbax.checkpoint as ocp

from record.dataset import Dataset
from record.iteration import CHANNELS, DELTA_P, QUAT

from .data import (
    N_FEATURES,
    DemoSeq,
    PhaseData,
    WINDOW,
    Scaler,
    check_phase_start,
    fingerprint,
    load_sequences,
    phase_data,
    grip_channels,
    Keypose,
    keyposes,
    split,
    to_absolute,
)
from .loop import OptimConfig, Trainer
from .models import ModelConfig, build, predict


@dataclass(frozen=True)
class ExperimentConfig:
    model: ModelConfig = field(default_factory=ModelConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    convention: str = "thesis"  # or "object" (Δp in the reference frame, relative rotation)
    phase_start: str = "shifted"  # (a) reach, (b) repeat, (c) shifted
    phase_split: bool = True  # False: one LSTM over whole demos (a baseline)
    manip_frame: str = "hand"  # "object": manip rows give the held object's pose (record.iteration)
    residual_nets: str = "reach,manip"  # the nets that model.residual applies to (comma-separated)
    chunk_nets: str = "manip"  # the nets that model.chunk applies to (the others predict one row)
    # model fields set for one net only: "manip:history=3,lead=2;reach:hidden=32" (model.* for both)
    net_overrides: str = ""
    seed: int = 0  # the nets' initialisation and minibatch order, and the split unless split_seed is set
    # The train / valid / test split's own seed (-1: `seed`). Candidates that differ only in their
    # initialisation must share one split, or one's test starts are another's training demos
    # (eval.select picks among such candidates by closed-loop success on the validation starts).
    split_seed: int = -1
    n_test: int = 20  # per 200 demos (the thesis' 180/20); scaled for other sizes
    n_valid: int = 18
    # The manip net learns the release as the loop meets it: each demo ends held at its release pose
    # for this many rows, labelled "stay, release now" (train.data.held_until_release); 0: the demo's
    # own rows after the release (the let-go object's fall) are its labels.
    release_hold: int = 0
    # Each event-labelled training window gains this many copies moved 1.5-6 cm away, labelled "not
    # here" (train.data.far_negatives): the event heads learn where, not only "still".
    event_negatives: int = 0
    # The training windows of the last `approach_rows` rows before each event, and the event's first,
    # weigh `approach_weight` in the loss (train.data.approach_weights); 1.0: every window alike.
    approach_rows: int = 5
    approach_weight: float = 1.0


def net_phase_data(cfg: ExperimentConfig, seqs: list[DemoSeq], parts: dict[str, np.ndarray], net: str) -> PhaseData:
    """One net's training windows as its config says (the trainer's and eval.dagger's one recipe)."""
    m = net_model(cfg, net)
    return phase_data(
        seqs,
        parts,
        net,
        cfg.phase_start,
        m.event_head,
        m.residual,
        m.lead,
        m.chunk,
        cfg.release_hold,
        cfg.event_negatives,
        seed=cfg.seed,
        approach=(cfg.approach_rows, cfg.approach_weight),
    )


def grounded(cfg: ExperimentConfig) -> ExperimentConfig:
    """The closed-loop design (eval.policies.GroundedLoop) on top of an architecture: event heads,
    residual poses, no channel history in, noisy training windows, the held object's pose after
    the grasp, the windows before the close and the release weighing 5 (approach_weight: on the
    main job's cube demos, 5 seeds x 64 held-out spawns, 132/320 against 73/320). Each was measured
    in closed loop (benchmarks/results/closed_loop/)."""
    return dataclasses.replace(
        cfg,
        manip_frame="object",
        approach_weight=5.0,
        model=dataclasses.replace(cfg.model, event_head=True, residual=True, inputs="pose"),
        optim=dataclasses.replace(cfg.optim, input_offset_noise=0.02, input_noise=0.005),
    )


_SMALL = ExperimentConfig(model=ModelConfig(hidden=64), optim=OptimConfig(batch_size=128, max_epochs=100, patience=20))
PRESETS: dict[str, ExperimentConfig] = {
    # the thesis' size (one LSTM layer of 3280) with the closed-loop design, and its exact arithmetic
    "thesis": grounded(ExperimentConfig()),
    "thesis_exact": ExperimentConfig(),
    "small": grounded(_SMALL),  # 64 units, for CPUs
    "small_exact": _SMALL,
    "mlp1": grounded(ExperimentConfig(model=ModelConfig(kind="mlp1", hidden=256, layers=2))),
    "mlp5": grounded(ExperimentConfig(model=ModelConfig(kind="mlp5", hidden=256, layers=2))),
    "bc_rnn": grounded(ExperimentConfig(model=ModelConfig(kind="bc_rnn", hidden=400, layers=2))),
    "bc_rnn_gmm": grounded(ExperimentConfig(model=ModelConfig(kind="bc_rnn", hidden=400, layers=2, gmm_modes=5))),
    "single_lstm": ExperimentConfig(phase_split=False),
}


def override(cfg: Any, assignments: list[str]) -> Any:
    """`a.b=value` overrides on nested frozen dataclasses, values parsed by the field's type."""
    for a in assignments:
        key, _, text = a.partition("=")
        if not _:
            raise ValueError(f"{a!r}: expected key=value")
        try:
            cfg = _set(cfg, key.split("."), text)
        except ValueError as e:
            raise ValueError(f"{a!r}: {e}") from None
    return cfg


def _set(obj: Any, path: list[str], text: str) -> Any:
    names = {f.name: f for f in dataclasses.fields(obj)}
    if path[0] not in names:
        raise ValueError(f"unknown config key {path[0]!r}; one of {', '.join(names)}")
    cur = getattr(obj, path[0])
    if len(path) > 1:
        return dataclasses.replace(obj, **{path[0]: _set(cur, path[1:], text)})
    hint = typing.get_type_hints(type(obj))[path[0]]
    if hint is bool:
        val: Any = text.lower() in ("1", "true", "yes", "on")
    else:
        try:
            val = hint(text)
        except (TypeError, ValueError):
            raise ValueError(f"{path[0]}: {text!r} is not a valid {getattr(hint, '__name__', hint)}") from None
    return dataclasses.replace(obj, **{path[0]: val})


def load_config(workdir: str | Path) -> ExperimentConfig:
    """The ExperimentConfig a finished run was trained with (its config.json; fields added since
    take their defaults)."""
    d = json.loads((Path(workdir) / "config.json").read_text())
    top = {f.name for f in dataclasses.fields(ExperimentConfig)} - {"model", "optim"}
    return ExperimentConfig(
        model=ModelConfig(**d["model"]), optim=OptimConfig(**d["optim"]), **{k: v for k, v in d.items() if k in top}
    )


def net_overrides(text: str) -> dict[str, list[str]]:
    """ "manip:history=3,lead=2;reach:hidden=32" -> {"manip": ["history=3", "lead=2"], "reach": [...]}."""
    out: dict[str, list[str]] = {}
    for part in filter(None, (p.strip() for p in text.split(";"))):
        net, sep, sets = part.partition(":")
        if not sep or net not in ("reach", "manip", "all"):
            raise ValueError(f"net_overrides {part!r}: expected reach|manip|all:field=value[,field=value]")
        out.setdefault(net, []).extend(filter(None, sets.split(",")))
    return out


def _nets_named(text: str, what: str) -> list[str]:
    names = [n for n in text.split(",") if n]
    if bad := [n for n in names if n not in ("reach", "manip", "all")]:
        raise ValueError(f"{what} {text!r}: unknown net(s) {bad}; name reach, manip or all, comma-separated")
    return names


def net_model(cfg: ExperimentConfig, net: str) -> ModelConfig:
    """The model of one net (the event head is that of a phase: none for a net over whole demos)."""
    m = override(cfg.model, net_overrides(cfg.net_overrides).get(net, []))
    return dataclasses.replace(
        m,
        event_head=m.event_head and net in ("reach", "manip"),
        residual=m.residual and net in _nets_named(cfg.residual_nets, "residual_nets"),
        chunk=m.chunk if net in _nets_named(cfg.chunk_nets, "chunk_nets") else 1,
    )


def _split_sizes(cfg: ExperimentConfig, n: int) -> tuple[int, int]:
    if n >= 200:
        return cfg.n_test, cfg.n_valid
    return max(1, round(n * cfg.n_test / 200)), max(1, round(n * cfg.n_valid / 200))


def split_sequences(data: str | Path, cfg: ExperimentConfig) -> tuple[list[DemoSeq], dict[str, np.ndarray]]:
    """The dataset's sequences in the config's frames and its train / valid / test split (seeded):
    the one place a run's split is drawn, so what reuses a run (eval.dagger) sees the same demos."""
    seqs = load_sequences(data, cfg.convention, manip_frame=cfg.manip_frame)
    n_test, n_valid = _split_sizes(cfg, len(seqs))
    tr, va, te = split(len(seqs), n_test, n_valid, cfg.seed if cfg.split_seed < 0 else cfg.split_seed)
    return seqs, dict(train=tr, valid=va, test=te)


def one_step_errors(pred: np.ndarray, true: np.ndarray) -> dict[str, float]:
    """Per feature group, unscaled: channel RMSE (glove units), position RMSE (mm), rotation (deg)."""
    if len(true) == 0:
        return {}
    q_p = pred[:, QUAT] / np.maximum(np.linalg.norm(pred[:, QUAT], axis=1, keepdims=True), 1e-9)
    dot = np.clip(np.abs(np.sum(q_p * true[:, QUAT], axis=1)), 0.0, 1.0)
    return dict(
        channels_rmse=round(float(np.sqrt(np.mean((pred[:, CHANNELS] - true[:, CHANNELS]) ** 2))), 3),
        position_rmse_mm=round(float(1000 * np.sqrt(np.mean((pred[:, DELTA_P] - true[:, DELTA_P]) ** 2))), 3),
        rotation_mean_deg=round(float(np.degrees(2 * np.arccos(dot)).mean()), 3),
    )


def run_experiment(
    data: str, cfg: ExperimentConfig, workdir: str, resume: bool = False, progress: bool = True
) -> dict[str, Any]:
    check_phase_start(cfg.phase_start)
    nets = ("reach", "manip") if cfg.phase_split else ("all",)
    if cfg.model.chunk < 1:
        raise ValueError(f"model chunk {cfg.model.chunk}: must be >= 1")
    for net in nets:  # a bad model setting fails before anything is written or trained
        build(net_model(cfg, net))
    Dataset(data)  # a missing or unreadable dataset is named before the workdir is made
    t0 = time.perf_counter()
    wd = Path(workdir)
    wd.mkdir(parents=True, exist_ok=True)
    fp = fingerprint(data)
    cfg_path = wd / "config.json"
    resolved = dict(asdict(cfg), data=str(data), data_fingerprint=fp)
    if resume and cfg_path.exists():
        old = json.loads(cfg_path.read_text())
        # the old run's config with the fields added since at their defaults (what it was trained with)
        filled = dict(asdict(load_config(wd)), data_fingerprint=old.get("data_fingerprint"))
        if old.get("data_fingerprint") != fp or filled != {k: v for k, v in resolved.items() if k != "data"}:
            raise ValueError(f"{cfg_path}: --resume with a different config or dataset than the run it resumes")
    if jax.process_index() == 0:
        cfg_path.write_text(json.dumps(resolved, indent=1))
    seqs, parts = split_sequences(data, cfg)
    tr, va, te = parts["train"], parts["valid"], parts["test"]
    out: dict[str, Any] = dict(
        data=str(data),
        workdir=str(wd),
        devices=jax.device_count(),
        processes=jax.process_count(),
        backend=jax.default_backend(),
        demos=len(seqs),
        split=dict(train=len(tr), valid=len(va), test=len(te)),
        test_demos=[seqs[i].name for i in te],
        valid_demos=[seqs[i].name for i in va],
        train_demos=[seqs[i].name for i in tr],
        config=asdict(cfg),
        nets={},
    )
    keys = keyposes(data, [seqs[i].name for i in tr], cfg.manip_frame)  # the grounded loop's keypose servo
    for net in nets:
        mcfg = net_model(cfg, net)
        if cfg.event_negatives and (mcfg.gmm_modes or not mcfg.event_head):
            raise ValueError(
                f"event_negatives {cfg.event_negatives}: for nets with an event head and no mixture "
                f"output (the {net} net has gmm_modes={mcfg.gmm_modes}, event_head={mcfg.event_head})"
            )
        pdata = net_phase_data(cfg, seqs, parts, net)
        trainer = Trainer(net, mcfg, cfg.optim, pdata, cfg.seed, wd, progress)
        params, res = trainer.fit(resume=resume)
        pred_fn = jax.jit(trainer.predict_fn())
        xt = pdata.x["test"]
        pred = (
            np.concatenate(
                [np.asarray(pred_fn(params, jnp.asarray(xt[i : i + 4096]))) for i in range(0, len(xt), 4096)]
            )
            if len(xt)
            else np.zeros((0, N_FEATURES))
        )
        pred = to_absolute(pred, xt, pdata.step_scale)
        yt = to_absolute(pdata.y["test"][:, :N_FEATURES], xt, pdata.step_scale)
        errs = one_step_errors(pdata.scaler.unscale(pred), pdata.scaler.unscale(yt))
        if len(xt):
            errs["mse_scaled"] = float(np.mean((pred - yt) ** 2))
        test_loss = trainer.valid_loss(params, "test")
        meta = dict(
            net=net,
            model=asdict(mcfg),
            scaler=pdata.scaler.to_json(),
            convention=cfg.convention,
            step_scale=None if pdata.step_scale is None else pdata.step_scale.tolist(),
            grip_channels=grip_channels([seqs[i] for i in tr]).tolist(),
            keypose=None if keys.get(net) is None else keys[net].to_json(),  # an unsplit net ("all") has none
            phase_start=cfg.phase_start,
            data_fingerprint=fp,
            window=WINDOW,
            manip_frame=cfg.manip_frame,
        )
        if jax.process_index() == 0:
            (wd / f"model_{net}.json").write_text(json.dumps(meta, indent=1))
        r = asdict(res)
        r.pop("history")
        out["nets"][net] = dict(r, test_loss=test_loss, test_windows=int(len(xt)), one_step_test=errs)
    out["seconds"] = round(time.perf_counter() - t0, 2)
    if jax.process_index() == 0:
        (wd / "summary.json").write_text(json.dumps(out, indent=1))
    return out


@dataclass
class TrainedNet:
    """A trained net as the evaluator needs it: pure apply, its scaler and conventions."""

    net: str
    model_cfg: ModelConfig
    params: Any
    scaler: Scaler
    convention: str
    phase_start: str
    step_scale: np.ndarray | None = None  # residual nets (train.data.PhaseData.step_scale)
    grip: np.ndarray | None = None  # (13,) the training demos' median grip (train.data.grip_channels)
    manip_frame: str = "hand"
    keypose: Keypose | None = None  # the training demos' event pose (train.data.keyposes); None: trained before

    def predict_scaled(self, windows: jnp.ndarray) -> jnp.ndarray:
        """Scaled windows (B, 10, 20) -> the next iterations, scaled (a residual net's step added)."""
        out = predict(self.model_cfg, build(self.model_cfg).apply(self.params, windows))
        return to_absolute(out, windows, None if self.step_scale is None else jnp.asarray(self.step_scale), jnp)


def load_trained(workdir: str | Path, net: str) -> TrainedNet:
    wd = Path(workdir)
    meta_path = wd / f"model_{net}.json"
    if not meta_path.exists():
        raise FileNotFoundError(f"{meta_path}: no trained {net!r} net in {wd}")
    meta = json.loads(meta_path.read_text())
    mcfg = ModelConfig(**meta["model"])
    abstract = build(mcfg).init(jax.random.PRNGKey(0), jnp.zeros((1, WINDOW, N_FEATURES), jnp.float32))
    mgr = ocp.CheckpointManager((wd / "checkpoints" / net / "best").resolve())
    params = mgr.restore(mgr.latest_step(), args=ocp.args.StandardRestore(abstract))
    step = meta.get("step_scale")
    grip = meta.get("grip_channels")
    return TrainedNet(
        net,
        mcfg,
        params,
        Scaler.from_json(meta["scaler"]),
        meta["convention"],
        meta["phase_start"],
        None if step is None else np.asarray(step, np.float32),
        None if grip is None else np.asarray(grip, np.float32),
        meta.get("manip_frame", "hand"),
        Keypose.from_json(meta.get("keypose")),
    )
