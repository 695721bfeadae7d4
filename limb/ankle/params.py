"""Parameters of the EMG-driven Hill ankle model (Qiu et al. 2024, Sensors 24:2906).

Three groups of values, each a frozen dataclass:

* :class:`MuscleParams` -- the four per-muscle constants the paper identifies (Table 1):
  maximum isometric force ``F0`` [N], optimal fibre length ``l0`` [m], tendon slack length
  ``ls`` [m] and pennation angle at the optimal fibre length ``phi0`` [rad], plus a strength
  scale (extended set only, multiplies ``F0``).
* :class:`ActivationParams` -- electromechanical delay and the neural-activation coefficients
  of eq. 1, the non-linear shape factor ``A`` of eq. 2.
* :class:`HillConstants` -- values the paper keeps fixed (lambda of eq. 7, the maximum
  contraction velocity) and the two numerical constants this implementation adds (fibre
  damping, maximum pennation).

Named sets: :data:`TABLE1` (the paper's initial, anatomical values) and :data:`TABLE3` (the
paper's GA-optimised values, six subjects). Table 1's ranges (``F0`` and ``l0`` +/-50 %,
``ls`` +/-15 %, ``phi0`` +/-50 %) define the 16-parameter identification space
(:func:`standard_space`); :func:`extended_space` adds the delay, the two activation poles,
``A`` and one strength scale per muscle group.

=====================  ==========  ==================  ====================================
parameter              default     bounds              meaning
=====================  ==========  ==================  ====================================
``delay``              0.040 s     [0.010, 0.100] s    electromechanical delay d_e (eq. 1)
``beta1``              -0.052      from the poles      eq. 1, at ``reference_rate_hz``
``beta2``              0.000627    from the poles      eq. 1, at ``reference_rate_hz``
``alpha``              0.9486      1 + beta1 + beta2   eq. 1 gain (unit static gain)
``shape_factor`` A     -1.5        [-3, -0.01]         eq. 2
``lambda_``            0.15        fixed               eq. 7
``max_velocity``       10 l0/s     fixed               v0 of eq. 15 (Zajac 1989)
``damping``            0.1         (0, 1]              fibre damping (departure, see hill)
``max_pennation``      acos(0.1)   fixed               pennation cap (departure)
``strength``           1.0         [0.5, 3.0]          F0 multiplier (extended set)
=====================  ==========  ==================  ====================================
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any, Final, Literal

import numpy as np
from numpy.typing import NDArray

from limb.errors import InputError, UnknownNameError

MUSCLES: Final[tuple[str, ...]] = ("tib_ant_r", "soleus_r", "med_gas_r", "lat_gas_r")
"""The four muscles, named as in OpenSim gait2392 and in CEINMS ``emgFilt.sto`` columns."""

MUSCLE_GROUPS: Final[dict[str, tuple[str, ...]]] = {
    "dorsiflexors": ("tib_ant_r",),
    "plantarflexors": ("soleus_r", "med_gas_r", "lat_gas_r"),
}
"""Groups sharing one strength scale in the extended set (as CEINMS-RT's calibration does)."""

MUSCLE_FIELDS: Final[tuple[str, ...]] = (
    "max_isometric_force",
    "optimal_fiber_length",
    "tendon_slack_length",
    "pennation_at_optimal",
)

TABLE1_RANGES: Final[dict[str, float]] = {
    "max_isometric_force": 0.50,
    "optimal_fiber_length": 0.50,
    "tendon_slack_length": 0.15,
    "pennation_at_optimal": 0.50,
}
"""Relative half-widths of Table 1's ranges ("Range of values")."""


@dataclass(frozen=True)
class MuscleParams:
    """One musculotendon unit's constants.

    Attributes:
        name: OpenSim muscle name.
        max_isometric_force: ``F0`` [N], default per Table 1, range +/-50 %.
        optimal_fiber_length: ``l0`` [m], range +/-50 %.
        tendon_slack_length: ``ls`` [m], range +/-15 %.
        pennation_at_optimal: ``phi0`` [rad], range +/-50 %.
        strength: dimensionless multiplier of ``F0`` [-], default 1, range [0.5, 3]
            (extended set only).
    """

    name: str
    max_isometric_force: float
    optimal_fiber_length: float
    tendon_slack_length: float
    pennation_at_optimal: float
    strength: float = 1.0

    def __post_init__(self) -> None:
        for f in (*MUSCLE_FIELDS, "strength"):
            v = float(getattr(self, f))
            if not math.isfinite(v) or v < 0.0:
                raise InputError(f"muscle '{self.name}': {f} = {v!r} must be finite and >= 0")
        if self.max_isometric_force <= 0 or self.optimal_fiber_length <= 0:
            raise InputError(
                f"muscle '{self.name}': max_isometric_force and optimal_fiber_length must be > 0"
            )
        if self.tendon_slack_length <= 0:
            raise InputError(f"muscle '{self.name}': tendon_slack_length must be > 0")
        if not self.pennation_at_optimal < math.pi / 2:
            raise InputError(
                f"muscle '{self.name}': pennation_at_optimal = {self.pennation_at_optimal!r} rad "
                f"must be in [0, pi/2)"
            )


@dataclass(frozen=True)
class ActivationParams:
    """EMG-to-activation constants (eqs. 1 and 2).

    Eq. 1 (neural activation, a recursive filter at the EMG sample rate)::

        u[n] = alpha e[n - d] - beta1 u[n-1] - beta2 u[n-2]

    Eq. 2 (muscle activation, standard form of Manal 2004 / CEINMS)::

        a = (exp(A u) - 1) / (exp(A) - 1),   A in (-3, 0)

    The coefficients are discrete-time and so depend on the sample rate. They are *defined at*
    ``reference_rate_hz``; :meth:`at_rate` carries them to another rate ``fs`` by mapping the
    poles of ``z^2 + beta1 z + beta2`` as ``z -> z^(reference_rate_hz / fs)`` (the continuous
    poles ``s = ln(z) f_ref`` are kept: impulse invariance), recomputing ``beta1 = -(z1 + z2)``,
    ``beta2 = z1 z2`` and scaling ``alpha`` so that the static gain ``alpha / (1 + beta1 +
    beta2)`` is unchanged; the delay is rounded to whole samples, ``d = round(delay fs)``.

    Attributes:
        delay: electromechanical delay d_e [s], default 0.040, bounds [0.010, 0.100].
        alpha: gain [-], default 0.9486 (= 1 + beta1 + beta2 to 4 digits: unit gain).
        beta1: [-], default -0.052.
        beta2: [-], default 0.000627.
        shape_factor: A [-], default -1.5, bounds [-3, -0.01] (A -> 0 is linear).
        reference_rate_hz: the rate the coefficients are defined at [Hz], default 100 (the
            paper does not state its rate; 100 Hz is the rate of the CEINMS envelopes).
    """

    delay: float = 0.040
    alpha: float = 0.9486
    beta1: float = -0.052
    beta2: float = 0.000627
    shape_factor: float = -1.5
    reference_rate_hz: float = 100.0

    def __post_init__(self) -> None:
        if not (0.0 <= self.delay <= 1.0):
            raise InputError(f"activation delay = {self.delay!r} s is outside [0, 1] s")
        if not (-3.0 <= self.shape_factor <= 0.0):
            raise InputError(
                f"activation shape_factor A = {self.shape_factor!r} is outside [-3, 0]"
            )
        if not self.reference_rate_hz > 0:
            raise InputError(
                f"activation reference_rate_hz = {self.reference_rate_hz!r} must be > 0"
            )
        if not (np.isfinite(self.alpha) and self.alpha > 0.0):
            raise InputError(
                f"activation alpha = {self.alpha!r} must be a number > 0 (the filter's gain; "
                "unit static gain: alpha = 1 + beta1 + beta2; 0 silences every muscle)")
        z = np.roots([1.0, self.beta1, self.beta2])
        if np.any(np.abs(z) >= 1.0):
            raise InputError(
                f"activation filter (beta1={self.beta1!r}, beta2={self.beta2!r}) is unstable: "
                f"poles {z.tolist()} must lie inside the unit circle"
            )

    @classmethod
    def from_poles(
        cls, c1: float, c2: float, *, delay: float = 0.040, shape_factor: float = -1.5,
        reference_rate_hz: float = 100.0,
    ) -> ActivationParams:
        """CEINMS form: ``beta1 = c1 + c2``, ``beta2 = c1 c2``, ``alpha = 1 + beta1 + beta2``
        (poles at ``-c1``, ``-c2``; CEINMS's default ``c1 = c2 = -0.5``)."""
        b1, b2 = c1 + c2, c1 * c2
        return cls(delay=delay, alpha=1.0 + b1 + b2, beta1=b1, beta2=b2,
                   shape_factor=shape_factor, reference_rate_hz=reference_rate_hz)

    def poles(self) -> tuple[float, float]:
        """``(c1, c2)`` with ``z^2 + beta1 z + beta2 = (z + c1)(z + c2)`` (real poles only)."""
        disc = self.beta1 * self.beta1 - 4.0 * self.beta2
        if disc < 0:
            raise InputError(
                f"activation filter has complex poles (beta1^2 - 4 beta2 = {disc:.3g} < 0)"
            )
        s = math.sqrt(disc)
        return (0.5 * (self.beta1 + s), 0.5 * (self.beta1 - s))

    def flag_span(self, rate_hz: float, tol: float = 0.01) -> int:
        """[samples] how long a substituted EMG sample reaches the activations after its own
        tick: the delay plus the samples until the activation dynamics' impulse response
        ``u[n] = alpha e[n - d] - beta1 u[n-1] - beta2 u[n-2]`` stays below ``tol`` of its
        peak (the ticks :data:`~limb.conventions.FLAG_EMG` marks for it)."""
        alpha, b1, b2, d = self.at_rate(rate_hz)
        u1 = u2 = 0.0
        h = []
        for n in range(int(60.0 * rate_hz) + 2):  # (a minute at most)
            u = (alpha if n == 0 else 0.0) - b1 * u1 - b2 * u2
            u2, u1 = u1, u
            h.append(abs(u))
            if n > 2 and max(h[-3:]) < tol * max(h):
                break
        peak = max(h)
        last = max(i for i, x in enumerate(h) if x >= tol * peak)
        return d + last

    def at_rate(self, rate_hz: float) -> tuple[float, float, float, int]:
        """``(alpha, beta1, beta2, delay_samples)`` for EMG sampled at ``rate_hz`` [Hz]."""
        if not (rate_hz > 0 and math.isfinite(rate_hz)):
            raise InputError(f"EMG sample rate = {rate_hz!r} Hz must be finite and > 0")
        d = int(round(self.delay * rate_hz))
        if abs(rate_hz - self.reference_rate_hz) < 1e-9 * self.reference_rate_hz:
            return (self.alpha, self.beta1, self.beta2, d)
        ratio = self.reference_rate_hz / rate_hz
        z = np.roots([1.0, self.beta1, self.beta2]).astype(complex)
        zn = np.where(np.abs(z) > 0, np.exp(np.log(z + 0j) * ratio), 0.0)
        b1 = float(np.real(-(zn[0] + zn[1])))
        b2 = float(np.real(zn[0] * zn[1]))
        gain = self.alpha / (1.0 + self.beta1 + self.beta2)
        return (gain * (1.0 + b1 + b2), b1, b2, d)


@dataclass(frozen=True)
class HillConstants:
    """Constants of the Hill model that the identification keeps fixed.

    Attributes:
        lambda_: activation dependence of the optimal fibre length, eq. 7 [-], default 0.15.
        max_velocity: maximum contraction velocity v0 [optimal fibre lengths per s], default 10
            (the paper keeps "the original value within the literature").
        damping: fibre damping beta [-] of the damped equilibrium (departure from the paper,
            see :mod:`limb.ankle.hill`), default 0.1, bounds (0, 1].
        max_pennation: pennation cap [rad], default acos(0.1) = 84.3 deg.
        tendon: ``"elastic"`` (eq. 17 tendon, fibre length integrated with RK4) or
            ``"rigid"`` (inextensible tendon of slack length ``ls``).
    """

    lambda_: float = 0.15
    max_velocity: float = 10.0
    damping: float = 0.1
    max_pennation: float = math.acos(0.1)
    tendon: Literal["elastic", "rigid"] = "elastic"

    def __post_init__(self) -> None:
        if not (0.0 <= self.lambda_ < 1.0):
            raise InputError(f"lambda_ = {self.lambda_!r} is outside [0, 1)")
        if not self.max_velocity > 0:
            raise InputError(f"max_velocity = {self.max_velocity!r} l0/s must be > 0")
        if not (0.0 < self.damping <= 1.0):
            raise InputError(f"damping = {self.damping!r} is outside (0, 1]")
        if not (0.0 < self.max_pennation < math.pi / 2):
            raise InputError(f"max_pennation = {self.max_pennation!r} rad is outside (0, pi/2)")
        if self.tendon not in ("elastic", "rigid"):
            raise InputError(f"tendon = {self.tendon!r}; valid values are: elastic, rigid")


@dataclass(frozen=True)
class AnkleParams:
    """A complete parameter set of the ankle model.

    Attributes:
        muscles: one :class:`MuscleParams` per muscle, in the order of :data:`MUSCLES` (or any
            subset order the caller uses consistently).
        activation: :class:`ActivationParams`.
        hill: :class:`HillConstants`.
        name: label of the set (e.g. ``"table1"``).
    """

    muscles: tuple[MuscleParams, ...]
    activation: ActivationParams = field(default_factory=ActivationParams)
    hill: HillConstants = field(default_factory=HillConstants)
    name: str = "custom"

    def __post_init__(self) -> None:
        names = [m.name for m in self.muscles]
        if len(set(names)) != len(names) or not names:
            raise InputError(f"muscle names must be unique and non-empty, got {names}")

    @property
    def muscle_names(self) -> tuple[str, ...]:
        return tuple(m.name for m in self.muscles)

    def muscle(self, name: str) -> MuscleParams:
        for m in self.muscles:
            if m.name == name:
                return m
        raise UnknownNameError("muscle", name, self.muscle_names)

    def matrix(self) -> NDArray[np.float64]:
        """``(n_muscles, 5)`` array: F0*strength [N], l0 [m], ls [m], phi0 [rad], strength."""
        return np.array(
            [[m.max_isometric_force * m.strength, m.optimal_fiber_length,
              m.tendon_slack_length, m.pennation_at_optimal, m.strength] for m in self.muscles],
            dtype=float,
        )

    def with_muscles(self, muscles: tuple[MuscleParams, ...], name: str | None = None
                     ) -> AnkleParams:
        return replace(self, muscles=muscles, name=self.name if name is None else name)


def _set(name: str, rows: dict[str, tuple[float, float, float, float]]) -> AnkleParams:
    return AnkleParams(
        muscles=tuple(
            MuscleParams(m, f0, l0, ls, math.radians(phi)) for m, (f0, l0, ls, phi) in rows.items()
        ),
        name=name,
    )


TABLE1: Final[AnkleParams] = _set(
    "table1",
    {
        "tib_ant_r": (1270.0, 0.031, 0.31, 12.0),
        "soleus_r": (2830.0, 0.030, 0.268, 25.0),
        "med_gas_r": (1115.0, 0.045, 0.408, 17.0),
        "lat_gas_r": (490.0, 0.064, 0.385, 8.0),
    },
)
"""Table 1 of the paper: initial (anatomical) values, from Delp 1990 and Yamaguchi 1990."""

TABLE3: Final[AnkleParams] = _set(
    "table3",
    {
        "tib_ant_r": (1247.985, 0.027, 0.314, 12.010),
        "soleus_r": (4070.933, 0.032, 0.309, 25.702),
        "med_gas_r": (1422.002, 0.050, 0.326, 14.302),
        "lat_gas_r": (632.503, 0.059, 0.422, 7.307),
    },
)
"""Table 3 of the paper: GA-optimised values (six subjects, seated ankle bench).
Medial gastrocnemius ls = 0.326 m is -20 % of Table 1's 0.408 m, outside the stated +/-15 %
range: the paper's range and its result are not consistent for that value."""

PARAMETER_SETS: Final[dict[str, AnkleParams]] = {"table1": TABLE1, "table3": TABLE3}


def named_set(name: str) -> AnkleParams:
    """A named parameter set (``"table1"`` or ``"table3"``)."""
    try:
        return PARAMETER_SETS[name]
    except KeyError:
        raise UnknownNameError("parameter set", name, tuple(PARAMETER_SETS)) from None


@dataclass(frozen=True)
class ParameterSpace:
    """A box of identifiable parameters and how they map onto an :class:`AnkleParams`.

    Attributes:
        names: parameter labels, ``"<muscle>.<field>"`` for muscle values, ``"activation.delay"``,
            ``"activation.c1"``, ``"activation.c2"``, ``"activation.shape_factor"``,
            ``"strength.<group>"``.
        lower, upper: bounds, in the parameters' SI units (radians for angles).
        base: the set whose other values are kept.
    """

    names: tuple[str, ...]
    lower: NDArray[np.float64]
    upper: NDArray[np.float64]
    base: AnkleParams

    @property
    def dim(self) -> int:
        return len(self.names)

    @property
    def extended(self) -> bool:
        return any(n.split(".")[1] not in MUSCLE_FIELDS for n in self.names)

    def default(self) -> NDArray[np.float64]:
        """The base set's values of the parameters."""
        out = np.empty(self.dim)
        c1, c2 = self.base.activation.poles()
        for i, n in enumerate(self.names):
            head, tail = n.split(".", 1)
            if head == "activation":
                out[i] = {"delay": self.base.activation.delay, "c1": c1, "c2": c2,
                          "shape_factor": self.base.activation.shape_factor}[tail]
            elif head == "strength":
                out[i] = self.base.muscle(MUSCLE_GROUPS[tail][0]).strength
            else:
                out[i] = getattr(self.base.muscle(head), tail)
        return out

    def build(self, x: NDArray[np.float64] | list[float], name: str = "identified"
              ) -> AnkleParams:
        """The :class:`AnkleParams` for the parameter vector ``x`` (clipped to the box)."""
        xv = np.clip(np.asarray(x, dtype=float).reshape(-1), self.lower, self.upper)
        if xv.size != self.dim:
            raise InputError(f"parameter vector has {xv.size} values; the space has {self.dim}")
        per: dict[str, dict[str, Any]] = {m: {} for m in self.base.muscle_names}
        act: dict[str, float] = {}
        for n, v in zip(self.names, xv, strict=True):
            head, tail = n.split(".", 1)
            if head == "activation":
                act[tail] = float(v)
            elif head == "strength":
                for m in MUSCLE_GROUPS[tail]:
                    per[m]["strength"] = float(v)
            else:
                per[head][tail] = float(v)
        muscles = tuple(replace(m, **per[m.name]) for m in self.base.muscles)
        activation = self.base.activation
        if act:
            c1, c2 = activation.poles()
            activation = ActivationParams.from_poles(
                act.get("c1", c1), act.get("c2", c2),
                delay=act.get("delay", activation.delay),
                shape_factor=act.get("shape_factor", activation.shape_factor),
                reference_rate_hz=activation.reference_rate_hz,
            )
        return replace(self.base, muscles=muscles, activation=activation, name=name)


def standard_space(base: AnkleParams = TABLE1, reference: AnkleParams = TABLE1
                   ) -> ParameterSpace:
    """The paper's 16 parameters: F0, l0, ls, phi0 of each muscle, in Table 1's ranges around
    ``reference`` (default Table 1), other values from ``base``."""
    names, lo, hi = [], [], []
    for m in base.muscles:
        ref = reference.muscle(m.name)
        for f in MUSCLE_FIELDS:
            v = getattr(ref, f)
            w = TABLE1_RANGES[f]
            names.append(f"{m.name}.{f}")
            lo.append(v * (1 - w))
            hi.append(v * (1 + w))
    return ParameterSpace(tuple(names), np.array(lo), np.array(hi), base)


EXTENDED_BOUNDS: Final[dict[str, tuple[float, float]]] = {
    "activation.delay": (0.010, 0.100),
    "activation.c1": (-0.95, 0.0),
    "activation.c2": (-0.95, 0.0),
    "activation.shape_factor": (-3.0, -0.01),
    "strength.dorsiflexors": (0.5, 3.0),
    "strength.plantarflexors": (0.5, 3.0),
}
"""Bounds of the opt-in extended parameters (delay [s], poles at the reference rate, A,
strength scales)."""


def extended_space(base: AnkleParams = TABLE1, reference: AnkleParams = TABLE1
                   ) -> ParameterSpace:
    """:func:`standard_space` plus delay, the two activation poles (CEINMS c1, c2), A and one
    strength scale per group of :data:`MUSCLE_GROUPS` (22 parameters for four muscles)."""
    s = standard_space(base, reference)
    groups = [g for g, ms in MUSCLE_GROUPS.items() if all(m in base.muscle_names for m in ms)]
    extra = [k for k in EXTENDED_BOUNDS if not k.startswith("strength.")] + [
        f"strength.{g}" for g in groups
    ]
    lo = [EXTENDED_BOUNDS[k][0] for k in extra]
    hi = [EXTENDED_BOUNDS[k][1] for k in extra]
    return ParameterSpace(
        s.names + tuple(extra), np.concatenate([s.lower, lo]), np.concatenate([s.upper, hi]), base
    )
