"""The muscle-force objective, OpenSim static optimisation's options, and the muscles'
force-length-velocity limit (compiled, per tick).

Objectives (``Objective.kind``), in activations ``a_i = F_i / F_max,i(t)``:

    stress       min sum_i (F_i / A_i)^2 = sum_i c_i a_i^2,  c_i = (F_max,i(t) / (A_i sigma))^2
                 (the 2022 paper's criterion; with ``A = F_iso / sigma``, ``c_i = 1`` without
                 physiology)
    activation   min sum_i a_i^p,  p = ``exponent`` (OpenSim's ``activation_exponent``)

Only ``p = 2`` is a quadratic programme: the closed form and the exact dual QP solve it, and the
two objectives coincide without physiology for the default areas. Other exponents are refused
with one line naming the supported ones (:data:`EXPONENTS`): a compiled convex solver for
``p != 2`` would be a different kernel, and OpenSim's own default is 2.

``physiology`` (OpenSim's ``use_muscle_physiology``): the maximum force of each muscle at this
tick is its active fibre force at full activation with an inextensible tendon, the quantity
OpenSim's ``Muscle::calcInextensibleTendonActiveFiberForce(s, 1)`` gives (Thelen 2003 curves, as
gait2392's ``Thelen2003Muscle``)::

    l_f     = sqrt((L - l_s)^2 + h^2),   h = l_0 sin(phi_0),   cos(phi) = (L - l_s) / l_f
    f_L     = exp(-(l_f / l_0 - 1)^2 / K_shape)                       (KshapeActive)
    v_n     = (dL/dt) cos(phi) / (v_max l_0),   dL/dt = -(C^T v)_i      (v [rad/s])
    f_V     : Thelen 2003's force-velocity at a = 1, inverted in closed form: shortening
              f_L (1 + v_n) / (1 - v_n / A_f), lengthening
              f_L ((F_len - 1) + k v_n F_len) / ((F_len - 1) + k v_n), k = 2 + 2/A_f, both
              continued linearly beyond OpenSim's thresholds (v_n = -1 and
              ``fv_linear_extrap_threshold`` F_len f_L) as ``calcdlceN`` does
    F_max(t) = F_iso f_V cos(phi),   at least 1e-3 F_iso (a muscle slack or stretched far
              beyond its curve keeps a tiny capacity, not zero: the weights stay finite)

(the passive force is not added: OpenSim's static optimisation leaves it out too). Without
velocities (a quasi-static trial) ``v_n = 0``: the force-length limit alone.
``min_activation`` is the activations' lower bound (OpenSim: the muscles' ``min_control``,
0.01 in gait2392). ``locked_joints`` adds the equilibrium row of each joint the limb welds but
muscles cross (gait2392's mtp: OpenSim's static optimisation balances ``mtp_angle_r`` with the
toe flexors and extensors; :meth:`limb.model.LimbModel.locked_rows`), its generalized force
taken as 0 (the toes' own weight, under 0.2 N m in gait, is left out).

Agreement with OpenSim 4.6 (subject01 walk1, RRA-adjusted model and kinematics, the tutorial's
static optimisation with physiology; ``tests/test_opensim_rra_so.py``) needs the model's own
knee kinematics (``limb build-model --knee osim``: the fitted four-bar's moment arms differ by
2-3 mm) and the locked mtp row.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from limb.errors import OptionError
from limb.layout import Bundle, array_field, scalar_field
from limb.thelen import MIN_CAPACITY, thelen_constants, thelen_max_force
from online.jit import kernel_jit

__all__ = ["EXPONENTS", "MIN_CAPACITY", "MP_ROWS", "OBJECTIVES", "Objective", "ObjectiveArrays",
           "muscle_limits", "thelen_max_force"]

FloatArray = NDArray[np.float64]

OBJECTIVES = ("stress", "activation")
"""The objectives: the sum of squared stresses (the 2022 paper), or of activations (OpenSim)."""

EXPONENTS = (2.0,)
"""The supported exponents ``p`` of ``sum a^p`` (a quadratic programme)."""


# rows of ObjectiveArrays.mp
MP_ROWS = 12
(R_FISO, R_C0, R_W0, R_L0, R_LS, R_H, R_VMAX, R_KSHAPE, R_AF, R_FLEN, R_FVTH, R_LMIN) = range(12)
THELEN_ROWS = [R_FISO, R_L0, R_LS, R_H, R_VMAX, R_KSHAPE, R_AF, R_FLEN, R_FVTH, R_LMIN]
"""The rows of :func:`limb.thelen.thelen_constants`'s values, in its order."""

_jit = kernel_jit()


@dataclass(frozen=True)
class Objective:
    """The solve's objective and OpenSim's static-optimisation options (module documentation).

    Attributes
    ----------
    kind : ``"stress"`` (default) or ``"activation"``.
    exponent : ``p`` of ``sum a^p``; only 2.
    physiology : the per-tick force-length-velocity maximum force.
    min_activation : the lower activation bound [-] in [0, 1) (bounded solvers).
    locked_joints : the welded joints' equilibrium rows (bounded solvers and the closed form).
    """

    kind: str = "stress"
    exponent: float = 2.0
    physiology: bool = False
    min_activation: float = 0.0
    locked_joints: bool = False

    def __post_init__(self) -> None:
        if self.kind not in OBJECTIVES:
            raise OptionError(f"objective {self.kind!r}; choose {', '.join(OBJECTIVES)}")
        if float(self.exponent) not in EXPONENTS:
            raise OptionError(
                f"exponent p = {self.exponent:g} makes sum a^p no quadratic programme; the "
                f"supported exponents are {', '.join(f'{p:g}' for p in EXPONENTS)} "
                "(OpenSim's default activation_exponent is 2)")
        if not (0.0 <= self.min_activation < 1.0):
            raise OptionError(f"min_activation (--min-activation) = {self.min_activation!r} "
                              "must lie in [0, 1) (OpenSim uses 0.01)")

    def describe(self, velocities: bool = True) -> str:
        """One line for a results file's header (``velocities``: the run had the muscles'
        speeds, so the physiology's maxima are force-length-velocity's, else force-length's
        at zero speed)."""
        what = ("sum (F/A)^2 (stress)" if self.kind == "stress"
                else f"sum a^{self.exponent:g} (activation)")
        parts = [f"objective {what}"]
        if self.physiology:
            curve = ("force-length-velocity" if velocities
                     else "force-length (quasi-static: at zero fibre speed)")
            parts.append(f"maximum forces from {curve} (Thelen 2003, inextensible "
                         "tendon; OpenSim's use_muscle_physiology)")
        if self.min_activation:
            parts.append(f"activations >= {self.min_activation:g}")
        if self.locked_joints:
            parts.append("locked joints balanced (mtp)")
        return "; ".join(parts)

    @property
    def default(self) -> bool:
        """Whether this is the plain stress objective (the tick then writes no weights)."""
        return (self.kind == "stress" and not self.physiology and self.min_activation == 0.0
                and not self.locked_joints)


@dataclass(frozen=True, eq=False)
class ObjectiveArrays(Bundle):
    """The compiled tick's objective: ``mp`` (:data:`MP_ROWS`, m) per-muscle constants (rows
    ``F_iso`` [N], the stress weight ``c0 = (F_iso / (A sigma))^2`` [-], the closed form's
    stress weight ``w0 = A^2 / max A^2`` [-], ``l_0``, ``l_s``, ``h`` [m], ``v_max`` [l_0/s],
    ``K_shape``, ``A_f``, ``F_len``, the extrapolation threshold [-], the minimum fibre length
    [m]); ``E`` (e, m) the locked-joint rows [m] (:meth:`limb.model.LimbModel.locked_rows`;
    ``e = 0`` without); ``kind`` (0 stress, 1 activation), ``physio`` (the
    force-length-velocity maximum), ``vel_given`` (``v_in`` holds the coordinates' velocities
    for the muscles' speeds; set per call)."""

    name = "objective"
    mp: FloatArray = array_field("float64", 2)
    E: FloatArray = array_field("float64", 2)
    kind: int = scalar_field("int64")
    physio: bool = scalar_field("bool")
    vel_given: bool = scalar_field("bool")

    @classmethod
    def build(cls, muscles: object, areas: FloatArray, sigma: float,
              objective: Objective, locked: FloatArray | None = None) -> ObjectiveArrays:
        """From a :class:`limb.muscleset.MuscleSet`, the areas [m^2], the specific tension
        [Pa] and the locked-joint rows (e, m) [m] (used with ``objective.locked_joints``).

        Raises
        ------
        OptionError : physiology for a muscle whose model's curves are not implemented (only
            Thelen 2003's are).
        """
        ms = muscles.muscles  # type: ignore[attr-defined]
        m = len(ms)
        mp = np.zeros((MP_ROWS, m))
        fiso = np.array([mu.max_isometric_force for mu in ms], dtype=float)
        A = np.asarray(areas, dtype=float)
        mp[R_FISO] = fiso
        mp[R_C0] = (fiso / (A * sigma)) ** 2
        mp[R_W0] = A**2 / (A**2).max()
        for k, mu in enumerate(ms):
            if objective.physiology and mu.kind not in ("Thelen2003Muscle", ""):
                raise OptionError(
                    f"physiology: muscle {mu.name} is a {mu.kind}; its curves are not "
                    "implemented (Thelen2003Muscle only); drop --physiology or convert the "
                    "model's muscles to Thelen2003Muscle")
            # limb.thelen's constants: F_iso, l0, ls, h, v_max, K_shape, A_f, F_len, the
            # extrapolation threshold, the minimum fibre length (fixed-width pennation)
            mp[THELEN_ROWS, k] = thelen_constants(mu)
        E = (np.ascontiguousarray(locked, dtype=float).reshape(-1, m)
             if objective.locked_joints and locked is not None else np.zeros((0, m)))
        return cls(mp, E, OBJECTIVES.index(objective.kind), bool(objective.physiology), False)

    @classmethod
    def placeholders(cls, m: int) -> ObjectiveArrays:
        """The plain stress objective (no physiology) for ``m`` muscles."""
        mp = np.zeros((MP_ROWS, m))
        return cls(mp, np.zeros((0, m)), 0, False, False)


@_jit
def muscle_limits(C, L, v, use_v, mp, kind, physio, fo, Pd, wc):  # type: ignore[no-untyped-def]
    """This tick's muscle maxima and weights. Writes ``fo`` (m,) the maximum forces [N]
    (``F_iso``, or :func:`thelen_max_force` with ``physio`` at lengths ``L`` [m] and, with
    ``use_v``, the lengthening speeds ``-(C^T v)`` [m/s]); with a dual block ``Pd`` (6, m)
    (rows of :data:`online.dual_kernels.P_ROWS`; ``Pd.shape[1] != m``: none), its ``F_max``,
    ``c`` and ``1/(2c)``; ``wc`` (m,) the closed form's weights ``F_max^2`` (activation) or
    ``A^2`` (stress), scaled to at most 1."""
    n, m = C.shape
    wmax = 0.0
    for k in range(m):
        f = mp[R_FISO, k]
        if physio:
            V = 0.0
            if use_v:
                for i in range(n):
                    V -= C[i, k] * v[i]
            f = thelen_max_force(L[k], V, f, mp[R_L0, k], mp[R_LS, k], mp[R_H, k],
                                 mp[R_VMAX, k], mp[R_KSHAPE, k], mp[R_AF, k], mp[R_FLEN, k],
                                 mp[R_FVTH, k], mp[R_LMIN, k])
        fo[k] = f
        r = f / mp[R_FISO, k]
        if kind == 1:
            c = 1.0
            wc[k] = f * f
        else:
            c = mp[R_C0, k] * r * r
            wc[k] = mp[R_W0, k]
        if Pd.shape[1] == m:
            Pd[0, k] = f
            Pd[1, k] = c
            Pd[2, k] = 0.5 / c
        wmax = max(wmax, wc[k])
    for k in range(m):
        wc[k] /= wmax
