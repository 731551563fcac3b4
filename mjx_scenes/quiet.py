"""Drop mujoco-mjx's notice that its optional Warp backend is not installed.

`mujoco.mjx.warp` tries `import warp` at import time and, when Warp is absent, prints two lines on
stdout ("Failed to import warp: No module named 'warp'", the same for mujoco_warp). Warp is a GPU
backend this project never uses, so the lines only cluttered every command (and the JSON some of
them print on stdout). `install()` adds an import hook for that one module that filters out exactly
those two lines while it executes; anything else printed then still comes through, and a Warp that
is installed but fails to import is still reported. Nothing here imports mujoco.
"""

from __future__ import annotations

import contextlib
import importlib.abc
import importlib.machinery
import io
import re
import sys

_MODULE = "mujoco.mjx.warp"
_NOTICE = re.compile(r"^Failed to import (warp|mujoco_warp): No module named 'warp'\s*$")


class _QuietWarpFinder(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path, target=None):
        if name != _MODULE:
            return None
        spec = importlib.machinery.PathFinder.find_spec(name, path, target)
        if spec is None or spec.loader is None or not hasattr(spec.loader, "exec_module"):
            return spec
        run = spec.loader.exec_module

        def exec_module(module) -> None:
            buf = io.StringIO()
            try:
                with contextlib.redirect_stdout(buf):
                    run(module)
            finally:
                kept = [ln for ln in buf.getvalue().splitlines(keepends=True) if not _NOTICE.match(ln)]
                if kept:
                    sys.stdout.write("".join(kept))

        spec.loader.exec_module = exec_module  # this module's own loader instance only
        return spec


def install() -> None:
    """Idempotent; effective for imports of mujoco.mjx that happen after it."""
    if not any(isinstance(f, _QuietWarpFinder) for f in sys.meta_path):
        sys.meta_path.insert(0, _QuietWarpFinder())
