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

import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from limb.errors import InputError
from limb.model import LimbModel
from online.estimator import ForceEstimator
from online.results import BatchResult, StepResult

if TYPE_CHECKING:  # pragma: no cover
    from limb.ankle.predictor import AnklePredictor
    from limb.trial import PreparedTrial
    from online.monitor import MonitorState
    from online.table import CoefficientTable

__all__ = ["AnkleHill", "Envelope", "HillModel", "Monitor", "Sample", "Session",
           "SessionResult", "Sink"]

FloatArray = NDArray[np.float64]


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
    Q (N, len(coordinates))) -> (N, k)`` forces [N] over a record."""

    muscles: tuple[str, ...]
    coordinates: tuple[str, ...]

    def step(self, envelope: FloatArray, q: FloatArray) -> FloatArray:
        ...

    def predict(self, envelope: FloatArray, Q: FloatArray) -> FloatArray:
        ...


@runtime_checkable
class Monitor(Protocol):
    """Judges one result: returns a bit mask (0: nothing to report), never raises, bounded
    time."""

    def check(self, result: SessionResult) -> int:
        ...


@runtime_checkable
class Sink(Protocol):
    """Receives each result (copy what you keep: the arrays are views)."""

    def write(self, result: SessionResult) -> None:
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

    def step(self, envelope: FloatArray, q: FloatArray) -> FloatArray:
        """One sample's forces [N] (the predictor's view, overwritten next call)."""
        self.predictor.step(envelope, q)
        return self.predictor.forces

    def predict(self, envelope: FloatArray, Q: FloatArray) -> FloatArray:
        """Forces (N, 4) [N] over a record (the predictor's batch path)."""
        return self.predictor.predict(envelope, Q).force


@dataclass
class Sample:
    """One tick's inputs (fill the arrays in place and pass the same object every tick).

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
    """

    step: StepResult
    hill_forces: FloatArray
    envelope: FloatArray
    alarms: int = 0
    time: float = 0.0
    time_us: float = 0.0
    safety: MonitorState | None = None

    @property
    def flags(self) -> int:
        return self.step.flags

    @property
    def alarm_level(self) -> int:
        """The safety monitor's alarm level this tick (0 ok, 1 warning, 2 stop; 0 without
        one)."""
        return 0 if self.safety is None else self.safety.level


class Session:
    """The per-sample chain (see the module documentation).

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
    patella, foot_body, compiled, **solver_options : as :class:`ForceEstimator`.

    Raises
    ------
    InputError : a Hill model with a solver that cannot use it, unknown muscles or coordinates.
    """

    def __init__(self, model: LimbModel, table: CoefficientTable | None = None, *,
                 solver: str | None = None, envelope: Envelope | None = None,
                 hill: HillModel | None = None, emg_muscles: tuple[str, ...] = (),
                 fusion_weight: float = 1.0,
                 free_coordinates: tuple[str, ...] = (), monitors: Sequence[Monitor] = (),
                 sinks: Sequence[Sink] = (), monitor: Monitor | None = None,
                 patella: bool = True, foot_body: str = "calcn_r",
                 compiled: bool = True, **solver_options: float):
        kind = solver or ("fusion" if hill is not None else "closed-form")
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
        state = getattr(monitor, "state", None) if monitor is not None else None
        self.result = SessionResult(self.estimator.result, np.zeros(len(emg_muscles)),
                                    self._no_emg, safety=state)

    @property
    def names(self) -> tuple[str, ...]:
        """The muscle names (the order of every force vector)."""
        return self.estimator.names

    def sample(self) -> Sample:
        """A preallocated :class:`Sample` for this model (zeros), to fill in place."""
        return Sample(np.zeros(self.model.n))

    def tick(self, sample: Sample) -> SessionResult:
        """Run the chain for one sample; returns :attr:`result` (views on the buffers).

        Raises
        ------
        InputError : wrong shapes (bad values are flagged, never raised).
        """
        t0 = time.perf_counter()
        r = self.result
        hill_forces = None
        env = self._no_emg
        if sample.emg is not None:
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
        self.estimator.step(sample.q, sample.force, sample.point, sample.moment, sample.v,
                            sample.a, tau_full=sample.tau_full, hill_forces=hill_forces)
        r.time = sample.time
        alarms = 0
        for mon in self.monitors:
            alarms |= mon.check(r)
        r.alarms = alarms
        r.time_us = (time.perf_counter() - t0) * 1e6
        for sink in self.sinks:
            sink.write(r)
        return r

    def run(self, trial: PreparedTrial, *, emg: ArrayLike | None = None,
            hill_forces: ArrayLike | None = None) -> BatchResult:
        """Every sample of a prepared trial (:func:`limb.trial.prepare_trial`).

        Parameters
        ----------
        trial : coordinates, loads or generalized forces, derivatives, on one time base.
        emg : (N, channels) normalised envelopes on the trial's time base (with a ``hill``
            model; its forces become the targets), or
        hill_forces : (N, k) precomputed Hill forces [N].

        Returns
        -------
        :class:`~online.results.BatchResult`, one row per sample (monitors and sinks are
        per-tick parts: use :meth:`tick` for them).
        """
        HF = None if hill_forces is None else np.asarray(hill_forces, dtype=float)
        if emg is not None:
            if self.hill is None:
                raise InputError("run(emg=...) needs a Hill model (Session(hill=...))")
            HF = self.hill.predict(np.asarray(emg, dtype=float), trial.Q[:, self._hill_cols])
        est = self.estimator
        if trial.tau_full is not None:
            return est.run(trial.Q, tau_full=trial.tau_full, hill_forces=HF)
        return est.run(trial.Q, trial.force, trial.point, trial.moment, trial.V, trial.A,
                       hill_forces=HF)
