"""The one-page PNG report of a lab import (matplotlib, Agg backend): the text of
:meth:`limb.lab.trial.LabTrial.text`, then the vertical ground reaction per foot (each plate's
contacts shaded by the foot they went to), the marker gaps (marker x frame) and the EMG
envelopes."""

from __future__ import annotations

import io
import textwrap
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from limb.io.atomic import atomic_write
from limb.optional import require

if TYPE_CHECKING:
    from limb.lab.trial import LabTrial

__all__ = ["plot_report", "require_plots"]

_COLOURS = {"right": "tab:red", "left": "tab:blue", "": "0.5"}


def require_plots() -> None:
    """Raise :class:`~limb.errors.DependencyError` now if matplotlib is missing (before the
    work)."""
    require("matplotlib", "plots", "the lab import report")


def plot_report(trial: LabTrial, path: str | Path) -> None:
    """Write the report page of ``trial`` to ``path`` (PNG)."""
    matplotlib = require("matplotlib", "plots", "the lab import report")
    matplotlib.use("Agg")
    plt = require("matplotlib.pyplot", "plots", "the lab import report")

    text = []
    for line in trial.text().splitlines():
        indent = " " * (len(line) - len(line.lstrip()) + 4)
        text += textwrap.wrap(line, 150, subsequent_indent=indent) or [""]
    fig = plt.figure(figsize=(8.27, 11.69), dpi=110)
    n_text = min(len(text), 60)
    top = 0.985
    fig.text(0.03, top, "\n".join(text[:n_text]) + ("\n..." if len(text) > n_text else ""),
             va="top", ha="left", family="monospace", fontsize=5.6)
    h_text = min(0.45, 0.0095 * (n_text + 2))
    gs = fig.add_gridspec(3, 1, left=0.09, right=0.97, bottom=0.04,
                          top=top - h_text - 0.03, hspace=0.42)
    # plate forces per foot
    ax = fig.add_subplot(gs[0])
    L = trial.loads
    if L is not None:
        for foot in ("right", "left"):
            ax.plot(L.time, L.feet[foot].force[:, 1], color=_COLOURS[foot], lw=0.9,
                    label=f"{foot} foot (vertical)")
        for p in L.plates:
            for c in p.contacts:
                ax.axvspan(c.start, c.stop, color=_COLOURS[c.foot], alpha=0.08)
                y = c.peak * 1.02
                ax.text(0.5 * (c.start + c.stop), y, f"plate {c.plate}"
                        + ("" if c.foot else " (no foot)") + (" partial" if c.partial else ""),
                        ha="center", va="bottom", fontsize=6)
        peaks = [c.peak for p in L.plates for c in p.contacts]
        if peaks:
            ax.set_ylim(top=1.15 * max(peaks))
        ax.axhline(L.threshold, color="0.6", lw=0.6, ls=":", label=f"threshold {L.threshold:g} N")
        ax.legend(loc="upper right", fontsize=6)
    else:
        ax.text(0.5, 0.5, "no force plates", ha="center", va="center", transform=ax.transAxes)
    ax.set_title("ground reaction on each foot [N] (OpenSim Y)", fontsize=8)
    ax.set_xlabel("time [s]", fontsize=7)
    ax.tick_params(labelsize=6)
    ax.grid(alpha=0.3)
    # marker gaps
    ax = fig.add_subplot(gs[1])
    m = trial.markers
    present = np.all(np.isfinite(m.positions), axis=2).T.astype(float)
    if present.size:
        t0, t1 = float(m.time[0]), float(m.time[-1])
        ax.imshow(present, aspect="auto", interpolation="nearest", cmap="Greys", vmin=0, vmax=1,
                  extent=(t0, t1, len(m.names) - 0.5, -0.5))
        ax.set_yticks(range(len(m.names)))
        ax.set_yticklabels(m.names, fontsize=max(2.5, min(6.0, 160.0 / max(1, len(m.names)))))
    ax.set_title("markers present (black) per frame", fontsize=8)
    ax.set_xlabel("time [s]", fontsize=7)
    ax.tick_params(axis="x", labelsize=6)
    # EMG
    ax = fig.add_subplot(gs[2])
    E = trial.emg
    if E is not None:
        for j, name in enumerate(E.muscles):
            ax.plot(E.time, E.values[:, j], lw=0.8, label=name)
        ax.legend(loc="upper right", fontsize=5, ncol=4)
        ax.set_title(f"EMG envelopes (normalised to {E.normalisation})", fontsize=8)
    else:
        ax.text(0.5, 0.5, "no EMG (give an EMG map)", ha="center", va="center",
                transform=ax.transAxes)
        ax.set_title("EMG envelopes", fontsize=8)
    ax.set_xlabel("time [s]", fontsize=7)
    ax.tick_params(labelsize=6)
    ax.grid(alpha=0.3)
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    atomic_write(path, buf.getvalue())
