"""One base exception for the whole package, and its typed subclasses.

Every error says which value was wrong, what was allowed and, where there is one, how to fix it.
"""

from __future__ import annotations

import argparse


class LimbError(Exception):
    """Base class of every error raised by limb."""


class InputError(LimbError, ValueError):
    """An input value, shape or unit is wrong (raised at the API boundary)."""


class OptionError(InputError, argparse.ArgumentTypeError):
    """A command-line option's value is wrong: raised by an argparse ``type=`` converter, which
    argparse turns into its usage line and ``error: argument --x: <message>`` (exit code 2)."""


class NoAttributeError(LimbError, AttributeError):
    """A package has no such public name (raised by the lazy ``__getattr__`` of ``limb``,
    ``online`` and ``offline_tables``; an ``AttributeError`` as Python's import machinery
    expects)."""


class CoordinateRangeError(InputError):
    """A coordinate value lies outside its allowed range."""

    def __init__(
        self, coordinate: str, value: float, lower: float, upper: float, unit: str = "rad"
    ):
        self.coordinate = coordinate
        self.value = value
        self.lower = lower
        self.upper = upper
        msg = (f"coordinate '{coordinate}' = {value:.6g} {unit} is outside its range "
               f"[{lower:.6g}, {upper:.6g}] {unit}")
        if unit == "rad":
            d = 180.0 / 3.141592653589793
            msg += f" ({value * d:.4g} deg; range [{lower * d:.4g}, {upper * d:.4g}] deg)"
        super().__init__(msg)


class UnknownNameError(LimbError, KeyError):
    """A muscle, coordinate, marker or column name is not known; the message lists valid names."""

    def __init__(self, kind: str, name: str, valid: list[str] | tuple[str, ...],
                 message: str | None = None):
        self.kind = kind
        self.name = name
        self.valid = tuple(valid)
        super().__init__(message or f"unknown {kind} '{name}'; valid {kind}s are: "
                         f"{', '.join(self.valid)}")

    def __str__(self) -> str:  # KeyError would otherwise quote the message
        return str(self.args[0])


class ModelFileError(LimbError):
    """A model file (.osim, URDF, muscle set, marker set) is malformed.

    The message names the file, the element and the line.
    """


class DataFileError(LimbError):
    """A data file (.sto, .mot, .trc, .c3d, .csv, .mat) is malformed or lacks a column."""


class WriteError(LimbError, OSError):
    """A file cannot be written: its path is a directory, the disk is full or read-only, no
    permission. The message names the destination (not a temporary file) and the fix."""


class ArtefactError(LimbError):
    """An offline artefact (table, parameter set) cannot be used.

    ``reason`` is one of ``"missing"``, ``"truncated"``, ``"corrupted"``, ``"version"``,
    ``"stale"``, ``"mismatch"``; the message says how to rebuild it.
    """

    def __init__(self, message: str, reason: str):
        self.reason = reason
        super().__init__(message)


class SolverError(LimbError):
    """A numerical solver failed or a problem is infeasible (outside the online loop)."""


class DependencyError(LimbError, ImportError):
    """An optional dependency is missing; the message says what to ``pip install``."""
