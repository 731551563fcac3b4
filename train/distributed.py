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
