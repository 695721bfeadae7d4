"""The session pipeline: the whole per-sample chain, built once.

    [raw EMG -> envelope] -> [EMG-driven Hill forces] -> solver -> knee forces
        -> [monitors] -> [sinks]

A :class:`Session` is built from a model, a table, a solver and optional parts:

- ``envelope``: a streaming EMG envelope (e.g. :class:`limb.ankle.emg.StreamingEnvelope`),
  raw EMG in, normalised envelope out, causal, one sample per tick;
- ``hill``: an EMG-driven Hill model (:class:`HillModel`: e.g. :class:`AnkleHill` around the
  2024 paper's :class:`limb.ankle.predictor.AnklePredictor`) whose muscle forces become soft
  targets of the ``fusion`` solver;
- ``monitors``: :class:`Monitor` objects that judge each result (a safety monitor, issue 12);
- ``sinks``: :class:`Sink` objects that receive each result (a recorder, a stream outlet).

:meth:`Session.tick` runs the chain for one :class:`Sample` on preallocated buffers and returns
one :class:`SessionResult` (views, valid until the next tick); :meth:`Session.sample` gives a
preallocated sample to fill in place, so a control loop allocates nothing per tick.
:meth:`Session.run` runs a prepared trial (:class:`limb.trial.PreparedTrial`) through the same
estimator (compiled and parallel for the closed form).
"""

from __future__ import annotations

import math
import numbers
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from limb.conventions import FLAG_EMG, FLAG_NONFINITE
from limb.errors import InputError, UnknownNameError
from limb.model import LimbModel
from online.estimator import ForceEstimator
from online.jit import bound_entry
from online.objective import Objective
from online.results import BatchResult, StepResult

if TYPE_CHECKING:  # pragma: no cover
    from limb.emgmodel import EmgModel
from online.tick import NEED_DIRECT, PRE_FAILED
from online.tick_call import tick_call
from online.tick_packed import tick_self

if TYPE_CHECKING:  # pragma: no cover
    from limb.ankle.predictor import AnklePredictor
    from limb.trial import PreparedTrial
    from online.monitor import MonitorState
    from online.table import CoefficientTable

__all__ = ["AnkleHill", "Envelope", "HillModel", "Monitor", "Sample", "Session",
           "SessionResult", "Sink"]

FloatArray = NDArray[np.float64]

_SLOW = NEED_DIRECT | PRE_FAILED
_clock = time.perf_counter


@runtime_checkable
class Envelope(Protocol):
    """A causal EMG envelope: ``process(raw (T, channels)) -> (T, channels)`` normalised."""

    def process(self, raw: ArrayLike) -> FloatArray:
        ...


@runtime_checkable
class HillModel(Protocol):
    """An EMG-driven Hill model of some of the limb's muscles.

    ``muscles`` (k names of the limb's muscle set) and ``coordinates`` (the limb coordinates it
    reads, in its order); ``step(envelope (channels,), q (len(coordinates),)) -> (k,)`` forces
    [N] for one sample (streaming, keeps its state); ``predict(envelope (N, channels),
    Q (N, len(coordinates))) -> (N, k)`` forces [N] over a record; ``flags``: the last call's
    substitutions (an int after ``step``, an (N,) array after ``predict``; 0: none), which the
    session turns into :data:`~limb.conventions.FLAG_EMG`."""

    muscles: tuple[str, ...]
    coordinates: tuple[str, ...]
    flags: int | NDArray[np.int64]

    def step(self, envelope: FloatArray, q: FloatArray) -> FloatArray:
        """One sample's forces (streaming: the model keeps its state between calls).

        Parameters
        ----------
        envelope : (channels,) the normalised EMG envelope.
        q : (len(coordinates),) the coordinates it reads [rad].

        Returns
        -------
        (k,) forces of :attr:`muscles` [N].
        """
        ...

    def predict(self, envelope: FloatArray, Q: FloatArray) -> FloatArray:
        """Forces over a whole record.

        Parameters
        ----------
        envelope : (N, channels) the normalised EMG envelopes.
        Q : (N, len(coordinates)) the coordinates it reads [rad].

        Returns
        -------
        (N, k) forces of :attr:`muscles` [N].
        """
        ...


@runtime_checkable
class Monitor(Protocol):
    """Judges one result: returns a bit mask (0: nothing to report), never raises, bounded
    time."""

    def check(self, result: SessionResult) -> int:
        """Judge one tick's result.

        Parameters
        ----------
        result : the tick's :class:`SessionResult` (views: copy what you keep).

        Returns
        -------
        int : a bit mask (0: nothing to report), OR'ed into :attr:`SessionResult.alarms`.
        """
        ...


@runtime_checkable
class Sink(Protocol):
    """Receives each result (copy what you keep: the arrays are views)."""

    def write(self, result: SessionResult) -> None:
        """Receive one tick's result.

        Parameters
        ----------
        result : the tick's :class:`SessionResult` (views, valid until the next tick).
        """
        ...


class AnkleHill:
    """:class:`HillModel` of the 2024 paper's ankle predictor
    (:class:`limb.ankle.predictor.AnklePredictor`: TA, soleus, GM, GL).

    Parameters
    ----------
    predictor : the identified predictor (its EMG channels are its muscles, in order).
    """

    def __init__(self, predictor: AnklePredictor):
        self.predictor = predictor
        self.muscles = tuple(predictor.params.muscle_names)
        self.coordinates = tuple(predictor.coordinates)
        self.flags: int | NDArray[np.int64] = 0

    def step(self, envelope: FloatArray, q: FloatArray) -> FloatArray:
        """One sample's forces (:meth:`limb.ankle.predictor.AnklePredictor.step`).

        Parameters
        ----------
        envelope : (k,) EMG envelope per muscle of the predictor, in its EMG unit (the
            predictor divides by its ``emg_max``).
        q : (len(coordinates),) the predictor's coordinates [rad].

        Returns
        -------
        (k,) musculotendon forces [N] (the predictor's view, overwritten next call).

        Raises
        ------
        InputError : wrong shapes (raised by the predictor).
        """
        self.predictor.step(envelope, q)
        self.flags = self.predictor.flags
        return self.predictor.forces

    def predict(self, envelope: FloatArray, Q: FloatArray) -> FloatArray:
        """Forces over a record (the predictor's batch path,
        :meth:`limb.ankle.predictor.AnklePredictor.predict`).

        Parameters
        ----------
        envelope : (N, k) EMG envelopes per muscle, in the predictor's EMG unit.
        Q : (N, len(coordinates)) the predictor's coordinates [rad].

        Returns
        -------
        (N, k) musculotendon forces [N] (k = 4 for the 2024 paper's muscles); invalid
        samples substituted, their flags in :attr:`flags`.

        Raises
        ------
        InputError : wrong shapes (raised by the predictor).
        """
        out = self.predictor.predict(envelope, Q)
        self.flags = out.flags
        return out.force


EMG_GAP_SAMPLES = 4.0
"""[samples] an interval between two ticks of an EMG-informed session longer than this many
of the EMG model's sample periods is flagged ``FLAG_EMG`` at once (samples were lost: the
activation dynamics advance one sample a tick)."""


@dataclass
class Sample:
    """One tick's inputs (fill the arrays in place and pass the same object every tick; a
    session's own sample copies an array assigned to a field into its buffer).

    Attributes
    ----------
    q : (n,) coordinates [rad].
    force, point, moment : (3,) the foot load, world frame [N], [m], [N m].
    v, a : (n,) velocities [rad/s] and accelerations [rad/s^2], or ``None`` (quasi-static).
    tau_full : (nv,) precomputed open-chain generalized forces, or ``None``.
    emg : (channels,) raw EMG (with an envelope part) or the normalised envelope, or ``None``.
    time : the sample's time stamp [s].
    """

    q: FloatArray
    force: FloatArray = field(default_factory=lambda: np.zeros(3))
    point: FloatArray = field(default_factory=lambda: np.zeros(3))
    moment: FloatArray = field(default_factory=lambda: np.zeros(3))
    v: FloatArray | None = None
    a: FloatArray | None = None
    tau_full: FloatArray | None = None
    emg: FloatArray | None = None
    time: float = 0.0

    def __setattr__(self, name: str, value: object) -> None:
        """A session's own sample (:meth:`Session.sample`) keeps its buffers: assigning an
        array to one of them (``smp.q = q``) copies it in, as ``smp.q[:] = q`` does (a new
        array there would never reach the compiled tick, which reads the buffers); ``v``,
        ``a`` or ``tau_full`` on a kind without them is refused; ``emg`` without a buffer
        (a Hill model's session) is set as given. ``time`` must be a real number (a string,
        ``None`` or a bool is refused); a name that is not a field is refused (a typo such
        as ``smp.tim = t`` would leave the time as it was)."""
        if name == "time":
            if type(value) is not float:
                if isinstance(value, bool) or not isinstance(value, numbers.Real):
                    raise InputError(f"Sample.time must be a number [s], got {value!r} "
                                     f"({type(value).__name__}): set it to the sample's time "
                                     "stamp, e.g. smp.time = 0.001 * k")
                value = float(value)
            object.__setattr__(self, name, value)
            return
        if name not in _FIELDS and not name.startswith("_"):
            raise InputError(f"Sample has no field {name!r}: its fields are "
                             f"{', '.join(sorted(_FIELDS))}")
        own = self.__dict__.get("_session_buffers")
        if own is not None and name in _BUFFERS:
            if name in own:
                cur = self.__dict__[name]
                try:
                    val = np.asarray(value, dtype=float)
                except (TypeError, ValueError):
                    raise InputError(f"Sample.{name} must be numbers of shape {cur.shape}, "
                                     f"got {value!r}") from None
                if val.shape != cur.shape:
                    raise InputError(f"Sample.{name} must have shape {cur.shape}, got "
                                     f"{val.shape}")
                cur[...] = val
                return
            if name != "emg":  # (a Hill model's envelope is given per tick, as set)
                raise InputError(f"this session sample has no {name} buffer: take the sample "
                                 "of its kind (Session.sample('dynamic') for v and a, "
                                 "'tau_full' for tau_full)")
            if value is not None and not self.__dict__.get("_emg_used", True):
                raise InputError("Sample.emg was given to the own sample of a session "
                                 "without an EMG model, Hill model or envelope: it would "
                                 "change nothing; give the Session emg_model="
                                 "limb.emgmodel.load_emg_model('emg_model.json') (or leave "
                                 "emg None)")
        object.__setattr__(self, name, value)


_BUFFERS = frozenset({"q", "force", "point", "moment", "v", "a", "tau_full", "emg"})
_FIELDS = _BUFFERS | {"time"}


@dataclass
class SessionResult:
    """One tick's outputs (views, valid until the next tick).

    Attributes
    ----------
    step : the estimator's :class:`~online.results.StepResult` (forces, activations, tau,
        residual, knee, flags).
    hill_forces : (k,) the Hill model's forces [N] this tick (empty without one).
    envelope : (channels,) the EMG envelope this tick (empty without EMG).
    alarms : the monitors' bit masks OR'ed (0 without monitors; for the safety monitor the
        reasons of :data:`limb.conventions.ALARMS`).
    time : the sample's time stamp [s].
    time_us : the whole chain's wall time [us].
    safety : the safety monitor's outputs (``Session(monitor=...)``: level, reasons, margins;
        views updated every tick), else ``None``.
    emg_activations : (k,) the EMG model's muscle activations this tick [-] (EMG-informed
        modes; a view, empty without).
    """

    step: StepResult
    hill_forces: FloatArray
    envelope: FloatArray
    alarms: int = 0
    time: float = 0.0
    time_us: float = 0.0
    safety: MonitorState | None = None
    emg_activations: FloatArray = field(default_factory=lambda: np.zeros(0))
    safeties: tuple[MonitorState, ...] = ()
    """Every safety monitor's state (``monitor=`` and those in ``monitors=``)."""

    @property
    def flags(self) -> int:
        return self.step.flags

    @property
    def alarm_level(self) -> int:
        """The safety monitors' alarm level this tick, the highest of them (0 ok, 1 warning,
        2 stop; 0 without one)."""
        if len(self.safeties) > 1:
            return max(s.level for s in self.safeties)
        return 0 if self.safety is None else self.safety.level


class Session:
    """The per-sample chain (see the module documentation).

    A session is not thread-safe: its tick reads and writes preallocated buffers (and the
    compiled tick runs without the GIL), so two threads ticking one session corrupt each
    other's forces. Give each thread its own session; sessions on the same model and table
    are independent.

    Parameters
    ----------
    model : the limb.
    table : a coefficient table, or ``None`` (coefficients computed directly).
    solver : a solver name (:func:`online.solvers.make_solver`); default ``"fusion"`` with a
        ``hill`` model, else ``"closed-form"``.
    envelope : a streaming envelope for raw EMG (optional; without it ``Sample.emg`` is taken
        as the normalised envelope).
    hill : an EMG-driven :class:`HillModel` (optional; needs the ``fusion`` solver).
    emg_muscles : without ``hill``: the muscles whose Hill forces :meth:`run` is given
        (``hill_forces=``), for the ``fusion`` solver.
    fusion_weight : the Hill targets' weight ``w`` [-].
    free_coordinates : coordinates whose generalized force is not imposed (``fusion``).
    monitors, sinks : see :class:`Monitor`, :class:`Sink`.
    monitor : the safety monitor (:class:`online.monitor.Monitor`), checked first; its level
        and margins are :attr:`SessionResult.safety`. Monitors with an ``attach(muscles,
        coordinates)`` method are attached to the model's names here.
    emg_model, emg_mode, emg_weight, emg_band, rate_hz : the EMG-informed modes
        (:class:`ForceEstimator`, :mod:`online.emg`): ``Sample.emg`` then holds the
        channels' normalised envelopes at ``rate_hz`` [Hz] (the own samples' ``emg`` is the
        compiled tick's buffer: fill it in place, one compiled call per tick; ticks whose
        ``Sample.time`` steps leave half to twice ``1 / rate_hz`` three times in a row are
        flagged ``emg``: the activation dynamics assume the rate); :meth:`run`
        takes a trial's envelopes (``emg=``). A ``qiu2024`` model (the 2024 paper's
        musculotendon unit, :meth:`limb.emgmodel.EmgModel.from_ankle`) runs over whole
        trials only (:meth:`emg_targets`: its fibre states are integrated along the record):
        its own samples carry no envelope and a sample's ``emg`` raises
        :class:`~limb.errors.OptionError` (per tick, use :class:`AnkleHill` with the
        ``fusion`` solver).
    patella, foot_body, compiled, objective, ligaments, tibial_slope, **solver_options : as
        :class:`ForceEstimator`.

    Raises
    ------
    InputError : a Hill model with a solver other than ``fusion``; from
        :class:`ForceEstimator`: bad areas, unknown foot body.
    UnknownNameError : an EMG muscle, a Hill model's coordinate or (``fusion``) a free
        coordinate that the model lacks.
    SolverError : unknown solver or option (:func:`online.solvers.make_solver`).
    """

    def __init__(self, model: LimbModel, table: CoefficientTable | None = None, *,
                 solver: str | None = None, envelope: Envelope | None = None,
                 hill: HillModel | None = None, emg_muscles: tuple[str, ...] = (),
                 fusion_weight: float = 1.0,
                 free_coordinates: tuple[str, ...] = (), monitors: Sequence[Monitor] = (),
                 sinks: Sequence[Sink] = (), monitor: Monitor | None = None,
                 patella: bool = True, foot_body: str = "calcn_r",
                 compiled: bool = True, objective: Objective | None = None,
                 ligaments: str = "cruciates", emg_model: EmgModel | None = None,
                 emg_mode: str = "hybrid", emg_weight: float = 1.0, emg_band: float = 0.25,
                 rate_hz: float = 100.0, tibial_slope: float = 0.0,
                 **solver_options: float):
        kind = solver or ("fusion" if hill is not None else "dual" if emg_model is not None
                          else "closed-form")
        if hill is not None and kind != "fusion":
            raise InputError(f"a Hill model's forces are targets of the 'fusion' solver; got "
                             f"solver {kind!r} (use solver='fusion', or drop hill=)")
        self.model = model
        self.hill = hill
        self.envelope = envelope
        if hill is not None:
            emg_muscles = tuple(hill.muscles)
        self.estimator = ForceEstimator(model, table, solver=kind, emg_muscles=emg_muscles,
                                        fusion_weight=fusion_weight,
                                        free_coordinates=free_coordinates, patella=patella,
                                        foot_body=foot_body, compiled=compiled,
                                        objective=objective, ligaments=ligaments,
                                        emg_model=emg_model, emg_mode=emg_mode,
                                        emg_weight=emg_weight, emg_band=emg_band,
                                        rate_hz=rate_hz, tibial_slope=tibial_slope,
                                        **solver_options)
        self._hill_cols = (np.array([model.coordinate_index(c) for c in hill.coordinates],
                                    dtype=np.intp) if hill is not None else np.zeros(0, np.intp))
        self._q_hill = np.zeros(self._hill_cols.size)
        self.monitor = monitor
        self.monitors = ((monitor,) if monitor is not None else ()) + tuple(monitors)
        for mon in self.monitors:
            attach = getattr(mon, "attach", None)
            if callable(attach):
                attach(self.names, model.coordinates)
        self.sinks = tuple(sinks)
        self._no_emg = np.zeros(0)
        ins = self.estimator.inputs
        buf = self.estimator.buffers
        self.emg_model = emg_model
        self._tick_emg = emg_model is not None and emg_model.per_tick
        self._emg_hz, self._emg_t, self._emg_off = float(rate_hz), math.nan, 0
        # (a qiu2024 model runs over whole trials: its own samples carry no envelope)
        ein = self.estimator.emg_arrays.emg_in if self._tick_emg else None
        if ein is not None:  # an own sample whose emg is never filled is missing, not zero
            ein.fill(np.nan)
        self._own = Sample(ins["q"], ins["Fe"], ins["Pe"], ins["Me"], emg=ein)
        self._kinds = {
            "loads": self._own,
            "tau_full": Sample(ins["q"], ins["Fe"], ins["Pe"], ins["Me"], tau_full=buf.tf,
                               emg=ein),
            "dynamic": Sample(ins["q"], ins["Fe"], ins["Pe"], ins["Me"], v=buf.v_in,
                              a=buf.a_in, emg=ein)}
        used = envelope is not None or hill is not None or emg_model is not None
        for own in self._kinds.values():  # assigning to their buffers copies in
            object.__setattr__(own, "_session_buffers", frozenset(
                nm for nm in _BUFFERS if getattr(own, nm) is not None))
            object.__setattr__(own, "_emg_used", used)
        self._tf_own = self._kinds["tau_full"]
        self._dyn_own = self._kinds["dynamic"]
        pk = self.estimator.engine.pack
        self._sc = pk.scalars
        self._tf_slot, self._dyn_slot = pk.slot("tf_given"), pk.slot("dyn_given")
        self._emg_slot = pk.slot("e_given")
        self._plain = hill is None and envelope is None
        self._fast = self.estimator.fast_tick
        # the common tick: the own loads sample, one compiled call, nothing before it
        self._quick = (self._fast is not None and self._plain and emg_model is None)
        self._code: int = self._fast[1] if self._fast is not None else 0
        self._table: np.ndarray | None = self._fast[0] if self._fast is not None else None
        # the compiled tick for exactly these two objects, bound at its first call
        self._tick: Callable[[int, np.ndarray | None], int] = self._bind_tick
        self._call: Callable[[], int] | None = None  # the quick tick's no-argument call
        # the safety monitor's state: monitor=, else the first safety Monitor of monitors=
        # (alarm_level read 0 during a stop when it came in the list)
        from online.monitor import Monitor as SafetyMonitor

        safeties = [m for m in self.monitors if isinstance(m, SafetyMonitor)]
        safety = monitor if monitor is not None else (safeties[0] if safeties else None)
        state = getattr(safety, "state", None) if safety is not None else None
        self.result = SessionResult(self.estimator.result, np.zeros(len(emg_muscles)),
                                    self._no_emg, safety=state,
                                    safeties=tuple(m.state for m in safeties))
        if emg_model is not None:
            self.result.emg_activations = self.estimator.emg_targets

    def _bind_tick(self, code: int, table: np.ndarray | None) -> int:
        """The first compiled tick: binds :attr:`_tick` to its entry point for the session's
        code and pack (:func:`online.jit.bound_entry`: no per-call typing), then runs it."""
        self._tick = bound_entry(tick_self, code, table)
        if self._quick:
            # the same tick as a built-in of no arguments (online.tick_call: 0.07 against
            # 0.3 us a call on the development VM), held by the closure with the table
            self._call = tick_call(code, table)  # type: ignore[arg-type]
            self.tick = self._quick_tick()  # type: ignore[method-assign,assignment]
        return int(self._tick(code, table))

    def _quick_tick(self) -> Callable[[Sample], SessionResult]:
        """:meth:`tick` bound as the instance's ``tick`` at its first compiled tick (a session
        without Hill model, envelope or EMG model): its common case (an own sample of any
        kind, one compiled call, then the monitors and sinks if any) reads its objects from
        the closure instead of the session's attributes (measured 2.57 against 2.71 us a
        closed-form squat tick on the development VM); a sample of the user's own takes the
        method, and a tick the compiled call cannot finish the estimator's step, as the
        method does."""
        own, r = self._own, self.result
        entry = self._call  # (bound by _bind_tick before this closure is made; the table it
        assert entry is not None  # points at is the session's, held by general and finish)
        tf_own, dyn_own, sc = self._tf_own, self._dyn_own, self._sc
        tf_slot, dyn_slot = self._tf_slot, self._dyn_slot
        st = r.step
        general = Session.tick.__get__(self)
        clock, slow = _clock, _SLOW
        watched = bool(self.monitors or self.sinks)
        finish = self._finish

        def tick(sample: Sample) -> SessionResult:
            t0 = clock()
            if sample is own:
                fl = entry()
            elif sample is tf_own:  # (the precomputed tau_full in the tick's buffer)
                sc[tf_slot] = 1.0
                fl = entry()
                sc[tf_slot] = 0.0
            elif sample is dyn_own:  # (v and a in the tick's buffers)
                sc[dyn_slot] = 1.0
                fl = entry()
                sc[dyn_slot] = 0.0
            else:
                return general(sample)
            if not fl & slow:
                st.flags = fl
                if watched:  # the monitors and sinks see the tick (as the method)
                    st.time_us = (clock() - t0) * 1e6  # (the monitor's overrun check)
                    return finish(r, sample, t0, False)
                r.time = sample.time  # (alarms stay 0: no monitor)
                st.time_us = r.time_us = (clock() - t0) * 1e6
                return r
            if sample is own:
                self.estimator.step_inputs()
                return self._finish(r, sample, t0)
            return self._python_tick(r, sample, t0)

        tick.__doc__ = Session.tick.__doc__
        return tick

    @property
    def names(self) -> tuple[str, ...]:
        """The muscle names (the order of every force vector)."""
        return self.estimator.names

    def sample(self, kind: str = "loads") -> Sample:
        """The session's own preallocated sample, to fill in place every tick: its ``q``,
        ``force``, ``point`` and ``moment`` are the compiled tick's input buffers, so
        :meth:`tick` passes nothing (the fastest path).

        Parameters
        ----------
        kind : ``"loads"`` (``q`` and the foot load), ``"tau_full"`` (``q`` and precomputed
            generalized forces, e.g. a floating-base inverse dynamics: ``sample.tau_full`` is
            the tick's buffer too) or ``"dynamic"`` (``q``, the foot load, ``v`` and ``a``:
            the full dynamic model, in the tick's buffers).

        Returns
        -------
        :class:`Sample` : the same object for every call of one kind; ``q`` (n,), zero foot
            load, ``time`` 0 until filled; ``v``/``a``/``tau_full`` set by ``kind``.

        Raises
        ------
        UnknownNameError : another ``kind``.
        """
        own = self._kinds.get(kind)
        if own is None:
            raise UnknownNameError("sample kind", kind, tuple(self._kinds))
        return own

    def tick(self, sample: Sample) -> SessionResult:
        """Run the chain for one sample: envelope, Hill forces, estimator, monitors, sinks.

        Parameters
        ----------
        sample : the tick's inputs (:class:`Sample`; without ``emg`` a Hill model's forces
            are NaN this tick and the solver gets no targets).

        Returns
        -------
        :class:`SessionResult` : :attr:`result` (views on the buffers, valid until the next
            tick).

        Raises
        ------
        InputError : wrong shapes (raised by :meth:`ForceEstimator.step`; bad values are
            flagged, never raised).
        OptionError : a sample's ``emg`` for a ``qiu2024`` EMG model (whole trials only).
        """
        t0 = _clock()
        r = self.result
        fl = -1  # the compiled tick's flags, when one compiled call did the whole tick
        # (a session without Hill model, envelope or EMG model ticks through the closure of
        # _quick_tick after its first compiled tick; this is its first tick, and every tick
        # of the others)
        slot = (-1 if sample is self._own else self._tf_slot if sample is self._tf_own
                else self._dyn_slot if sample is self._dyn_own else -2)
        if slot > -2 and self._plain:
            # the inputs are already in the tick's buffers: one compiled call
            if self._fast is not None:
                if self._tick_emg:
                    self._sc[self._emg_slot] = 1.0  # the own sample's emg is the buffer
                if slot >= 0:
                    sc = self._sc
                    sc[slot] = 1.0
                    f = self._tick(self._code, self._table)
                    sc[slot] = 0.0
                else:
                    f = self._tick(self._code, self._table)
                if not f & _SLOW:
                    fl = f
            if fl < 0 and slot < 0:
                self.estimator.step_inputs()
                return self._finish(r, sample, t0)
        if fl >= 0:
            if self._tick_emg:
                fl |= self._emg_rate(sample.time)
            st = r.step
            st.flags = fl
            if self.monitors or self.sinks:
                st.time_us = (_clock() - t0) * 1e6  # (the monitor's overrun check)
                return self._finish(r, sample, t0, False)
            r.alarms = 0
            r.time = sample.time
            st.time_us = r.time_us = (_clock() - t0) * 1e6
            return r
        return self._python_tick(r, sample, t0)

    def _python_tick(self, r: SessionResult, sample: Sample, t0: float) -> SessionResult:
        """The tick through :meth:`ForceEstimator.step` (a sample of the user's own, a Hill
        model or an envelope, or one the compiled tick could not finish)."""
        hill_forces = None
        env = self._no_emg
        if sample.emg is not None:
            if self.envelope is None and self.hill is None and self.emg_model is None:
                raise InputError("Sample.emg was given to a session without an EMG model, "
                                 "Hill model or envelope: it would change nothing; give the "
                                 "Session emg_model=limb.emgmodel.load_emg_model("
                                 "'emg_model.json') (or leave emg None)")
            env = self.envelope.process(sample.emg)[-1] if self.envelope is not None \
                else sample.emg
            if self.hill is not None:
                np.take(sample.q, self._hill_cols, out=self._q_hill)
                hf = self.hill.step(env, self._q_hill)
                r.hill_forces[:] = hf
                hill_forces = r.hill_forces
        elif self.hill is not None:
            r.hill_forces.fill(np.nan)
        r.envelope = env
        res = self.estimator.step(sample.q, sample.force, sample.point, sample.moment,
                                  sample.v, sample.a, tau_full=sample.tau_full,
                                  hill_forces=hill_forces,
                                  emg=sample.emg if self.emg_model is not None else None)
        if hill_forces is not None and self.hill is not None and self.hill.flags:
            res.flags |= FLAG_EMG
        return self._finish(r, sample, t0)

    def _finish(self, r: SessionResult, sample: Sample, t0: float,
                rate: bool = True) -> SessionResult:
        if rate and self._tick_emg:  # (the one-call path checked it already: rate False)
            r.step.flags |= self._emg_rate(sample.time)
        r.time = sample.time  # (the monitors' rates and hold times read it)
        alarms = 0
        for mon in self.monitors:
            alarms |= mon.check(r)
        r.alarms = alarms
        r.time_us = (time.perf_counter() - t0) * 1e6
        for sink in self.sinks:
            sink.write(r)
        return r

    def _emg_rate(self, t: float) -> int:
        """``FLAG_EMG`` when the samples' times have run at another rate than the EMG
        model's activation dynamics assume (``rate_hz``: its time constants are in samples,
        one a tick): for three ticks in a row an interval outside half to twice
        ``1 / rate_hz``; at once a gap of over :data:`EMG_GAP_SAMPLES` samples (the
        activations advance one sample however long the gap), a time that repeats or goes
        back, or a time that is not a finite number. A session whose samples carry no time
        (all 0) is not checked."""
        prev = self._emg_t
        self._emg_t = t
        if not math.isfinite(t):
            return FLAG_EMG
        if prev != prev:  # (NaN: the first tick)
            return 0
        dt = t - prev
        if dt <= 0.0:
            return FLAG_EMG if t != 0.0 or prev != 0.0 else 0
        x = dt * self._emg_hz
        if 0.5 <= x <= 2.0:
            self._emg_off = 0
            return 0
        self._emg_off += 1
        return FLAG_EMG if self._emg_off >= 3 or x > EMG_GAP_SAMPLES else 0

    def warmup(self, batch: bool = True) -> float:
        """:meth:`ForceEstimator.warmup` (every kernel path once, so the first real tick is as
        fast as the others), then one tick of the session's own sample.

        Parameters
        ----------
        batch : also the compiled trial batch.

        Returns
        -------
        The wall time it took [s].
        """
        t0 = time.perf_counter()
        self.estimator.warmup(batch)
        for kind in ("loads", "tau_full", "dynamic"):
            self.tick(self.sample(kind))
        for smp in self._kinds.values():
            smp.q.fill(0.0)
            smp.force.fill(0.0)
            smp.point.fill(0.0)
            smp.moment.fill(0.0)
        self.estimator.solver.reset()
        self._emg_t, self._emg_off = math.nan, 0
        if self._tick_emg:  # (the warm-up's envelopes were no one's: start afresh)
            self.estimator.emg_arrays.reset()
            self.estimator.emg_arrays.emg_in.fill(np.nan)
        return time.perf_counter() - t0

    def emg_targets(self, trial: PreparedTrial, emg: ArrayLike
                    ) -> tuple[FloatArray, NDArray[np.bool_], FloatArray | None]:
        """The EMG model's targets over a trial (what :meth:`run` passes the solver).

        ``thelen2003-rigid``: its activations (:meth:`limb.emgmodel.EmgModel.activations`).
        ``qiu2024``: its forces along the limb's own musculotendon lengths
        (:func:`online.geometry.trial_lengths`; rows without a geometry hold the last valid
        lengths for the fibre integration and get no target) turned into the activations the
        solver's muscle model needs for them (:func:`online.emg.force_activations`, with the
        muscles' speeds where the solve uses them: the trial's velocities with ``tau_full``
        or with accelerations, else 0).

        Parameters
        ----------
        trial : the prepared trial.
        emg : (N, channels) the envelopes on the trial's time base at ``rate_hz``.

        Returns
        -------
        (targets (N, k) [-], substituted rows (N,) (to flag ``FLAG_EMG``), forces (N, k) [N]
        of ``qiu2024``, else ``None``).

        Raises
        ------
        InputError : no EMG model; envelopes of the wrong shape.
        """
        model = self.emg_model
        if model is None:
            raise InputError("emg_targets needs an EMG model (Session(emg_model=...))")
        est = self.estimator
        rate = est.rate_hz
        if model.per_tick:
            TG, bad = model.flagged_activations(emg, rate)
            return TG, bad, None
        from limb.ankle.predictor import hold_last_valid
        from online.emg import force_activations
        from online.geometry import trial_lengths
        from online.objective import THELEN_ROWS

        E = np.asarray(emg, dtype=float)
        _, bad = model.sanitise(E)
        idx = [est.names.index(n) for n in model.muscles]
        use_v = trial.V is not None and (trial.tau_full is not None or trial.A is not None)
        L, S, _ = trial_lengths(est.paths, trial.Q, trial.V if use_v else None, idx)
        N, k = L.shape
        ok = np.all(np.isfinite(L), axis=1)
        F = np.full((N, k), np.nan)
        TG = np.full((N, k), np.nan)
        if ok.any():
            Lh = L.copy()
            hold_last_valid(Lh, L[int(np.argmax(ok))])
            F = model.forces(E, Lh, rate)
            F[~ok] = np.nan
            K = np.ascontiguousarray(est.objective_arrays.mp[THELEN_ROWS][:, idx].T)
            force_activations(F, L, S, K, TG)
        return TG, bad, F

    def run(self, trial: PreparedTrial, *, emg: ArrayLike | None = None,
            hill_forces: ArrayLike | None = None,
            targets: tuple[FloatArray, NDArray[np.bool_], FloatArray | None] | None = None
            ) -> BatchResult:
        """Every sample of a prepared trial (:func:`limb.trial.prepare_trial`).

        Parameters
        ----------
        trial : coordinates, loads or generalized forces, derivatives, on one time base.
        emg : (N, channels) normalised envelopes on the trial's time base (with a ``hill``
            model; its forces become the targets), or
        hill_forces : (N, k) precomputed Hill forces [N].
        targets : what :meth:`emg_targets` returned for this trial (an EMG model's targets
            computed once, by a caller that also reports them), in place of ``emg``.

        Returns
        -------
        :class:`~online.results.BatchResult`, one row per sample (monitors and sinks are
        per-tick parts: use :meth:`tick` for them).

        Raises
        ------
        InputError : ``emg`` without a Hill model; wrong shapes (:meth:`ForceEstimator.run`).
        """
        HF = None if hill_forces is None else np.asarray(hill_forces, dtype=float)
        TG = None
        emg_bad = None
        if targets is None and emg is not None and self.emg_model is not None:
            targets = self.emg_targets(trial, emg)
        if targets is not None:
            TG, emg_bad, _ = targets
            emg = None
        if emg is not None:
            if self.hill is None:
                raise InputError("run(emg=...) needs a Hill model (Session(hill=...)) or an "
                                 "EMG model (Session(emg_model=...))")
            HF = self.hill.predict(np.asarray(emg, dtype=float), trial.Q[:, self._hill_cols])
        est = self.estimator
        if trial.tau_full is not None:
            out = est.run(trial.Q, tau_full=trial.tau_full, hill_forces=HF, speeds=trial.V,
                          targets=TG)
        else:
            out = est.run(trial.Q, trial.force, trial.point, trial.moment, trial.V, trial.A,
                          hill_forces=HF, targets=TG)
        if emg_bad is not None and emg_bad.shape == out.flags.shape:
            out.flags[emg_bad] |= FLAG_EMG  # envelopes substituted (EmgModel.sanitise)
        if emg is not None and self.hill is not None:
            hf = np.asarray(self.hill.flags)
            if hf.shape == out.flags.shape:
                out.flags[hf != 0] |= FLAG_EMG
        if trial.flags is not None:
            # rows the preparation refused (their generalized forces are NaN): the reason is
            # the preparation's, not a non-finite input
            pre = trial.flags != 0
            out.flags[pre] = (out.flags[pre] & ~FLAG_NONFINITE) | trial.flags[pre]
        return out
