"""The typed outputs of the force estimation: one sample (:class:`StepResult`) and one trial
(:class:`BatchResult`).

Shapes: ``m`` muscles, ``n`` independent coordinates. Units: forces [N], activations ``F/F_max``
[-], generalized forces [N m per rad, or N for a translation], knee forces [N] in the order of
:data:`online.knee.KNEE_COLUMNS`; ``flags`` are the bits of :data:`limb.conventions.FLAGS`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from online.knee import KNEE_COLUMNS

__all__ = ["BatchResult", "StepResult"]

FloatArray = NDArray[np.float64]


@dataclass
class StepResult:
    """One sample's outputs: *views* on the estimator's buffers, valid until the next tick
    (:meth:`copy` to keep them).

    Attributes
    ----------
    forces : (m,) muscle forces [N].
    activations : (m,) ``F / F_max`` [-].
    tau : (n,) the generalized muscle forces required, ``tau_Mus`` [N m or N].
    residual : (n,) ``C F - tau_Mus`` [N m or N].
    knee : (4,) knee forces [N] (:data:`online.knee.KNEE_COLUMNS`).
    flags : bit mask (:data:`limb.conventions.FLAGS`); 0 is a plain result.
    time_us : the step's wall time [us].
    """

    forces: FloatArray
    activations: FloatArray
    tau: FloatArray
    residual: FloatArray
    knee: FloatArray
    flags: int
    time_us: float

    def copy(self) -> StepResult:
        """A copy that the next tick does not overwrite.

        Returns
        -------
        :class:`StepResult` : with its own arrays.
        """
        return StepResult(self.forces.copy(), self.activations.copy(), self.tau.copy(),
                          self.residual.copy(), self.knee.copy(), self.flags, self.time_us)


@dataclass
class BatchResult:
    """Outputs of a whole trial: one row per input sample (the fields of
    :class:`StepResult`, stacked).

    Attributes
    ----------
    names : (m,) the muscles, in the order of the force columns.
    forces : (N, m) muscle forces [N].
    activations : (N, m) ``F / F_max`` [-].
    tau : (N, n) the generalized muscle forces required, ``tau_Mus`` [N m or N].
    residual : (N, n) ``C F - tau_Mus`` [N m or N].
    knee : (N, 4) knee forces [N] (:data:`online.knee.KNEE_COLUMNS`).
    flags : (N,) int64 bit masks (:data:`limb.conventions.FLAGS`); 0 is a plain result.
    time_us : (N,) each step's wall time [us] (the compiled batch: the mean per sample).
    """

    names: tuple[str, ...]
    forces: FloatArray
    activations: FloatArray
    tau: FloatArray
    residual: FloatArray
    knee: FloatArray
    flags: NDArray[np.int64]
    time_us: FloatArray

    @classmethod
    def empty(cls, N: int, m: int, n: int, names: tuple[str, ...], *, nan: bool = True
              ) -> BatchResult:
        """Outputs for ``N`` samples: NaN (``nan=False``: uninitialised, for a writer that
        fills every row; flags are always zero).

        Parameters
        ----------
        N : number of samples.
        m : number of muscles.
        n : number of coordinates.
        names : (m,) the muscle names.
        nan : fill the float arrays with NaN (else leave them uninitialised).

        Returns
        -------
        :class:`BatchResult` : zero flags and wall times.
        """
        new = (lambda shape: np.full(shape, np.nan)) if nan else np.empty  # noqa: E731
        return cls(names, new((N, m)), new((N, m)), new((N, n)), new((N, n)), new((N, 4)),
                   np.zeros(N, dtype=np.int64), np.zeros(N))

    def store(self, i: int, r: StepResult) -> None:
        """Copy one step's result into row ``i``.

        Parameters
        ----------
        i : the row.
        r : the step's result (copied, so a view of the estimator's buffers will do).
        """
        self.forces[i] = r.forces
        self.activations[i] = r.activations
        self.tau[i] = r.tau
        self.residual[i] = r.residual
        self.knee[i] = r.knee
        self.flags[i] = r.flags
        self.time_us[i] = r.time_us

    def columns(self) -> tuple[list[str], FloatArray]:
        """Labels and data for a results file: forces, knee forces, residuals, flags.

        Returns
        -------
        (labels, data) : ``<muscle>_force_N`` (m), the knee columns (4),
            ``residual_<i>_Nm`` (n), ``flags``; data (N, m + 4 + n + 1) [N, N m or N, -].
        """
        labels = [f"{n}_force_N" for n in self.names] + list(KNEE_COLUMNS)
        labels += [f"residual_{i}_Nm" for i in range(self.residual.shape[1])]
        labels += ["flags"]
        data = np.hstack([self.forces, self.knee, self.residual,
                          self.flags[:, None].astype(float)])
        return labels, data
