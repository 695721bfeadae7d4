"""The ``limb`` command line.

Each sub-command lives in a module of :mod:`limb.app.commands` that exposes
``register(subparsers)``; the module adds its parser(s) and sets ``func`` to a handler
``handler(args) -> int``. Heavy imports happen inside the handlers so that ``limb --help``
stays fast.
"""

from __future__ import annotations

import argparse
import importlib
import os
import signal
import sys
import threading
from collections.abc import Sequence
from typing import Any

from limb import __version__
from limb.errors import LimbError

COMMAND_MODULES: tuple[str, ...] = (
    "limb.app.commands.model",
    "limb.app.commands.ankle",
    "limb.app.commands.tables",
    "limb.app.commands.estimate",
    "limb.app.commands.emg",
    "limb.app.commands.markers",
    "limb.app.commands.lab",
    "limb.app.commands.view",
    "limb.app.commands.demo",
    "limb.app.commands.warmup",
    "limb.app.commands.monitor",
    "limb.app.commands.stream",
    "limb.app.commands.cohort",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="limb",
        description="Lower-limb muscle, ligament and knee-contact force estimation.",
    )
    parser.add_argument("--version", action="version", version=f"limb {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 1
    # SIGTERM (a job scheduler's stop, `kill`) ends a command as Ctrl-C does: its files
    # written whole or not at all, the temporary ones removed (ux17 6: it left a 62-68 MB
    # temporary file), a cohort's summary of what finished
    term = _on_sigterm_interrupt()
    try:
        rc = int(args.func(args) or 0)
        sys.stdout.flush()  # a closed pipe shows here, not at the interpreter's exit
        return rc
    except LimbError as exc:
        print(f"limb: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # Ctrl-C: one line, no traceback
        print("\nlimb: interrupted; every file limb writes is written whole or not at all "
              "(an output of this run is either complete or left as it was)", file=sys.stderr)
        return 130
    except BrokenPipeError:  # stdout closed early (`limb moment-arms -o - | head`): no traceback
        devnull = os.open(os.devnull, os.O_WRONLY)  # Python flushes stdout again at exit
        os.dup2(devnull, sys.stdout.fileno())
        return 1
    finally:
        if term is not None:
            signal.signal(signal.SIGTERM, term)


def _on_sigterm_interrupt() -> Any:
    """Make SIGTERM raise :class:`KeyboardInterrupt`, as SIGINT does (Python's own
    ``signal.default_int_handler``; in the main thread only); the previous handler, to
    restore, or ``None``."""
    if threading.current_thread() is not threading.main_thread():
        return None
    try:
        return signal.signal(signal.SIGTERM, signal.default_int_handler)
    except (ValueError, OSError):  # pragma: no cover - no signals here
        return None


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
