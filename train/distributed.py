"""Multi-host start-up shared by every command that runs over several processes (train, eval)."""

from __future__ import annotations

import argparse


def add_flags(p: argparse.ArgumentParser) -> None:
    p.add_argument("--coordinator", default=None, help="multi-host: address of process 0 (host:port)")
    p.add_argument("--num-processes", type=int, default=1)
    p.add_argument("--process-id", type=int, default=0)


def initialize(args: argparse.Namespace) -> None:
    """jax.distributed from the flags; on CPU the cross-process collectives go through gloo."""
    if not args.coordinator:
        return
    import jax

    if jax.config.jax_platforms in (None, "", "cpu") or "cpu" in str(jax.config.jax_platforms):
        jax.config.update("jax_cpu_collectives_implementation", "gloo")
    jax.distributed.initialize(args.coordinator, args.num_processes, args.process_id)


def key_value_store():
    """The jax.distributed coordinator's key-value store (`key_value_set`, `blocking_key_value_get`):
    how processes agree on a host-side fact without a device collective.

    jax (0.12) has no public accessor for it: `jax.distributed` exports initialize / is_initialized /
    shutdown, and `jax.experimental.multihost_utils` only device collectives (broadcast_one_to_all,
    process_allgather, sync_global_devices), one of which deadlocked over gloo on the next gather
    (eval.run.process0_says); jax's own array_serialization reads this same client. So this is the
    package's one private jax import, kept here and failing loudly if jax moves it."""
    from jax._src import distributed as _distributed

    client = getattr(getattr(_distributed, "global_state", None), "client", None)
    if client is None:
        raise RuntimeError(
            "no jax.distributed coordinator client: call jax.distributed.initialize first "
            "(or this jax version keeps it elsewhere)"
        )
    return client
