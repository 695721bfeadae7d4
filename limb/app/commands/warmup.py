"""``limb warmup``: compile the kernels once, as a visible step (see :mod:`limb.app.warmup`).

    limb warmup [--model DIR]
"""

from __future__ import annotations

import argparse
from typing import Any


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "warmup", help="compile (or load from the cache) every compiled kernel once",
        description="Run every compiled kernel of the online loop, the trial batch and the "
                    "EMG-driven ankle model once: the first run after an install compiles "
                    "them (minutes on 2 cores, cached next to the package), later runs load "
                    "them in about a second. 'limb demo' runs it first.")
    p.add_argument("--model", metavar="DIR", help="model folder (default: the shipped limb)")
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    import sys

    from limb.app.warmup import warmup
    from limb.model import LimbModel

    warmup(LimbModel(args.model), report=lambda s: print(s, file=sys.stderr, flush=True))
    return 0
