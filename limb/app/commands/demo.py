"""``limb demo``: the whole pipeline on the embedded default data (see :mod:`limb.app.demo`).

    limb demo [--out DIR] [--quick] [--no-browser]
"""

from __future__ import annotations

import argparse
from typing import Any


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "demo", help="run the online loop, an ankle identification and the EMG fusion on the "
                     "bundled data and write a report folder",
        description="On the shipped limb: the online force loop on the bundled synthetic "
                    "squat (QP, dual and closed form, per-sample timings), a fast EMG Hill ankle "
                    "identification on walk36, the EMG-informed QP on walk36 at several "
                    "weights, the EMG-driven Hill model of walk36's nine channels calibrated "
                    "and used in the hybrid and assisted modes; writes forces (.sto), PNG "
                    "plots, a Meshcat HTML page and a summary into --out. The default "
                    "coefficient table is built on first use and cached in $LIMB_CACHE or "
                    "~/.cache/limb.")
    p.add_argument("--out", default="limb-demo", metavar="DIR",
                   help="report folder (default: ./limb-demo)")
    p.add_argument("--quick", action="store_true",
                   help="coarse table and small budgets (tests, CI)")
    p.add_argument("--no-browser", action="store_true",
                   help="do not try a headless-Chromium screenshot of the HTML page")
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    import sys

    from limb.app.demo import run_demo

    res = run_demo(args.out, quick=args.quick, browser=not args.no_browser,
                   report=lambda s: print(s, file=sys.stderr))
    print(res.text)
    return 0
