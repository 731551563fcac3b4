"""One error path for the three command lines (`python -m record`, `python -m train`,
`python -m eval`): a user's mistake ends in one line on stderr, never a traceback.

* exit 2, usage: argparse (`choices`, the value types below, `parser.error`);
* exit 1, data: a file that is missing, damaged or not what it should be, as `error: <file>: <problem>`
  (`UserError`, the project's data errors, OSErrors that name a file);
* a closed stdout (`... | head`) ends quietly with 141 (128 + SIGPIPE, as `cat` does); Ctrl-C
  with "interrupted" and 130.

It lives in record/, the upstream package, so that train and eval can import it. It imports nothing
heavy: the project's error types are matched from the modules already imported (a module not
imported cannot have raised), and importing it installs mjx_scenes' filter of mujoco-mjx's
"Failed to import warp" notice before anything imports mujoco.mjx.
"""

from __future__ import annotations

import argparse
import os
import sys
from typing import Callable, Sequence

from mjx_scenes import quiet

quiet.install()  # before anything imports mujoco.mjx (mjx_scenes' own import does the same)

# The project's data errors (module, class): each message already names the file and the problem.
_DATA_ERRORS = (
    ("record.dataset", "DatasetError"),
    ("record.thesis_format", "ThesisFormatError"),
    ("record.calibration", "CalibrationError"),
    ("record.glove", "GloveLost"),
)


class UserError(Exception):
    """A mistake in what the user gave (a file, a folder, a name): the message names it and says
    what is wrong. Ends the command with exit 1."""


def data_errors() -> tuple[type[BaseException], ...]:
    """UserError and the project's data error classes among the modules imported so far."""
    found: list[type[BaseException]] = [UserError]
    for mod, name in _DATA_ERRORS:
        m = sys.modules.get(mod)
        if m is not None and hasattr(m, name):
            found.append(getattr(m, name))
    return tuple(found)


def warn(message: str) -> None:
    """A warning on stderr (never on stdout, which may carry --json)."""
    print(f"warning: {message}", file=sys.stderr)


def main_guard(main: Callable[[], int], extra: Sequence[type[BaseException]] = ()) -> int:
    """Run a CLI's main() and turn a user's mistake into one line and an exit code (see the module
    docstring). `extra`: more exception types that this CLI treats as data errors."""
    try:
        code = main()
        sys.stdout.flush()  # a closed pipe shows here, not in the interpreter's exit
        return code
    except BrokenPipeError:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())  # the interpreter's last flush goes nowhere
        return 141
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except (*data_errors(), *extra) as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    except OSError as e:
        if e.filename is None:
            raise  # not about a file the user named: a real failure, keep its traceback
        print(f"error: {e.filename}: {e.strerror or e}", file=sys.stderr)
        return 1


# --- argparse value types (exit 2 with the flag named) --------------------------------------------


def _int(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None


def positive_int(text: str) -> int:
    v = _int(text)
    if v < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {v}")
    return v


def nonnegative_int(text: str) -> int:
    v = _int(text)
    if v < 0:
        raise argparse.ArgumentTypeError(f"must be 0 or more, got {v}")
    return v


def nonnegative_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not v >= 0:
        raise argparse.ArgumentTypeError(f"must be 0 or more, got {text}")
    return v


def positive_float(text: str) -> float:
    """A finite number above 0 (a mass, a time step: inf is no value for them)."""
    v = nonnegative_float(text)
    if v == 0 or v == float("inf"):
        raise argparse.ArgumentTypeError(f"must be a finite number more than 0, got {text}")
    return v


def float_list(text: str) -> list[float]:
    """Comma-separated numbers, e.g. `0,5,10`."""
    try:
        return [float(v) for v in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected comma-separated numbers") from None


def int_list(text: str) -> list[int]:
    """Comma-separated integers, e.g. `0,1,2`."""
    try:
        return [int(v) for v in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected comma-separated integers") from None
