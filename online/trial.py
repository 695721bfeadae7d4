"""A whole trial through the estimator: kinematics table + foot loads -> one output row per
kinematics sample (what ``limb estimate`` runs).

Modes
    - Fixed base (the kinematics have no ``ground_pelvis`` columns: a robot or a seated patient;
      the pelvis frame is the world, gravity along its -y): ``tau_Mus = -(tau_G + tau_Ext)``,
      or with ``dynamic=True`` ``-(tau_I + tau_G + tau_Ext)`` with velocities and accelerations
      from :func:`limb.trial.smooth_derivatives`.
    - Floating base (the kinematics have the six pelvis columns, e.g. OpenSim gait IK; loads in
      the ground frame): the leg's generalized forces by
      :func:`limb.trial.floating_inverse_dynamics` on ``LimbModel(floating_base=True)``
      (quasi-static: zero velocities and accelerations, the pelvis orientation still turns
      gravity; ``dynamic=True``: full RNEA), passed to the
      estimator as ``tau_full``; the pelvis rows (the rest of the body's load on the pelvis) are
      reported.

Loads are resampled onto the kinematics times by linear interpolation (NaN, hence flagged rows,
outside the loads' span). With ``dynamic=True`` the estimator runs on the filtered coordinates.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from limb.conventions import (
    EMG_MIN_PEAK,
    FLAG_EMG,
    FLAGS,
    FLAGS_INFORMATIONAL,
    FLAGS_SKIPPED,
    IN_VIVO_KNEE_PEAK_BW,
    MASS_RATIO_MAX,
    PUSHING_FORCE_N,
    check_body_mass,
    flag_legend,
)
from limb.io.coordinates import check_angle_units
from limb.io.loads import FootLoads
from limb.io.storage import Storage
from limb.model import FLOATING_COORDINATES, LimbModel
from limb.trial import (
    floating_inverse_dynamics,
    has_pelvis,
    ik_model_note,
    ik_notes,
    prepare_trial,
    resample_loads,
    smooth_derivatives,
    trial_coordinates,
)
from online.dynamics import FloatingDynamicsKernel
from online.estimator import ForceEstimator
from online.geometry import trial_lengths
from online.knee import (
    KNEE_COLUMNS,
    KNEE_LOAD_COLUMNS,
    ContactBreakdown,
    KneeLoads,
    contact_breakdown,
    femur_rotations,
    knee_loads,
)
from online.objective import Objective
from online.results import BatchResult
from online.session import Session

if TYPE_CHECKING:  # pragma: no cover
    from limb.emgmodel import EmgModel
    from online.table import CoefficientTable

FloatArray = NDArray[np.float64]

__all__ = ["TrialResult", "emg_solver", "estimate_trial", "fdm_vs_sgm",
           "emg_follow_note", "flag_counts", "model_mass_note", "output_notes",
           "summarise_flags"]


def emg_solver(solver: str) -> str:
    """The solver an EMG-informed trial runs (``limb estimate --emg-model``, the cohort's
    ``emg_model.json`` rows): the default closed form becomes ``dual`` (the EMG modes need a
    bounded solver); any other name as given (an unbounded one is refused by the estimator).

    Parameters
    ----------
    solver : the solver name asked for.

    Returns
    -------
    The solver name to run.
    """
    return "dual" if solver == "closed-form" else solver


def flag_counts(flags: NDArray[np.int64]) -> dict[str, int]:
    """How many rows carry each flag.

    Parameters
    ----------
    flags : (N,) bit masks (:data:`limb.conventions.FLAGS`).

    Returns
    -------
    dict : ``{"ok": rows without flags other than the informational ``bounds`` and
        ``out_of_band`` (:data:`~limb.conventions.FLAGS_INFORMATIONAL`), <flag name>: rows
        with that bit}``,
        every name of :data:`~limb.conventions.FLAGS` present (0 when no row has it). So
        ``bounds``, which every closed-form row of a loaded trial may carry, hides no other
        flag: ``ok`` drops only for rows that carry one.
    """
    out = {"ok": int(np.count_nonzero((flags & ~FLAGS_INFORMATIONAL) == 0))}
    for name, bit in FLAGS.items():
        out[name] = int(np.count_nonzero(flags & bit))
    return out


def summarise_flags(flags: NDArray[np.int64]) -> str:
    """One line of :func:`flag_counts`: ``"ok 990 of 1001, implausible 11, bounds 1001
    (informational: ...)"`` (names with a zero count left out).

    Parameters
    ----------
    flags : (N,) bit masks.

    Returns
    -------
    str : the summary (the ``flags:`` line of ``limb estimate``, the ``flag counts:`` line of
        its results file).
    """
    counts = flag_counts(flags)
    parts = [f"ok {counts.pop('ok')} of {flags.shape[0]}"]
    parts += [f"{k} {v}" for k, v in counts.items() if v and k not in ("bounds", "out_of_band")]
    if counts["out_of_band"]:
        parts.append(f"out_of_band {counts['out_of_band']} (informational: computed from the "
                     "exact geometry, off the table's band)")
    if counts["bounds"]:
        parts.append(f"bounds {counts['bounds']} (informational: the closed form's unbounded "
                     "forces leave [0, F_max]; a bounded solver, e.g. --solver dual, keeps "
                     "them inside)")
    return ", ".join(parts)


@dataclass(frozen=True, eq=False)
class TrialResult:
    """Outputs of :func:`estimate_trial`.

    Attributes
    ----------
    time : (N,) [s].
    batch : the estimator's :class:`~online.results.BatchResult` (one row per sample).
    coordinates : the names of the generalized-force columns (``batch.tau`` [N m]).
    pelvis_load : (N, 6) [N m, N] (floating base only, else ``None``).
    notes : what was done (mode, filter, loads, ignored inputs).
    mode : e.g. ``"quasi-static, fixed base"``.
    solver, model, table : what ran (for the file header).
    patella : whether the quadriceps acted through their patellar links.
    source : the kinematics file.
    startup_s : wall time of the first sample [s] (loading or compiling the kernels).
    run_s : wall time of the whole trial after it [s].
    objective : the objective's description (:meth:`online.objective.Objective.describe`).
    loads : the implant-comparison loads (:class:`online.knee.KneeLoads`: body weights, the
        resultant's angle), when a mass is known.
    breakdown : the contact force's contributions (:class:`online.knee.ContactBreakdown`),
        when asked for.
    ligaments : the knee split's ligament mode (:data:`online.kernel.LIGAMENTS`).
    tibial_slope : the plateau's posterior slope [rad] of the knee split.
    emg_muscles, emg_activations : the EMG model's driven muscles and their target
        activations (N, k) [-] (EMG-informed modes; ``<muscle>_emg_activation`` columns),
        else empty.
    emg_note : what the EMG-informed mode did (a header line).
    emg_forces : (N, k) the EMG model's own Hill forces [N] when they are not the solver's
        (a ``qiu2024`` model: ``<muscle>_emg_force_N`` columns), else ``None``.
    emg_mode : the EMG-informed mode that ran (``hybrid``, ``assisted``), ``""`` without.
    output_notes : what the outputs say of themselves (:func:`output_notes`: pushing muscles,
        a knee contact above the in vivo peaks), after :attr:`notes` in the header.
    """

    time: FloatArray
    batch: BatchResult
    coordinates: tuple[str, ...]
    pelvis_load: FloatArray | None
    notes: tuple[str, ...] = field(default=())
    mode: str = "quasi-static"
    solver: str = "closed-form"
    model: str = "default limb"
    table: str = "none (coefficients computed directly)"
    patella: bool = True
    source: str = ""
    startup_s: float = 0.0
    run_s: float = 0.0
    objective: str = "objective sum (F/A)^2 (stress)"
    loads: KneeLoads | None = None
    breakdown: ContactBreakdown | None = None
    ligaments: str = "cruciates"
    emg_muscles: tuple[str, ...] = ()
    emg_activations: FloatArray | None = None
    emg_note: str = ""
    tibial_slope: float = 0.0
    emg_forces: FloatArray | None = None
    emg_mode: str = ""
    output_notes: tuple[str, ...] = ()

    def columns(self) -> tuple[list[str], FloatArray]:
        """Labels and data of the results file.

        Returns
        -------
        (labels, data) : ``<muscle>_force_N``, the knee columns (with :attr:`loads`
            ``knee_contact_normal_BW``, ``knee_resultant_angle_deg``; with :attr:`breakdown`
            ``knee_contact_<muscle>_N`` and the gravity, external, inertial and ligament
            terms; EMG-informed: ``<muscle>_emg_activation``, for ``qiu2024`` also
            ``<muscle>_emg_force_N``), ``tau_<coordinate>_Nm``,
            ``residual_<coordinate>_Nm``, the pelvis loads ``pelvis_<...>_load_Nm`` /
            ``_load_N`` (floating base), ``flags``; data (N, len(labels)) [N, N m or N, -].
        """
        b = self.batch
        labels = [f"{n}_force_N" for n in b.names] + list(KNEE_COLUMNS)
        parts = [b.forces, b.knee]
        if self.loads is not None:
            labels += list(KNEE_LOAD_COLUMNS)
            parts.append(np.column_stack([self.loads.normal_bw,
                                          self.loads.resultant_angle_deg]))
        if self.breakdown is not None:
            bl, bd = self.breakdown.columns()
            labels += bl
            parts.append(bd)
        if self.emg_activations is not None:
            labels += [f"{n}_emg_activation" for n in self.emg_muscles]
            parts.append(self.emg_activations)
        if self.emg_forces is not None:
            labels += [f"{n}_emg_force_N" for n in self.emg_muscles]
            parts.append(self.emg_forces)
        labels += [f"tau_{c}_Nm" for c in self.coordinates]
        labels += [f"residual_{c}_Nm" for c in self.coordinates]
        parts += [b.tau, b.residual]
        if self.pelvis_load is not None:
            labels += [f"{c}_load_{'N' if c.endswith(('tx', 'ty', 'tz')) else 'Nm'}"
                       for c in FLOATING_COORDINATES]
            parts.append(self.pelvis_load)
        labels.append("flags")
        parts.append(b.flags[:, None].astype(float))
        return labels, np.hstack(parts)

    def header(self, program: str = "limb estimate", extra: tuple[str, ...] = ()
               ) -> list[str]:
        """The results file's comment lines: units, signs, the flag legend, what ran, the
        notes (the same for ``limb estimate`` and a Python user of :func:`estimate_trial`).

        Parameters
        ----------
        program : the name the first line starts with.
        extra : more lines, after the notes.

        Returns
        -------
        list of str : one comment line each (for :func:`limb.io.storage.write_table`).
        """
        lines = [
            f"{program}: muscle forces <muscle>_force_N [N]; knee forces [N]; generalized "
            "muscle forces tau_<coordinate>_Nm = -(tau_I + tau_G + tau_Ext) [N m or N]; "
            "residual_<coordinate>_Nm = C F - tau [N m or N]; time [s]",
            "Knee forces are the force the tibia receives from the femur, in the tibial-plateau "
            "(tibia body) frame: knee_contact_normal_N > 0 compression of the plateau, "
            "knee_contact_tangential_N > 0 pushes the tibia anteriorly, acl_force_N and "
            "pcl_force_N > 0 tension in the cruciate link; the quadriceps "
            + ("pull the tibia along their patellar links (online.patella)" if self.patella
               else "act on the tibia through their last path segments (--no-patella)")
            + ("; no cruciates (--knee-ligaments none): the insert carries the shear, "
               "knee_contact_normal_N is the reaction's axial component"
               if self.ligaments == "none" else
               "; the PCL alone (--knee-ligaments pcl, a cruciate-retaining replacement): "
               "it takes posterior tibial shear in tension, the insert the anterior shear "
               "(then knee_contact_normal_N is the reaction's axial component)"
               if self.ligaments == "pcl" else
               "; knee_contact_tangential_N is the reaction's shear, which the cruciate "
               "carries (the plateau is frictionless: it takes the normal force only)")
            + ("" if self.tibial_slope == 0.0 else
               f"; the plateau slopes posteriorly by {math.degrees(self.tibial_slope):g} deg "
               "(--tibial-slope): normal and tangential are the sloped plateau's"),
            "A contact cannot pull: rows whose knee_contact_normal_N < 0 (the solution pulls "
            "femur and tibia apart, e.g. the closed form's pushing antagonists) carry flag "
            "1024 tension; their contact columns are not a contact force",
            "flags bit mask: " + flag_legend(),
            f"mode: {self.mode}; solver: {self.solver}; model: {self.model}; "
            f"table: {self.table}",
            "flag counts: " + summarise_flags(self.batch.flags),
            self.objective,
        ]
        if self.source:
            lines.append(f"kinematics: {self.source}")
        lines += [*self.notes, *extra, *self.output_notes]
        if self.pelvis_load is not None:
            lines.append("pelvis_<coordinate>_load: generalized force the rest of the body "
                         "(absent from the limb) applies on the pelvis [N m or N]")
        if self.loads is not None:
            lines.append(f"knee_contact_normal_BW = knee_contact_normal_N / (m g), m = "
                         f"{self.loads.mass:g} kg; knee_resultant_angle_deg: angle between "
                         "the resultant the tibia receives (contact + ligaments) and the plateau "
                         "normal (0: along it, compressive)")
        if self.emg_note:
            lines.append(self.emg_note)
        if self.breakdown is not None:
            lines.append("knee_contact_<muscle>_N + knee_contact_gravity_N (shank and foot "
                         "weight) + knee_contact_external_N (foot load) + "
                         "knee_contact_inertial_N = knee_contact_normal_N (each source's share "
                         "of the contact normal force, for the cruciate that carries the shear; "
                         "the inertial share is the remainder: the inertial forces with the full "
                         "dynamic model, else the coefficients' rounding, e.g. 0.03 N with a "
                         "table); "
                         "knee_contact_ligament_axial_N: that cruciate's pull along the plateau "
                         "normal, already inside the shares")
        return lines


def model_mass_note(mass: float | None, model_mass: float | None) -> str | None:
    """What a subject's ``mass`` [kg] means on a model of ``model_mass`` [kg]: the model's
    segments give the gravity and inertial terms of the forces, the mass only the ``_BW``
    columns' body weight. A warning beyond
    :data:`~limb.conventions.MASS_RATIO_MAX` (ux16 1: a squat's 60 kg
    given as 132.3, its pounds, put the knee peak at 2.54 instead of 5.61 body weights, in the
    in vivo band, and nothing said so), a note beyond 10 %; ``None`` otherwise or without
    either mass."""
    if mass is None or not model_mass:
        return None
    r = mass / model_mass
    if r > MASS_RATIO_MAX or r < 1.0 / MASS_RATIO_MAX:
        return (f"warning: the subject's mass {mass:.4g} kg is {r:.2f} times the model's body "
                f"mass ({model_mass:.4g} kg): a mass in lb ({mass:.4g} lb = "
                f"{mass * 0.45359237:.4g} kg)? The model's segments give the forces' gravity "
                "and inertial terms, the subject's mass only the _BW columns; give the mass "
                "in kg, or a model of this subject (limb scale ... --mass KG, then --model)")
    if abs(r - 1.0) > 0.1:
        return (f"the model's segments ({model_mass:.4g} kg body mass) give the forces' "
                f"gravity and inertial terms; the subject's {mass:.4g} kg scales the _BW "
                "columns only (limb scale makes a model of the subject)")
    return None


def output_notes(time: FloatArray, batch: BatchResult, loads: KneeLoads | None,
                 mass_given: bool) -> list[str]:
    """What a trial's outputs say of themselves, for the header and the console (ux16 3, 4):

    - pushing muscles (a force below ``-PUSHING_FORCE_N``, the unbounded closed form's):
      the rows counted, the most negative force named; these rows are ``ok`` (``bounds`` is
      informational) but their knee contact balances forces no muscle can make;
    - a knee contact peak above :data:`~limb.conventions.IN_VIVO_KNEE_PEAK_BW`, the highest
      average peak instrumented knees measure (Kutzner 2010), in body weights of ``loads.mass``
      (the subject's with ``mass_given``, else the model's).

    Rows the estimator skipped (non-finite or implausible inputs) are left out.

    Parameters
    ----------
    time : (N,) [s].
    batch : the trial's outputs.
    loads : the body-weight loads (:func:`online.knee.knee_loads`), or ``None`` (no mass).
    mass_given : the mass is the subject's (``--mass``), not the model's.

    Returns
    -------
    list of str : ``warning: ...`` lines (empty when neither holds).
    """
    out: list[str] = []
    done = (batch.flags & FLAGS_SKIPPED) == 0
    F = np.where(done[:, None], batch.forces, np.nan)
    with np.errstate(invalid="ignore"):
        pushing = np.flatnonzero((F < -PUSHING_FORCE_N).any(axis=1))
    if pushing.size:
        i, k = np.unravel_index(int(np.nanargmin(F[pushing])), (pushing.size, F.shape[1]))
        row = int(pushing[i])
        out.append(
            f"warning: muscles push in {pushing.size} of {time.shape[0]} rows (a force below "
            f"-{PUSHING_FORCE_N:g} N; the most negative {F[row, k]:.1f} N, {batch.names[k]} at "
            f"t = {time[row]:.6g} s): the unbounded closed form allows it, a muscle cannot; "
            "those rows count as ok (flag 32 bounds is informational) but their knee contact "
            "balances forces no muscle makes; --solver dual bounds the forces to [0, F_max]")
    if loads is not None:
        bw = np.where(done, loads.normal_bw, np.nan)
        if np.isfinite(bw).any():
            j = int(np.nanargmax(bw))
            if bw[j] > IN_VIVO_KNEE_PEAK_BW:
                whose = ("the subject's" if mass_given else
                         "the model's; give the subject's with --mass")
                out.append(
                    f"warning: the knee contact peaks at {bw[j]:.2f} BW (t = {time[j]:.6g} s; "
                    f"body weights of {loads.mass:.4g} kg, {whose}), above the highest "
                    f"average peak instrumented knees measure ({IN_VIVO_KNEE_PEAK_BW:g} BW, "
                    "stair descent; knee bending 2.53, walking 2.61: Kutzner 2010, J Biomech "
                    "43:2164): the model's knee and muscle sharing, not the body, may set it "
                    "(README, 'Knee loads against in vivo measurements'; python "
                    "examples/knee_load_plausibility.py compares solvers, --knee-ligaments "
                    "and --tibial-slope)")
    return out


def emg_follow_note(batch: BatchResult, muscles: tuple[str, ...], targets: FloatArray,
                    mode: str, weight: float) -> str | None:
    """How closely an EMG-informed trial's solution follows its EMG targets (ux18 12: at the
    default weight hybrid moved the forces by under 7 % whatever the EMG, and nothing said
    so): the RMS of ``activation - target`` and their correlation per driven muscle line,
    over the rows both are finite and computed, the medians over the lines, beside the
    targets' mean. ``None`` without such rows."""
    idx = [batch.names.index(m) for m in muscles]
    A = batch.activations[:, idx]
    T = np.asarray(targets, dtype=float)
    ok = (np.isfinite(A).all(axis=1) & np.isfinite(T).all(axis=1)
          & ((batch.flags & FLAGS_SKIPPED) == 0))
    if ok.sum() < 3 or not idx:
        return None
    A, T = A[ok], T[ok]
    rms = np.sqrt(np.mean((A - T) ** 2, axis=0))
    with np.errstate(invalid="ignore", divide="ignore"):
        r = [float(np.corrcoef(A[:, j], T[:, j])[0, 1]) if np.ptp(A[:, j]) > 0
             and np.ptp(T[:, j]) > 0 else math.nan for j in range(len(idx))]
    med_r = float(np.nanmedian(r)) if np.isfinite(r).any() else math.nan
    gap, mean_t = float(np.median(rms)), float(np.mean(T))
    text = (f"the EMG-driven muscles' activations follow their targets within RMS {gap:.3f} "
            f"(median of {len(idx)} muscle lines over {int(ok.sum())} rows; the targets' "
            f"mean {mean_t:.3f}; correlation {med_r:.2f})")
    if mode == "hybrid" and gap > 0.5 * mean_t:
        text += (f": at --emg-weight {weight:g} the solution follows the EMG loosely; a "
                 "larger weight follows it more closely (or --mode assisted)")
    return text


def estimate_trial(kinematics: Storage, loads: FootLoads | None, *,
                   model_dir: str | Path | None = None, lock: Mapping[str, float] | None = None,
                   table: CoefficientTable | None = None, solver: str = "closed-form",
                   dynamic: bool = False, cutoff_hz: float | None = 6.0,
                   body: str = "calcn_r", patella: bool = True, table_text: str | None = None,
                   source: str = "", unit_check: bool = True,
                   objective: Objective | None = None,
                   mass: float | None = None, contributions: bool = False,
                   ligaments: str = "cruciates", emg: Storage | None = None,
                   emg_model: EmgModel | None = None, emg_mode: str = "hybrid",
                   emg_weight: float = 1.0, emg_band: float = 0.25,
                   tibial_slope: float = 0.0) -> TrialResult:
    """Estimate muscle and knee forces for every row of ``kinematics`` (see the module
    documentation): :func:`limb.trial.prepare_trial`, then a :class:`online.session.Session`.

    Parameters
    ----------
    kinematics : the coordinates (fixed or floating base).
    loads : the foot load in the world frame (ground for a floating-base trial, the pelvis
        frame for a fixed one), ``None`` for no external load.
    model_dir, lock : the model folder (default: the shipped limb) and locked coordinates
        [rad].
    table : an :class:`online.table.CoefficientTable` or ``None`` (direct computation).
    solver : a solver name (:func:`online.solvers.make_solver`).
    dynamic, cutoff_hz : the full dynamic model and its low-pass cutoff [Hz].
    body : the body the load acts on.
    patella : the quadriceps pull the tibia through their patellar links
        (:mod:`online.patella`).
    table_text, source : how to name the table and the kinematics in :meth:`TrialResult.header`.
    unit_check : refuse kinematics whose angles look like the other unit than their header
        says (:func:`limb.io.coordinates.check_angle_units`).
    objective : the objective and OpenSim's options (:class:`online.objective.Objective`);
        with ``physiology`` the muscles' speeds come from the trial's velocities
        (``dynamic``), else the force-length limit alone.
    mass : the subject's mass [kg] for the loads in body weights and the loads' scale check
        (:func:`limb.trial.check_load_scale`; default: the model's ``body_mass``; ``None``
        there too: no body-weight columns, no check).
    contributions : split the contact force into its sources
        (:func:`online.knee.contact_breakdown`; Python, ~0.1 ms per sample).
    ligaments : the knee split's ligament mode (:data:`online.kernel.LIGAMENTS`).
    tibial_slope : the plateau's posterior slope [rad] (:class:`online.estimator.
        ForceEstimator`); the loads and the breakdown are the sloped plateau's.
    emg, emg_model, emg_mode, emg_weight, emg_band : the EMG-informed modes
        (:mod:`online.emg`): the envelopes (a storage with the model's channels, linearly
        interpolated onto the kinematics' times) through the model's activation dynamics at
        the kinematics' rate become the driven muscles' targets (``hybrid``, ``emg_weight``)
        or bounds (``assisted``, within ``emg_band`` of them); the solver must be bounded.

    Returns
    -------
    :class:`TrialResult`.

    Raises
    ------
    InputError : an EMG model without the trial's EMG; a ``mass`` outside
        :data:`limb.conventions.BODY_MASS_RANGE`; bad shapes or options (from
        :func:`limb.trial.prepare_trial` and the session).
    UnknownNameError : an EMG channel the EMG file lacks.
    OptionError : an unknown mode or ligament option, an EMG mode with the closed form.
    """
    if mass is not None:
        check_body_mass(mass, "mass")
    unit_note = check_angle_units(kinematics) if unit_check else None
    leg = LimbModel(model_dir, lock=lock)
    floating = idyn = None
    if has_pelvis(kinematics):
        floating = LimbModel(model_dir, lock=lock, floating_base=True)
        idyn = FloatingDynamicsKernel(floating, leg, body)  # compiled, parallel
    prep = prepare_trial(kinematics, loads, leg, dynamic=dynamic, cutoff_hz=cutoff_hz,
                         body=body, floating=floating, inverse_dynamics=idyn, mass=mass)
    E = None
    rate = 100.0
    emg_notes: list[str] = [unit_note] if unit_note else []
    mass_note = model_mass_note(mass, leg.body_mass)
    if mass_note:
        emg_notes.append(mass_note)
    ik_note = ik_model_note(kinematics, leg, str(model_dir) if model_dir else "")
    if ik_note:
        emg_notes.append(ik_note)
    emg_notes += ik_notes(kinematics)
    emg_silent = False
    if emg_model is not None:
        if emg is None:
            from limb.errors import InputError

            raise InputError("an EMG model needs the trial's EMG (--emg emg.sto)")
        from limb.emgmodel import calibration_notes, envelopes_on, limb_identity, silent_channels

        cols = emg_model.channel_columns(emg.labels)
        E, env_notes, raw = envelopes_on(emg.time, emg.data[:, cols], emg_model.channels,
                                         prep.time, emg.source or "the EMG")
        emg_notes += env_notes
        emg_silent = bool(raw)  # (raw EMG: every target is noise, every sample flagged)
        emg_notes += calibration_notes(emg_model, limb_identity(leg), E)

        silent, top = silent_channels(E, emg_model.channels)
        if silent and len(silent) == len(emg_model.channels):
            emg_notes.append(f"warning: the EMG envelopes peak at {top:.3g} (every channel "
                             f"below {EMG_MIN_PEAK:g} of its maximum): no signal, or not "
                             "normalised (volts?); every sample flagged emg; normalise each "
                             "channel by its maximum (e.g. an MVC)")
            emg_silent = True
        elif silent:
            emg_notes.append(f"warning: EMG channel{'s' if len(silent) > 1 else ''} "
                             f"{', '.join(silent)} peak{'' if len(silent) > 1 else 's'} below "
                             f"{EMG_MIN_PEAK:g} of the maximum over the trial (a detached "
                             f"electrode?): {'their' if len(silent) > 1 else 'its'} "
                             "muscles' targets are near zero")
        dt = np.diff(prep.time)
        rate = 1.0 / float(np.median(dt)) if dt.size else 100.0
    session = Session(leg, table, solver=solver, foot_body=body, patella=patella,
                      objective=objective, ligaments=ligaments, emg_model=emg_model,
                      emg_mode=emg_mode, emg_weight=emg_weight, emg_band=emg_band,
                      rate_hz=rate, tibial_slope=tibial_slope)
    t0 = time.perf_counter()
    first = np.arange(min(1, prep.time.size))
    session.run(prep.rows(first), emg=None if E is None else E[first])  # load the kernels
    t1 = time.perf_counter()
    # the EMG model's targets once: the solve's and the report's
    tg = session.emg_targets(prep, E) if emg_model is not None and E is not None else None
    out = session.run(prep, targets=tg)
    if emg_silent:
        out.flags |= FLAG_EMG
    if emg_model is not None and E is not None and not emg_silent:
        sync = _emg_sync_note(session.estimator, emg_model, prep.Q, E, out.tau, rate,
                              emg.source or "the EMG")  # type: ignore[union-attr]
        if sync:
            emg_notes.append(sync)
    t2 = time.perf_counter()
    if table_text is None:
        table_text = ("none (coefficients computed directly)" if table is None
                      else "given (CoefficientTable)")
    given_mass = mass is not None
    mass = mass if mass is not None else leg.body_mass
    kl = (knee_loads(leg.fourbar, prep.Q[:, leg.knee_index], out.knee, mass, tibial_slope)
          if mass is not None else None)
    out_notes = output_notes(prep.time, out, kl, given_mass)
    bd = None
    if contributions:
        if floating is not None and prep.floating_Q is not None:
            Rf = femur_rotations(floating, prep.floating_Q)
        else:
            Rf = femur_rotations(leg, prep.Q)
        bd = contact_breakdown(leg, session.estimator.patella, prep.Q, out.forces, out.knee,
                               Rf, prep.force, tibial_slope)
    acts = emg_forces = None
    note = ""
    if emg_model is not None and tg is not None:
        # the targets the session used (NaN envelopes held, flagged emg: EmgModel.sanitise)
        acts, _, emg_forces = tg
        if emg_forces is None:  # (qiu2024's forces are its own, not the solver's targets)
            follow = emg_follow_note(out, tuple(emg_model.muscles), acts, emg_mode, emg_weight)
            if follow:
                emg_notes.append(follow)
        what = (f"soft targets, weight {emg_weight:g}" if emg_mode == "hybrid"
                else f"bounds within {emg_band:g} of the EMG's")
        how = ("" if emg_forces is None else
               "; musculotendon model qiu2024 (the 2024 paper's, along the limb's own "
               "lengths): its forces <muscle>_emg_force_N as the activations of the limb's "
               "muscle model that give them, <muscle>_emg_activation")
        note = (f"EMG-informed ({emg_mode}): the activations of {', '.join(emg_model.muscles)} "
                f"from channels {', '.join(emg_model.channels)} ({what}){how}; the others "
                "solved for; physiology on (the Hill model of every muscle); joint torques "
                "met, or the least residual (flag 8, residual_<coordinate>_Nm)")
    return TrialResult(prep.time, out, leg.coordinates, prep.pelvis_load,
                       (*prep.notes, *emg_notes),
                       prep.mode, solver, str(model_dir) if model_dir else "default limb",
                       table_text, patella, source, t1 - t0, t2 - t1,
                       session.estimator.objective.describe(velocities=prep.V is not None),
                       kl, bd, ligaments,
                       tuple(emg_model.muscles) if emg_model is not None else (), acts, note,
                       tibial_slope, emg_forces, emg_mode if emg_model is not None else "",
                       tuple(out_notes))


def _emg_sync_note(est: ForceEstimator, emg_model: EmgModel, Q: FloatArray, E: FloatArray,
                   tau: FloatArray, rate: float, source: str, max_rows: int = 600
                   ) -> str | None:
    """:func:`limb.emgmodel.emg_timing_note` of a trial at coordinates ``Q`` (N, n): the
    envelopes ``E`` (N, channels)
    against the solved generalized muscle forces ``tau`` (N, n) of hip flexion, knee flexion
    and ankle dorsiflexion, the driven muscles' moment arms computed at most ``max_rows``
    evenly spread finite samples (:func:`online.geometry.trial_lengths`)."""
    from limb.emgmodel import emg_timing, emg_timing_note

    names = est.names
    model = est.model
    cols = [model.coordinates.index(c) for c in
            ("hip_flexion", "knee_flexion", "ankle_dorsiflexion") if c in model.coordinates]
    if not cols or any(m not in names for m in emg_model.muscles):
        return None
    mus = [names.index(m) for m in emg_model.muscles]
    ok = np.flatnonzero(np.isfinite(tau[:, cols]).all(axis=1) & np.isfinite(Q).all(axis=1))
    if ok.size < 50:
        return None
    rows = ok[np.unique(np.linspace(0, ok.size - 1, min(max_rows, ok.size)).astype(int))]
    _, _, arms = trial_lengths(est.paths, np.ascontiguousarray(Q[rows]), muscles=mus,
                               rows=cols)
    if arms is None:  # pragma: no cover - rows given: always returned
        return None
    return emg_timing_note(emg_timing(rate, E, rows, arms, tau[rows][:, cols],
                                      emg_model.channel_of), source)


@dataclass(frozen=True, eq=False)
class ModelAgreement:
    """Table 3 of the 2022 paper for one trial: the knee's generalized muscle force by the full
    dynamic model ``fdm``, the static geometric model ``sgm`` (gravity, no inertia) and the
    purely geometric model ``pgm`` (external load only) [N m], on the same filtered coordinates,
    and their agreements with the FDM (:func:`limb.stats.agreement`, ICC(A,1), SEM % of the
    pooled range)."""

    time: FloatArray
    fdm: FloatArray
    sgm: FloatArray
    pgm: FloatArray
    sgm_agreement: Any
    pgm_agreement: Any
    description: str


def fdm_vs_sgm(kinematics: Storage, loads: FootLoads | None, *,
               model_dir: str | Path | None = None, cutoff_hz: float | None = 6.0,
               coordinate: str = "knee_flexion", body: str = "calcn_r") -> ModelAgreement:
    """FDM vs SGM (and the purely geometric model): ``tau_Mus`` of ``coordinate`` with
    ``-(tau_I + tau_G + tau_Ext)``, ``-(tau_G + tau_Ext)`` and ``-tau_Ext``, all on the
    coordinates low-passed by :func:`limb.trial.smooth_derivatives` (so that the FDM-SGM
    difference is the inertia alone). A fixed-base trial (no ``ground_pelvis`` columns) runs
    the estimator's fixed-pelvis model; a floating-base one (e.g. a squat on a force plate:
    the pelvis moves, loads in the ground frame) runs :func:`limb.trial.floating_inverse_dynamics`,
    where the SGM keeps the pelvis orientation (it turns gravity) but sets every velocity and
    acceleration, the pelvis's included, to zero. Rows that are not finite in any model are
    left out of the statistics.

    Parameters
    ----------
    kinematics : the coordinates (fixed or floating base).
    loads : the foot load in the world frame, or ``None`` (no external load).
    model_dir : the model folder (default: the shipped limb).
    cutoff_hz : the coordinates' low-pass cutoff [Hz] (``None``: no filter).
    coordinate : the leg coordinate compared.
    body : the body the load acts on.

    Returns
    -------
    :class:`ModelAgreement` : the three series (N,) [N m] and the agreements.

    Raises
    ------
    UnknownNameError : ``coordinate`` is not a coordinate of the limb.
    DataFileError : missing coordinate columns (:func:`limb.trial.trial_coordinates`).
    InputError : loads that do not overlap the kinematics; too few, non-uniform or non-finite
        samples to differentiate (:func:`limb.trial.smooth_derivatives`).
    """
    from limb.stats import agreement

    leg = LimbModel(model_dir)
    t = kinematics.time
    N = t.shape[0]
    floating = has_pelvis(kinematics)
    fl = LimbModel(model_dir, floating_base=True) if floating else leg
    Q = trial_coordinates(kinematics, fl.coordinates)
    d = smooth_derivatives(t, Q, cutoff_hz)
    if loads is None:
        F = P = M = np.zeros((N, 3))
    else:
        rl = resample_loads(loads, t)
        F, P, M = rl.force, rl.point, rl.moment
    j = leg.coordinate_index(coordinate)
    zero = np.zeros_like(d.q)
    if floating:
        fl0 = LimbModel(model_dir, floating_base=True, gravity=(0.0, 0.0, 0.0))
        leg0 = LimbModel(model_dir, gravity=(0.0, 0.0, 0.0))
        fdm = floating_inverse_dynamics(fl, leg, d.q, d.v, d.a, F, P, M, body).tau_muscle[:, j]
        sgm = floating_inverse_dynamics(fl, leg, d.q, zero, zero, F, P, M, body).tau_muscle[:, j]
        pgm = floating_inverse_dynamics(fl0, leg0, d.q, zero, zero, F, P, M,
                                        body).tau_muscle[:, j]
    else:
        est = ForceEstimator(leg, foot_body=body)
        fdm = est.run(d.q, F, P, M, V=d.v, A=d.a).tau[:, j]
        sgm = est.run(d.q, F, P, M).tau[:, j]
        zero_g = LimbModel(model_dir, gravity=(0.0, 0.0, 0.0))
        pgm = ForceEstimator(zero_g, foot_body=body).run(d.q, F, P, M).tau[:, j]
    ok = np.isfinite(fdm) & np.isfinite(sgm) & np.isfinite(pgm)
    return ModelAgreement(t, fdm, sgm, pgm, agreement(fdm[ok], sgm[ok]),
                          agreement(fdm[ok], pgm[ok]), d.description)


@dataclass(frozen=True)
class MuscleComparison:
    """One muscle against a reference: Pearson ``r`` [-] (NaN if either is constant),
    ``rmse`` [N], the reference's and limb's peaks [N], over ``n`` frames."""

    name: str
    r: float
    rmse: float
    ref_max: float
    limb_max: float
    n: int


def compare_forces(time: FloatArray, names: tuple[str, ...], forces: FloatArray,
                   reference: Storage, *, tol_s: float = 1e-3) -> list[MuscleComparison]:
    """Per-muscle correlation and RMSE of ``forces`` (N, m) [N] at ``time`` against the
    columns of ``reference`` (e.g. OpenSim's static-optimisation ``*_forces.sto``) named like
    ``names``, on the reference's frames (each matched to the nearest sample within ``tol_s``
    [s]; frames without a finite limb row are left out). Muscles absent from the reference are
    skipped."""
    idx = np.searchsorted(time, reference.time).clip(1, len(time) - 1)
    idx = np.where(np.abs(time[idx - 1] - reference.time) < np.abs(time[idx] - reference.time),
                   idx - 1, idx)
    close = np.abs(time[idx] - reference.time) <= tol_s
    out: list[MuscleComparison] = []
    for k, name in enumerate(names):
        if not reference.has(name):
            continue
        x = forces[idx, k]
        y = reference.column(name)
        ok = close & np.isfinite(x) & np.isfinite(y)
        x, y = x[ok], y[ok]
        if x.size < 3:
            continue
        r = (float(np.corrcoef(x, y)[0, 1]) if np.std(x) > 0 and np.std(y) > 0
             else float("nan"))
        out.append(MuscleComparison(name, r, float(np.sqrt(np.mean((x - y) ** 2))),
                                    float(y.max()), float(x.max()), int(x.size)))
    return out
