"""Scalar functions of one coordinate, as OpenSim defines them, each with its derivatives.

OpenSim uses these inside ``CustomJoint`` transform axes (e.g. gait2392's knee translations) and
``MovingPathPoint`` locations. Every function maps a coordinate value ``x`` [rad or m] to a value
``f(x)`` and provides ``d1(x) = df/dx`` and ``d2(x) = d^2f/dx^2`` for the Jacobians and the full
dynamic model. All accept scalars or numpy arrays.

``SimmSpline`` is the cubic spline of Forsythe, Malcolm & Moler (1977), *Computer Methods for
Mathematical Computations*, routine ``spline``: end conditions match the third derivative of the
cubic through the first (last) four knots; with three knots it is a parabola, with two a line.
Outside the knots it is extended linearly with the end slope, as OpenSim's ``SimmSpline`` does.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from limb.errors import ModelFileError

FloatArray = NDArray[np.float64]


class Function(Protocol):
    """A scalar function of one variable with first and second derivatives."""

    def value(self, x: ArrayLike) -> FloatArray | float: ...

    def d1(self, x: ArrayLike) -> FloatArray | float: ...

    def d2(self, x: ArrayLike) -> FloatArray | float: ...

    def to_dict(self) -> dict[str, object]: ...


def _out(x: ArrayLike, y: FloatArray) -> FloatArray | float:
    return float(y) if np.ndim(x) == 0 else y


@dataclass(frozen=True)
class Constant:
    """``f(x) = c``."""

    c: float

    def value(self, x: ArrayLike) -> FloatArray | float:
        return _out(x, np.full(np.shape(x), self.c, dtype=float))

    def d1(self, x: ArrayLike) -> FloatArray | float:
        return _out(x, np.zeros(np.shape(x)))

    def d2(self, x: ArrayLike) -> FloatArray | float:
        return _out(x, np.zeros(np.shape(x)))

    def to_dict(self) -> dict[str, object]:
        return {"type": "Constant", "value": self.c}


@dataclass(frozen=True)
class Linear:
    """``f(x) = a x + b`` (OpenSim ``LinearFunction`` coefficients ``a b``)."""

    a: float
    b: float = 0.0

    def value(self, x: ArrayLike) -> FloatArray | float:
        return _out(x, self.a * np.asarray(x, dtype=float) + self.b)

    def d1(self, x: ArrayLike) -> FloatArray | float:
        return _out(x, np.full(np.shape(x), self.a, dtype=float))

    def d2(self, x: ArrayLike) -> FloatArray | float:
        return _out(x, np.zeros(np.shape(x)))

    def to_dict(self) -> dict[str, object]:
        return {"type": "Linear", "a": self.a, "b": self.b}


@dataclass(frozen=True)
class Polynomial:
    """``f(x) = sum_k c_k x^(n-k)`` (OpenSim ``PolynomialFunction``, highest power first)."""

    coefficients: tuple[float, ...]

    def value(self, x: ArrayLike) -> FloatArray | float:
        return _out(x, np.polyval(self.coefficients, np.asarray(x, dtype=float)))

    def d1(self, x: ArrayLike) -> FloatArray | float:
        return _out(x, np.polyval(np.polyder(self.coefficients), np.asarray(x, dtype=float)))

    def d2(self, x: ArrayLike) -> FloatArray | float:
        return _out(x, np.polyval(np.polyder(self.coefficients, 2), np.asarray(x, dtype=float)))

    def to_dict(self) -> dict[str, object]:
        return {"type": "Polynomial", "coefficients": list(self.coefficients)}


@dataclass(frozen=True)
class Multiplier:
    """``f(x) = s g(x)`` (OpenSim ``MultiplierFunction``, used by scaled models)."""

    scale: float
    inner: Function

    def value(self, x: ArrayLike) -> FloatArray | float:
        return self.scale * self.inner.value(x)

    def d1(self, x: ArrayLike) -> FloatArray | float:
        return self.scale * self.inner.d1(x)

    def d2(self, x: ArrayLike) -> FloatArray | float:
        return self.scale * self.inner.d2(x)

    def to_dict(self) -> dict[str, object]:
        return {"type": "Multiplier", "scale": self.scale, "inner": self.inner.to_dict()}


@dataclass(frozen=True)
class PiecewiseCubic:
    """Piecewise cubic ``f(x) = y_i + b_i t + c_i t^2 + d_i t^3``, ``t = x - x_i`` on
    ``[x_i, x_{i+1}]``, extended linearly outside ``[x_0, x_{n-1}]`` with the end slopes."""

    x: tuple[float, ...]
    y: tuple[float, ...]
    kind: str
    _b: FloatArray = field(repr=False, compare=False)
    _c: FloatArray = field(repr=False, compare=False)
    _d: FloatArray = field(repr=False, compare=False)

    @property
    def b(self) -> FloatArray:
        """Linear coefficients ``b_i`` (one per knot) [unit of y / unit of x]."""
        return self._b

    @property
    def c(self) -> FloatArray:
        """Quadratic coefficients ``c_i`` [unit of y / unit of x^2]."""
        return self._c

    @property
    def d(self) -> FloatArray:
        """Cubic coefficients ``d_i`` [unit of y / unit of x^3]."""
        return self._d

    def _locate(self, x: ArrayLike) -> tuple[FloatArray, NDArray[np.intp], FloatArray]:
        xs = np.asarray(self.x)
        xa = np.asarray(x, dtype=float)
        i = np.clip(np.searchsorted(xs, xa, side="right") - 1, 0, len(xs) - 2)
        return xa, i, xa - xs[i]

    def value(self, x: ArrayLike) -> FloatArray | float:
        xa, i, t = self._locate(x)
        xs, ys = np.asarray(self.x), np.asarray(self.y)
        inside = ys[i] + t * (self._b[i] + t * (self._c[i] + t * self._d[i]))
        lo = ys[0] + self._b[0] * (xa - xs[0])
        hi = ys[-1] + self._b[-1] * (xa - xs[-1])
        return _out(x, np.where(xa < xs[0], lo, np.where(xa > xs[-1], hi, inside)))

    def d1(self, x: ArrayLike) -> FloatArray | float:
        xa, i, t = self._locate(x)
        xs = np.asarray(self.x)
        inside = self._b[i] + t * (2.0 * self._c[i] + 3.0 * t * self._d[i])
        return _out(
            x, np.where(xa < xs[0], self._b[0], np.where(xa > xs[-1], self._b[-1], inside))
        )

    def d2(self, x: ArrayLike) -> FloatArray | float:
        xa, i, t = self._locate(x)
        xs = np.asarray(self.x)
        inside = 2.0 * self._c[i] + 6.0 * t * self._d[i]
        return _out(x, np.where((xa < xs[0]) | (xa > xs[-1]), 0.0, inside))

    def to_dict(self) -> dict[str, object]:
        return {"type": self.kind, "x": list(self.x), "y": list(self.y)}


def _check_knots(x: ArrayLike, y: ArrayLike, what: str) -> tuple[FloatArray, FloatArray]:
    xa = np.asarray(x, dtype=float).ravel()
    ya = np.asarray(y, dtype=float).ravel()
    if xa.size != ya.size or xa.size < 2:
        raise ModelFileError(
            f"{what}: needs >= 2 knots with as many x as y (got {xa.size}, {ya.size})")
    if np.any(np.diff(xa) <= 0):
        raise ModelFileError(f"{what}: knot abscissae must increase strictly, got {xa.tolist()}")
    return xa, ya


def simm_spline(x: ArrayLike, y: ArrayLike) -> PiecewiseCubic:
    """OpenSim ``SimmSpline``: the Forsythe-Malcolm-Moler cubic spline through ``(x, y)``."""
    xa, ya = _check_knots(x, y, "SimmSpline")
    n = xa.size
    b = np.zeros(n)
    c = np.zeros(n)
    d = np.zeros(n)
    if n == 2:
        b[:] = (ya[1] - ya[0]) / (xa[1] - xa[0])
        return PiecewiseCubic(tuple(xa), tuple(ya), "SimmSpline", b, c, d)
    nm1 = n - 1
    d[0] = xa[1] - xa[0]
    c[1] = (ya[1] - ya[0]) / d[0]
    for i in range(1, nm1):
        d[i] = xa[i + 1] - xa[i]
        b[i] = 2.0 * (d[i - 1] + d[i])
        c[i + 1] = (ya[i + 1] - ya[i]) / d[i]
        c[i] = c[i + 1] - c[i]
    b[0] = -d[0]
    b[nm1] = -d[n - 2]
    c[0] = 0.0
    c[nm1] = 0.0
    if n > 3:
        c[0] = c[2] / (xa[3] - xa[1]) - c[1] / (xa[2] - xa[0])
        c[nm1] = c[n - 2] / (xa[nm1] - xa[n - 3]) - c[n - 3] / (xa[n - 2] - xa[n - 4])
        c[0] = c[0] * d[0] * d[0] / (xa[3] - xa[0])
        c[nm1] = -c[nm1] * d[n - 2] * d[n - 2] / (xa[nm1] - xa[n - 4])
    for i in range(1, n):
        t = d[i - 1] / b[i - 1]
        b[i] -= t * d[i - 1]
        c[i] -= t * c[i - 1]
    c[nm1] /= b[nm1]
    for j in range(nm1):
        i = n - 2 - j
        c[i] = (c[i] - d[i] * c[i + 1]) / b[i]
    b[nm1] = (ya[nm1] - ya[n - 2]) / d[n - 2] + d[n - 2] * (c[n - 2] + 2.0 * c[nm1])
    for i in range(nm1):
        b[i] = (ya[i + 1] - ya[i]) / d[i] - d[i] * (c[i + 1] + 2.0 * c[i])
        d[i] = (c[i + 1] - c[i]) / d[i]
        c[i] = 3.0 * c[i]
    c[nm1] = 3.0 * c[nm1]
    d[nm1] = d[n - 2]
    return PiecewiseCubic(tuple(xa), tuple(ya), "SimmSpline", b, c, d)


def natural_cubic_spline(x: ArrayLike, y: ArrayLike) -> PiecewiseCubic:
    """OpenSim ``NaturalCubicSpline`` (second derivative zero at both ends)."""
    from scipy.interpolate import CubicSpline

    xa, ya = _check_knots(x, y, "NaturalCubicSpline")
    cs = CubicSpline(xa, ya, bc_type="natural")
    coef = cs.c  # (4, n-1): t^3, t^2, t, 1
    b = np.append(coef[2], cs(xa[-1], 1))
    c = np.append(coef[1], 0.0)
    d = np.append(coef[0], 0.0)
    return PiecewiseCubic(tuple(xa), tuple(ya), "NaturalCubicSpline", b, c, d)


def piecewise_linear(x: ArrayLike, y: ArrayLike) -> PiecewiseCubic:
    """OpenSim ``PiecewiseLinearFunction``."""
    xa, ya = _check_knots(x, y, "PiecewiseLinearFunction")
    slopes = np.diff(ya) / np.diff(xa)
    b = np.append(slopes, slopes[-1])
    z = np.zeros(xa.size)
    return PiecewiseCubic(tuple(xa), tuple(ya), "PiecewiseLinear", b, z, z.copy())


def from_dict(d: dict[str, object]) -> Function:
    """Inverse of ``Function.to_dict`` (used by the muscle-set file)."""
    kind = d.get("type")
    if kind == "Constant":
        return Constant(float(d["value"]))  # type: ignore[arg-type]
    if kind == "Linear":
        return Linear(float(d["a"]), float(d["b"]))  # type: ignore[arg-type]
    if kind == "Polynomial":
        return Polynomial(tuple(float(v) for v in d["coefficients"]))  # type: ignore[attr-defined]
    if kind == "Multiplier":
        return Multiplier(float(d["scale"]), from_dict(d["inner"]))  # type: ignore[arg-type]
    if kind == "SimmSpline":
        return simm_spline(d["x"], d["y"])  # type: ignore[arg-type]
    if kind == "NaturalCubicSpline":
        return natural_cubic_spline(d["x"], d["y"])  # type: ignore[arg-type]
    if kind == "PiecewiseLinear":
        return piecewise_linear(d["x"], d["y"])  # type: ignore[arg-type]
    raise ModelFileError(
        f"unknown function type {kind!r}; known: Constant, Linear, Polynomial, Multiplier, "
        "SimmSpline, NaturalCubicSpline, PiecewiseLinear"
    )


def as_piecewise_cubic(f: Function) -> PiecewiseCubic | None:
    """``f`` as an equal :class:`PiecewiseCubic` where one exists exactly (everywhere, the
    linear extension outside the knots included), else ``None``: a piecewise cubic itself; a
    :class:`Multiplier` of one (the coefficients scaled: scaled subject models); a
    :class:`Linear` or :class:`Constant` (two knots, no curvature); a :class:`Polynomial` of
    degree at most 1. The compiled muscle geometry (:mod:`online.geometry`) takes these.

    Parameters
    ----------
    f : a function of this module.

    Returns
    -------
    :class:`PiecewiseCubic` or ``None``.
    """
    if isinstance(f, PiecewiseCubic):
        return f
    if isinstance(f, Multiplier):
        inner = as_piecewise_cubic(f.inner)
        if inner is None:
            return None
        s = float(f.scale)
        return PiecewiseCubic(inner.x, tuple(s * v for v in inner.y), inner.kind,
                              s * inner.b, s * inner.c, s * inner.d)
    if isinstance(f, Polynomial):
        co = np.trim_zeros(np.asarray(f.coefficients, dtype=float), "f")
        if co.size > 2:
            return None
        a, b0 = (0.0, float(co[0])) if co.size == 1 else (
            (float(co[0]), float(co[1])) if co.size == 2 else (0.0, 0.0))
        return as_piecewise_cubic(Linear(a, b0))
    if isinstance(f, (Linear, Constant)):
        a, b0 = (f.a, f.b) if isinstance(f, Linear) else (0.0, f.c)
        return PiecewiseCubic((-1.0, 1.0), (b0 - a, b0 + a), "PiecewiseLinear",
                              np.array([a, a]), np.zeros(2), np.zeros(2))
    return None
