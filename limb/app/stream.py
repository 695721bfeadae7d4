"""Live streams over Lab Streaming Layer (``limb stream``; ``pip install "limb[stream]"``).

Two roles, each an LSL program:

- :func:`run_stream` (``limb stream --in NAME --out NAME [--emg-model M [--mode hybrid|assisted]
  [--emg-weight W]]``): an inlet of joint angles (or
  markers, solved per sample by :class:`online.ik.MarkerIK`), the foot load and EMG, one
  :class:`online.session.Session` tick per input sample, and an outlet of muscle forces, knee
  forces, flags and alarms at the input's rate. Every input sample is answered once, in order.
- :func:`run_replay` (``limb stream --replay trial.mot --out NAME``): plays a recorded trial
  into an outlet at its own rate (or ``rate_hz``), for testing without a lab.

Input channels, by the labels (and units) in the stream's ``desc/channels/channel`` metadata:

========================================  ====================================================
label                                      meaning
========================================  ====================================================
limb coordinate (``knee_flexion``) or      the angle; unit ``deg`` or ``rad`` (none: refused,
                                           unless ``angle_unit``/``--angle-unit`` says it)
OpenSim name (``knee_angle_r``)
``<marker>_x``, ``_y``, ``_z``             a marker of the model's marker set (pelvis frame of
                                           the fixed-base limb); unit ``m`` or ``mm`` (default
                                           ``m``); used when no coordinate channel is present
``force_vx/vy/vz``, ``force_px/py/pz``,    the foot load in the world (pelvis) frame [N], [m],
``torque_x/y/z`` (or OpenSim's             [N m] (the units a channel states: ``kN``, ``mm``,
``ground_force_vx``, ...)                  ``cm``, ``N mm`` converted; others refused); absent:
                                           zero, warned at start-up; a force without its
                                           point, or a partial triple, refused; another label
                                           that looks like a load (``Fx``, ``FP1_Fy``,
                                           ``cop_x``) refused
type ``EMG``, label = a channel of the     the EMG envelope of that channel (or label
EMG model (``emg_<name>`` too)             ``emg_<name>``); the names the ``--emg-model``
                                           reads: an ankle parameter file's muscles
                                           (``tib_ant_r``, ``soleus_r``, ``med_gas_r``,
                                           ``lat_gas_r``), an ``emg_model.json``'s channels
                                           (``EmgModel.channels``, e.g. walk36's nine)
========================================  ====================================================

The EMG model (``--emg-model``), one of two kinds told apart by the file's own artefact kind
(:mod:`limb.app.emgfile`, read once):

- an ankle parameter file (``limb ankle identify``): the 2024 paper's ankle model
  (:class:`online.session.AnkleHill`) gives its four muscles' Hill forces each tick, the soft
  targets of the ``fusion`` solver;
- an ``emg_model.json`` (``limb emg calibrate``, ``limb emg from-ankle``): the EMG-informed
  modes of ``limb estimate --emg --emg-model`` per tick (``--mode hybrid|assisted``,
  ``--emg-weight W``; a bounded solver, ``dual`` by default): each sample's envelopes fill the
  :class:`online.session.Session`'s EMG buffer, its activation dynamics, targets and the dual
  QP run in the one compiled tick at the input's nominal rate (the envelopes normalised, or
  divided by the model's ``emg_max``; NaN held, saturated or clipped envelopes flagged
  ``emg``, 512). A ``qiu2024`` model (``limb emg from-ankle``) integrates its fibre states
  over whole trials and is refused at start-up, before any stream is opened (per tick, give
  its ankle parameter file: the fusion solver).

Output channels (``cf_double64``): ``<muscle>_force_N``, the knee columns
(:data:`online.knee.KNEE_COLUMNS`), ``flags``, ``alarm_level``, ``alarm_reasons``,
``input_timestamp_s`` (the input sample's time stamp on this machine's LSL clock), ``tick_us``;
labels, units and types in ``desc/channels``, and what ran in ``desc/limb``. An answer's LSL
time stamp is the local clock when it was pushed, so ``timestamp - input_timestamp_s`` is the
end-to-end latency.

Clocks: the inlet uses LSL's clock synchronisation (``proc_clocksync``: the remote time stamps
are mapped onto the local clock with the offsets LSL measures continuously); nothing else is
corrected. ``local=True`` (``--local``) keeps LSL on this machine (``ResolveScope = machine``,
IPv4 only): for replays and tests.
"""

from __future__ import annotations

import math
import re
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Final

import numpy as np
from numpy.typing import NDArray

from limb.conventions import FLAGS_INFORMATIONAL
from limb.errors import DataFileError, InputError

if TYPE_CHECKING:  # pragma: no cover
    from limb.app.emgfile import EmgFile

FloatArray = NDArray[np.float64]

__all__ = ["LOAD_CHANNELS", "LOCAL_CONFIG", "InputLayout", "ReplayTrial", "StreamReport",
           "input_layout", "lsl", "output_channels", "read_replay", "run_replay",
           "run_stream", "stream_emg", "stream_info"]

LOAD_CHANNELS: Final[tuple[str, ...]] = (
    "force_vx", "force_vy", "force_vz", "force_px", "force_py", "force_pz",
    "torque_x", "torque_y", "torque_z")
"""The foot-load channel labels: force [N], point [m], moment [N m]."""
_LOAD_UNITS: Final[tuple[str, ...]] = ("N",) * 3 + ("m",) * 3 + ("N m",) * 3
LOAD_ALIASES: Final[dict[str, str]] = {
    **{f"ground_force_{a}": f"force_{a}" for a in ("vx", "vy", "vz", "px", "py", "pz")},
    **{f"ground_torque_{a}": f"torque_{a}" for a in "xyz"}}
"""OpenSim's external-loads labels (a .mot's ``ground_force_vx``, ...) read as the load
channels."""
LOAD_UNIT_SCALE: Final[tuple[dict[str, float], ...]] = (
    {"": 1.0, "N": 1.0, "newton": 1.0, "kN": 1e3},
    {"": 1.0, "m": 1.0, "mm": 1e-3, "cm": 1e-2},
    {"": 1.0, "N m": 1.0, "Nm": 1.0, "N.m": 1.0, "N*m": 1.0, "N mm": 1e-3, "Nmm": 1e-3,
     "N.mm": 1e-3})
"""The units a load channel may state (force, point, moment) and their factors to N, m,
N m (none stated: N, m, N m)."""
_LOAD_PREFIX = r"(?i)^(?:\d+_|[lr]_|fp\d+_)?(?:ground_)?"
_FORCEISH = re.compile(_LOAD_PREFIX + r"(?:f|force|grf|cop|force_p)_?v?[xyz]\d*$")
"""Labels that look like a foot force or centre of pressure component (``Fx``, ``FP1_Fy``,
``1_ground_force_vx``, ``cop_x``) but are not limb's: refused (read as zero: a wrong force)."""
_TORQUEISH = re.compile(_LOAD_PREFIX + r"(?:t|m|torque|moment)_?[xyz]\d*$")
"""Torque-like labels (``Tz``, ``Mx``): refused with force-like ones only (alone they may be a
pose's translations or an actuator's torques)."""

LOCAL_CONFIG: Final[str] = """[ports]
IPv6 = disable
[multicast]
ResolveScope = machine
[log]
level = -2
"""
"""The LSL configuration of ``local=True``: discovery on this machine only (127.0.0.1)."""

_LOCAL_SET = False


def lsl(local: bool = False) -> Any:
    """The ``pylsl`` module (:func:`limb.optional.require`: one line naming ``limb[stream]``
    when it is missing); ``local``: this machine only (:data:`LOCAL_CONFIG`; must come before
    any other LSL call of the process)."""
    global _LOCAL_SET
    from limb.optional import require

    pylsl = require("pylsl", "stream", "limb stream (Lab Streaming Layer)")
    if local and not _LOCAL_SET:
        pylsl.set_config_content(LOCAL_CONFIG)
        _LOCAL_SET = True
    return pylsl


# ----------------------------------------------------------------------------- input layout
@dataclass(frozen=True)
class InputLayout:
    """Where each input of a tick is in an input sample.

    Attributes
    ----------
    q_cols, q_scale : (n,) channel of each limb coordinate and its factor to [rad] (with
        its OpenSim sign); empty with markers.
    marker_cols : (k, 3) channels of each marker's x, y, z (empty with coordinates).
    marker_scale : factor to [m].
    markers : the marker names (order of ``marker_cols``).
    load_cols : (9,) channels of :data:`LOAD_CHANNELS` (-1: absent, zero).
    emg_cols : (e,) channels of the EMG model's muscles.
    load_scale : (9,) each load channel's factor to N, m, N m (its stated unit).
    """

    q_cols: NDArray[np.intp]
    q_scale: FloatArray
    marker_cols: NDArray[np.intp]
    marker_scale: float
    markers: tuple[str, ...]
    load_cols: NDArray[np.intp]
    emg_cols: NDArray[np.intp]
    load_scale: FloatArray = field(default_factory=lambda: np.ones(9))


def _channels(info: Any) -> list[tuple[str, str, str]]:
    """``(label, unit, type)`` of each channel of an LSL stream info (its ``desc``)."""
    out = []
    ch = info.desc().child("channels").child("channel")
    while not ch.empty():
        out.append((ch.child_value("label"), ch.child_value("unit"), ch.child_value("type")))
        ch = ch.next_sibling("channel")
    return out


def input_layout(channels: Sequence[tuple[str, str, str]], coordinates: Sequence[str],
                 markers: Sequence[str] = (), emg_muscles: Sequence[str] = (),
                 where: str = "input stream", *, emg_what: str = "the EMG model",
                 angle_unit: str | None = None) -> InputLayout:
    """The :class:`InputLayout` of an input stream's ``(label, unit, type)`` channels.

    ``emg_muscles``: the EMG channels the EMG model reads (an ankle parameter file's muscles,
    an ``emg_model.json``'s channels), each a channel labelled with its name or
    ``emg_<name>``; ``emg_what`` names that model in a refusal. ``angle_unit`` (``deg`` or
    ``rad``, ``limb stream --angle-unit``): the unit of coordinate channels that state none;
    without it such a channel is refused (radians read as degrees, or the reverse, would give
    wrong forces that no check catches).

    Raises
    ------
    DataFileError : a coordinate, the markers or an EMG channel missing; an unknown unit; a
        coordinate channel without a unit and no ``angle_unit``.
    """
    from limb.conventions import OPENSIM_COORDINATES

    labels = [c[0] for c in channels]
    index = {lab: i for i, lab in enumerate(labels)}
    q_cols, q_scale = [], []
    have_q = any(c in index or OPENSIM_COORDINATES.get(c, ("",))[0] in index
                 for c in coordinates)
    if have_q:
        for c in coordinates:
            os_name, sign = OPENSIM_COORDINATES.get(c, ("", 1.0))
            if c in index:
                i, s = index[c], 1.0
            elif os_name in index:
                i, s = index[os_name], sign
            else:
                raise DataFileError(f"{where}: no channel for coordinate {c!r} (label {c!r} or "
                                    f"{os_name!r}); its channels are: {', '.join(labels)}")
            unit = channels[i][1] or angle_unit or ""
            if not unit:
                raise DataFileError(f"{where}: coordinate channel {labels[i]!r} states no "
                                    "unit; set its desc/channels/channel/unit to deg or rad, "
                                    "or give --angle-unit deg|rad")
            if unit not in ("deg", "degrees", "rad", "radians"):
                raise DataFileError(f"{where}: channel {labels[i]!r} has unit {unit!r}; angles "
                                    "must be in deg or rad")
            q_cols.append(i)
            q_scale.append(s * (math.pi / 180.0 if unit.startswith("deg") else 1.0))
    mcols: list[list[int]] = []
    mscale = 1.0
    if not have_q:
        present = [m for m in markers if f"{m}_x" in index]
        if not present:
            raise DataFileError(f"{where}: neither coordinate channels ({', '.join(coordinates)}"
                                ") nor marker channels (<marker>_x/_y/_z of the model's marker "
                                f"set); its channels are: {', '.join(labels) or 'none'}")
        for m in markers:
            cols = [index.get(f"{m}_{a}", -1) for a in "xyz"]
            mcols.append(cols)
        units = {channels[index[f"{m}_x"]][1] for m in present}
        if units - {"", "m", "mm"}:
            raise DataFileError(f"{where}: marker units {sorted(units)} must be m or mm")
        mscale = 1e-3 if "mm" in units else 1.0
    alias = {LOAD_ALIASES.get(lab, lab): i for i, lab in enumerate(labels)}
    load_cols = [alias.get(lab, -1) for lab in LOAD_CHANNELS]
    load_scale = []
    for k, j in enumerate(load_cols):
        unit = channels[j][1].strip() if j >= 0 else ""
        table = LOAD_UNIT_SCALE[k // 3]
        if unit not in table:
            raise DataFileError(f"{where}: load channel {labels[j]!r} has unit {unit!r}; "
                                f"{('forces', 'points', 'moments')[k // 3]} must be in "
                                f"{', '.join(u for u in table if u)} (or state none: "
                                f"{_LOAD_UNITS[k]})")
        load_scale.append(table[unit])
    used = set(load_cols)
    taken = used | set(q_cols) | {j for row in mcols for j in row}
    rest = [(i, lab) for i, lab in enumerate(labels) if i not in taken]
    odd = [lab for _, lab in rest if _FORCEISH.match(lab)]
    if odd:
        odd += [lab for _, lab in rest if _TORQUEISH.match(lab)]
        raise DataFileError(f"{where}: channel{'s' if len(odd) > 1 else ''} "
                            f"{', '.join(repr(x) for x in odd)} look{'' if len(odd) > 1 else 's'}"
                            " like a foot load but limb reads the leg's foot load from "
                            f"{', '.join(LOAD_CHANNELS)} (or OpenSim's ground_force_vx, ...), "
                            "one foot's: label the leg's so and leave the others out of the "
                            "stream (a load read as zero would be a wrong force)")
    for k, what in enumerate(("force", "point", "moment")):
        have = [LOAD_CHANNELS[3 * k + a] for a in range(3) if load_cols[3 * k + a] >= 0]
        lack = [LOAD_CHANNELS[3 * k + a] for a in range(3) if load_cols[3 * k + a] < 0]
        if have and lack:
            raise DataFileError(f"{where}: the foot load's {what} has {', '.join(have)} but "
                                f"not {', '.join(lack)}: give all three (a missing one would "
                                "read as zero)")
    if load_cols[0] >= 0 and load_cols[3] < 0:
        raise DataFileError(f"{where}: the foot force comes without its point of application "
                            "(force_px, force_py, force_pz [m], world frame): the force would "
                            "act at the pelvis origin; give the point (the centre of pressure)")
    emg_cols = []
    for m in emg_muscles:
        i = index.get(m, index.get(f"emg_{m}", -1))
        if i < 0:
            raise DataFileError(f"{where}: no EMG channel {m!r} of {emg_what} (label {m!r} or "
                                f"'emg_{m}'; it reads {', '.join(emg_muscles)}); the stream's "
                                f"channels are: {', '.join(labels)}; label its EMG channels "
                                "with those names, or give an EMG model of its channels")
        emg_cols.append(i)
    return InputLayout(np.array(q_cols, dtype=np.intp), np.array(q_scale, dtype=float),
                       np.array(mcols, dtype=np.intp).reshape(-1, 3), mscale,
                       tuple(markers) if mcols else (), np.array(load_cols, dtype=np.intp),
                       np.array(emg_cols, dtype=np.intp), np.array(load_scale, dtype=float))


def output_channels(muscles: Sequence[str]) -> list[tuple[str, str, str]]:
    """``(label, unit, type)`` of the output stream's channels."""
    from online.knee import KNEE_COLUMNS

    out = [(f"{m}_force_N", "N", "MuscleForce") for m in muscles]
    out += [(k, "N", "KneeForce") for k in KNEE_COLUMNS]
    out += [("flags", "bitmask", "Flags"), ("alarm_level", "level", "Alarm"),
            ("alarm_reasons", "bitmask", "Alarm"), ("input_timestamp_s", "s", "Timestamp"),
            ("tick_us", "us", "Timing")]
    return out


def stream_info(pylsl: Any, name: str, kind: str, channels: Sequence[tuple[str, str, str]],
                rate: float, source_id: str, meta: dict[str, str]) -> Any:
    """An LSL ``StreamInfo`` (``cf_double64``) with ``desc/channels/channel`` (label, unit,
    type) and ``desc/limb`` (``meta``)."""
    info = pylsl.StreamInfo(name, kind, len(channels), rate, pylsl.cf_double64, source_id)
    chans = info.desc().append_child("channels")
    for label, unit, typ in channels:
        c = chans.append_child("channel")
        c.append_child_value("label", label)
        c.append_child_value("unit", unit)
        c.append_child_value("type", typ)
    node = info.desc().append_child("limb")
    for k, v in meta.items():
        node.append_child_value(k, v)
    return info


def _resolve(pylsl: Any, name: str, timeout: float) -> Any:
    found = pylsl.resolve_byprop("name", name, 1, timeout)
    if not found:
        raise InputError(f"no LSL stream named {name!r} found within {timeout:g} s; start its "
                         "source (or 'limb stream --replay trial.mot --out NAME'), check the "
                         "name, or raise --wait")
    return found[0]


# ----------------------------------------------------------------------------- the stream
def stream_emg(path: str | EmgFile | None, mode: str | None = None,
               weight: float | None = None) -> tuple[EmgFile | None, str, float]:
    """The EMG model file of ``limb stream --emg-model`` (:func:`limb.app.emgfile.
    load_emg_file`: an ankle parameter file or an ``emg_model.json``, by its own kind; a
    path, read once, or the file as read), checked before any LSL work, with the
    EMG-informed mode and weight it runs (``None``: ``hybrid``, 1).

    Parameters
    ----------
    path : the ``--emg-model`` file (or the file as read), ``None`` without one.
    mode, weight : ``--mode``, ``--emg-weight`` as given (``None``: not given).

    Returns
    -------
    ``(file or None, mode, weight)``.

    Raises
    ------
    OptionError : ``mode``/``weight`` without an ``emg_model.json`` (no file, or an ankle
        parameter file: the fusion solver has neither); a bad mode or weight; a ``qiu2024``
        model (its fibre states are integrated over whole trials, not per tick).
    ArtefactError : a file of another kind, or damaged.
    """
    from limb.app.commands.args import EMG_MODE_DEFAULT, EMG_WEIGHT_DEFAULT
    from limb.errors import OptionError

    given = ([f"--mode {mode}"] if mode is not None else []) + \
        ([f"--emg-weight {weight:g}"] if weight is not None else [])
    fix = ("give --emg-model an emg_model.json ('limb emg calibrate' or 'limb emg "
           f"from-ankle'), or drop {' and '.join(given)}")
    if path is None or path == "":
        if given:
            raise OptionError(f"{' and '.join(given)}: the EMG-informed modes need an "
                              f"emg_model.json; {fix}")
        return None, EMG_MODE_DEFAULT, EMG_WEIGHT_DEFAULT
    from limb.app.emgfile import EmgFile, load_emg_file

    f = path if isinstance(path, EmgFile) else load_emg_file(path, "--emg-model")
    path = f.path
    if f.emg_model is None:
        if given:
            raise OptionError(f"{' and '.join(given)}: --emg-model '{path}' is an ankle "
                              f"parameter file ({f.kind!r}), whose Hill forces are the "
                              f"fusion solver's targets (no EMG-informed mode); {fix}")
        return f, EMG_MODE_DEFAULT, EMG_WEIGHT_DEFAULT
    from online.emg import NOT_PER_TICK, check_options

    if not f.emg_model.per_tick:
        raise OptionError(f"--emg-model '{path}': {NOT_PER_TICK.format(f.emg_model.hill)}; "
                          "limb stream runs per tick: give it the ankle parameter file of "
                          "'limb ankle identify' (the fusion solver) or an emg_model.json of "
                          "'limb emg calibrate'")
    m = EMG_MODE_DEFAULT if mode is None else mode
    w = EMG_WEIGHT_DEFAULT if weight is None else float(weight)
    check_options(m, w)
    return f, m, w


@dataclass
class StreamReport:
    """What :func:`run_stream` / :func:`run_replay` did.

    Attributes
    ----------
    samples : input samples answered (stream) or pushed (replay).
    stopped : why it stopped (``"samples"``, ``"duration"``, ``"idle"``, ``"interrupted"``,
        ``"lost"``, ``"end of trial"``).
    tick_us : (samples,) the session's tick times [us] (stream).
    latency_s : (samples,) push time minus the input's time stamp [s] (stream).
    levels : (3,) samples at alarm level 0, 1, 2 (stream).
    flagged : samples with estimator flags other than the informational ones
        (:data:`~limb.conventions.FLAGS_INFORMATIONAL`: ``bounds``) (stream).
    timestamps : (samples,) the time stamps pushed (replay) [s, LSL clock].
    """

    samples: int = 0
    stopped: str = ""
    tick_us: FloatArray = field(default_factory=lambda: np.zeros(0))
    latency_s: FloatArray = field(default_factory=lambda: np.zeros(0))
    levels: NDArray[np.int64] = field(default_factory=lambda: np.zeros(3, dtype=np.int64))
    flagged: int = 0
    timestamps: FloatArray = field(default_factory=lambda: np.zeros(0))


def run_stream(in_name: str, out_name: str, *, model_dir: str | None = None,
               table: Any = None, table_text: str = "none", solver: str | None = None,
               emg_model: str | EmgFile | None = None, emg_mode: str | None = None,
               emg_weight: float | None = None, profile: str | None = None,
               local: bool = False, wait_s: float = 30.0, idle_s: float = 30.0,
               samples: int = 0, duration_s: float = 0.0, angle_unit: str | None = None,
               say: Callable[[str], None] = print) -> StreamReport:
    """Answer every sample of the LSL stream ``in_name`` on a new outlet ``out_name`` (see the
    module documentation).

    Parameters
    ----------
    model_dir : the model folder (default: the shipped limb); table : a loaded
        :class:`online.table.CoefficientTable` or ``None``; solver : a solver name
        (default closed form; ``fusion`` with an ankle parameter file, ``dual`` with an
        ``emg_model.json``).
    emg_model : an EMG model file (its path, or as :func:`stream_emg` read it), told apart
        by its own kind (:func:`limb.app.emgfile.load_emg_file`): an ankle parameter file
        (``limb ankle identify``: its muscles' forces from the EMG channels become the
        ``fusion`` solver's targets) or an
        ``emg_model.json`` (``limb emg calibrate``, ``limb emg from-ankle``: the EMG-informed
        modes per tick, the channels' envelopes into the :class:`online.session.Session`).
    emg_mode, emg_weight : the EMG-informed mode (``hybrid``, ``assisted``) and the hybrid
        targets' weight of an ``emg_model.json`` (``None``: ``hybrid``, 1, as ``limb
        estimate``); refused with an ankle parameter file or without ``emg_model``.
    profile : a patient profile (:mod:`online.monitor`): alarms in the output.
    local : LSL on this machine only.
    wait_s : how long to wait for the input stream, and for a consumer of the output [s].
    idle_s : stop when no input arrived for this long [s] (0: never).
    samples, duration_s : stop after this many answers / seconds (0: no limit).
    angle_unit : the unit (``deg``, ``rad``) of coordinate channels whose metadata state none
        (:func:`input_layout`; ``None``: such channels are refused).

    Raises
    ------
    DependencyError : pylsl missing. InputError : no such input stream in ``wait_s``; an
        ``emg_model.json`` with an input stream of no nominal rate.
    OptionError : ``emg_mode``/``emg_weight`` without an ``emg_model.json``, or bad; a
        ``qiu2024`` EMG model (whole trials only: refused before any stream is opened).
    ArtefactError : an EMG model file of another kind (or damaged).
    DataFileError : input channels that do not give the coordinates (or markers), or lack
        one of the EMG model's channels.
    """
    import limb
    from limb.model import LimbModel
    from online.monitor import Monitor, load_profile
    from online.session import AnkleHill, Session

    # the EMG model file first: its refusals come before any LSL work
    emg_file, mode, weight = stream_emg(emg_model, emg_mode, emg_weight)
    if emg_file is not None and emg_file.emg_model is not None and solver:
        from online.emg import check_solver

        check_solver(solver)  # (the Session would refuse it only once the stream is found)
    pylsl = lsl(local)
    model = LimbModel(model_dir)
    hill = None
    params = geometry = None
    if emg_file is not None and emg_file.fusion:
        params, geometry = emg_file.params, emg_file.geometry
    emg_m = emg_file.emg_model if emg_file is not None else None
    emg_path = emg_file.path if emg_file is not None else None
    monitor = Monitor(load_profile(profile)) if profile else None

    info = _resolve(pylsl, in_name, wait_s)
    rate = float(info.nominal_srate())
    if params is not None and geometry is not None:
        from limb.ankle.predictor import AnklePredictor

        hill = AnkleHill(AnklePredictor(params, geometry, rate if rate > 0 else 100.0))
    if emg_m is not None:
        if not rate > 0:
            raise InputError(f"input stream {in_name!r} has no nominal rate (irregular, "
                             f"{rate:g} Hz); the EMG model's activation dynamics need the "
                             "envelopes' rate: give the stream its nominal rate")
        session = Session(model, table, solver=solver, monitor=monitor, emg_model=emg_m,
                          emg_mode=mode, emg_weight=weight, rate_hz=rate)
    else:
        session = Session(model, table, solver=solver, hill=hill, monitor=monitor)
    inlet = pylsl.StreamInlet(info, max_buflen=360, recover=True,
                              processing_flags=pylsl.proc_clocksync, as_numpy=True)
    full = inlet.info(timeout=wait_s)
    # the first clock offset takes LSL's probes (~0.5 s): measure it before any sample flows,
    # or the first answers wait for it
    inlet.time_correction(timeout=wait_s)
    from limb.errors import LimbError
    from limb.markers import model_marker_set

    try:
        marker_set = model_marker_set(model_dir)
        ms_names = tuple(mk.name for mk in marker_set.markers)
    except LimbError:  # a model folder without a marker set: coordinate channels only
        marker_set, ms_names = None, ()
    emg_names: tuple[str, ...] = ()
    emg_what = "the EMG model"
    if hill is not None:
        emg_names = hill.muscles
        emg_what = f"the ankle parameter file '{emg_path}'"
    elif emg_m is not None:
        emg_names = emg_m.channels
        emg_what = f"the EMG model '{emg_path}'"
    layout = input_layout(_channels(full), model.coordinates, ms_names, emg_names,
                          f"input stream {in_name!r}", emg_what=emg_what,
                          angle_unit=angle_unit)
    ik = None
    marker_cols = layout.marker_cols
    if marker_cols.size and marker_set is not None:
        from online.ik import MarkerIK

        ik = MarkerIK(model, marker_set)  # the fast IK, warm-started frame to frame
        marker_cols = marker_cols[[layout.markers.index(nm) for nm in ik.marker_names]]
    missing_marker = marker_cols < 0
    names = session.names
    chans = output_channels(names)
    meta = {"version": limb.__version__, "input": in_name, "model": model_dir or "default limb",
            "table": table_text, "solver": session.estimator.solver_name,
            "profile": profile or "none", "emg_model": emg_path or "none",
            **({"emg_mode": f"{mode} (emg-weight {weight:g}), channels "
                            f"{', '.join(emg_m.channels)}"} if emg_m is not None else {}),
            "clock": "timestamp = local clock at push; input_timestamp_s = the input's, "
                     "clock-corrected (LSL proc_clocksync)"}
    out_info = stream_info(pylsl, out_name, "MuscleForces", chans, rate,
                            f"limb-{out_name}", meta)
    outlet = pylsl.StreamOutlet(out_info, chunk_size=1, max_buffered=360)
    m = len(names)
    buf = np.zeros(len(chans))
    s = session.sample()
    session.warmup(batch=False)  # the first ticks load the compiled code (and the clock
    # of the EMG model's rate check restarts: the warm-up's time 0 is not the stream's)
    if emg_m is not None:
        session.estimator.emg_arrays.reset()  # the first real envelope starts at steady state
    if monitor is not None:
        monitor.reset()
    say(f"limb stream: {in_name} ({full.channel_count()} channels, {rate:g} Hz) -> {out_name} "
        f"({len(chans)} channels); waiting for a consumer of {out_name}")
    if not (layout.load_cols >= 0).any():
        say("limb stream: warning: the input stream has no foot-load channel ("
            f"{', '.join(LOAD_CHANNELS)}): every tick runs with zero foot load")
    elif not (layout.load_cols[:3] >= 0).all():
        say("limb stream: warning: the input stream lacks force channel"
            f"{'s' if (layout.load_cols[:3] < 0).sum() > 1 else ''} "
            + ", ".join(c for c, j in zip(LOAD_CHANNELS[:3], layout.load_cols[:3], strict=True)
                        if j < 0) + ": read as zero")
    if not outlet.wait_for_consumers(wait_s):
        raise InputError(f"no consumer of the output stream {out_name!r} within {wait_s:g} s; "
                         "open an inlet on it (or raise --wait)")
    inlet.open_stream(timeout=wait_s)
    report = StreamReport()
    ticks: list[float] = []
    lat: list[float] = []
    q_cols, q_scale, load_cols = layout.q_cols, layout.q_scale, layout.load_cols
    has_load = load_cols >= 0
    lc = np.where(has_load, load_cols, 0)
    load_scale = layout.load_scale
    load = np.zeros(9)
    emg = np.zeros(layout.emg_cols.size) if layout.emg_cols.size else None
    emg_cols = layout.emg_cols
    # an emg_model.json: the own sample's emg *is* the compiled tick's buffer (filled in place)
    tick_emg = s.emg if emg_m is not None else None
    t_start = time.monotonic()
    last_input = t_start
    local_clock = pylsl.local_clock
    stopped = ""
    try:
        while True:
            x, ts = inlet.pull_sample(timeout=0.2)
            now = time.monotonic()
            if ts is None:
                if idle_s > 0 and now - last_input > idle_s:
                    stopped = "idle"
                    break
                if duration_s > 0 and now - t_start > duration_s:
                    stopped = "duration"
                    break
                continue
            last_input = now
            if ik is None:
                np.multiply(x[q_cols], q_scale, out=s.q)
            else:
                y = x[marker_cols] * layout.marker_scale
                y[missing_marker] = np.nan
                s.q[:] = ik.solve_frame(y).q
            np.copyto(load, np.where(has_load, x[lc] * load_scale, 0.0))
            s.force[:] = load[0:3]
            s.point[:] = load[3:6]
            s.moment[:] = load[6:9]
            if tick_emg is not None:
                np.take(x, emg_cols, out=tick_emg)
            elif emg is not None:
                np.take(x, emg_cols, out=emg)
                s.emg = emg
            s.time = float(ts)
            r = session.tick(s)
            st = r.step
            buf[:m] = st.forces
            buf[m:m + 4] = st.knee
            buf[m + 4] = st.flags
            buf[m + 5] = r.alarm_level
            buf[m + 6] = r.alarms
            buf[m + 7] = ts
            buf[m + 8] = r.time_us
            t_out = local_clock()
            outlet.push_sample(buf, t_out)
            ticks.append(r.time_us)
            lat.append(t_out - ts)
            report.levels[r.alarm_level] += 1
            report.flagged += bool(st.flags & ~FLAGS_INFORMATIONAL)
            report.samples += 1
            if samples and report.samples >= samples:
                stopped = "samples"
                break
            if duration_s > 0 and now - t_start > duration_s:
                stopped = "duration"
                break
    except KeyboardInterrupt:
        stopped = "interrupted"
    except Exception as exc:
        if type(exc).__name__ != "LostError":
            raise
        stopped = "lost"
    report.stopped = stopped
    report.tick_us = np.array(ticks)
    report.latency_s = np.array(lat)
    del inlet, outlet
    return report


# ----------------------------------------------------------------------------- the replay
@dataclass(frozen=True, eq=False)
class ReplayTrial:
    """A recorded trial as the replay plays it: ``time`` (N,) [s], ``data`` (N, channels),
    ``channels`` ``(label, unit, type)``, ``rate_hz`` the nominal rate."""

    time: FloatArray
    data: FloatArray
    channels: tuple[tuple[str, str, str], ...]
    rate_hz: float
    notes: tuple[str, ...] = ()


def read_replay(kinematics: str | Path, loads: str | Path | None = None,
                emg: str | Path | None = None, *, rate_hz: float | None = None,
                loads_xml: str | None = None, body: str = "calcn_r",
                model_dir: str | None = None) -> ReplayTrial:
    """The channels of a fixed-base trial for :func:`run_replay`: the limb coordinates [deg],
    the foot load (:data:`LOAD_CHANNELS`) and the EMG columns (type ``EMG``), on the
    kinematics' times or, with ``rate_hz``, resampled linearly onto a grid of that rate.

    Raises
    ------
    DataFileError : a floating-base trial (pelvis columns), fewer than two rows, a bad rate.
    """
    from limb.io.loads import select_foot_loads
    from limb.io.storage import read_table
    from limb.model import LimbModel
    from limb.trial import has_pelvis, prepare_trial

    kin = read_table(kinematics)
    if kin.n_rows < 2:
        raise DataFileError(f"{kinematics}: a replay needs at least 2 rows, got {kin.n_rows}")
    if has_pelvis(kin):
        raise DataFileError(f"{kinematics}: a floating-base trial (pelvis columns); the replay "
                            "streams fixed-base (robot) trials: joint angles and the foot load")
    model = LimbModel(model_dir)
    fl, _ = select_foot_loads(str(loads) if loads else None, loads_xml, body)
    prep = prepare_trial(kin, fl, model, body=body)
    t = prep.time
    cols = [np.degrees(prep.Q), prep.force, prep.point, prep.moment]
    chans = [(c, "deg", "Angle") for c in model.coordinates]
    chans += [(lab, u, "Load") for lab, u in zip(LOAD_CHANNELS, _LOAD_UNITS, strict=True)]
    if emg:
        e = read_table(emg)
        # (NaN beyond the EMG's span: the session flags those samples, as a trial's)
        cols.append(np.column_stack([np.interp(t, e.time, e.column(c), left=np.nan,
                                               right=np.nan) for c in e.labels]))
        chans += [(c, "", "EMG") for c in e.labels]
    data = np.hstack(cols)
    own = 1.0 / float(np.median(np.diff(t)))
    if rate_hz is not None:
        if not (0.0 < rate_hz <= 100_000.0):
            raise DataFileError(f"--rate {rate_hz!r} must be in (0, 100000] Hz")
        grid = t[0] + np.arange(int(math.floor((t[-1] - t[0]) * rate_hz)) + 1) / rate_hz
        data = np.column_stack([np.interp(grid, t, data[:, j]) for j in range(data.shape[1])])
        t, own = grid, float(rate_hz)
    notes = tuple(n for n in prep.notes if n == "no external load" or n.startswith("warning"))
    return ReplayTrial(t, data, tuple(chans), own, notes)


def run_replay(trial: ReplayTrial, out_name: str, *, local: bool = False,
               wait_s: float = 30.0, samples: int = 0, repeat: bool = False,
               linger_s: float = 1.0, say: Callable[[str], None] = print) -> StreamReport:
    """Play ``trial`` into the LSL outlet ``out_name`` at its rate, from when a consumer
    connects; each sample's time stamp is the local clock when it was pushed (the schedule
    is ``t0 + k / rate``, slept to, never busy-waited). ``samples``: stop after that many
    (``repeat`` loops the trial); ``linger_s``: keep the outlet open that long after the last
    sample so that its consumers receive it.

    Raises
    ------
    InputError : no consumer within ``wait_s``.
    """
    import limb

    pylsl = lsl(local)
    info = stream_info(pylsl, out_name, "Kinematics", trial.channels, trial.rate_hz,
                        f"limb-replay-{out_name}", {"version": limb.__version__,
                                                    "replay": "limb stream --replay"})
    outlet = pylsl.StreamOutlet(info, chunk_size=1, max_buffered=360)
    N = trial.time.size
    total = samples if samples else (N if not repeat else 0)
    say(f"limb stream --replay: {N} samples at {trial.rate_hz:g} Hz on {out_name}; waiting "
        "for a consumer")
    if not outlet.wait_for_consumers(wait_s):
        raise InputError(f"no consumer of the replay stream {out_name!r} within {wait_s:g} s; "
                         "start 'limb stream --in NAME ...' (or raise --wait)")
    time.sleep(0.2)  # the consumer's connection settles before the first sample
    period = 1.0 / trial.rate_hz
    stamps: list[float] = []
    local_clock = pylsl.local_clock
    t0 = time.perf_counter()
    k = 0
    stopped = "end of trial"
    try:
        while total == 0 or k < total:
            due = t0 + k * period
            wait = due - time.perf_counter()
            if wait > 0:
                time.sleep(wait)
            ts = local_clock()
            outlet.push_sample(trial.data[k % N], ts)
            stamps.append(ts)
            k += 1
            if not repeat and not samples and k >= N:
                break
            if samples and k >= samples:
                stopped = "samples"
                break
            if not repeat and k >= N:
                break
    except KeyboardInterrupt:
        stopped = "interrupted"
    time.sleep(max(0.0, linger_s))
    del outlet
    return StreamReport(samples=k, stopped=stopped, timestamps=np.array(stamps))
