import numpy as np
import pytest
from conftest import FIXTURES, read_csv

from limb import functions as fn
from limb.errors import ModelFileError
from limb.model import default_model_dir
from limb.osim import load_osim


def test_simm_spline_interpolates_knots_and_derivatives_match_finite_differences():
    x = np.array([-2.0, -1.0, -0.3, 0.2, 0.9, 1.5])
    y = np.array([0.1, -0.4, 0.3, 0.25, -0.2, 0.05])
    s = fn.simm_spline(x, y)
    assert np.allclose(s.value(x), y, atol=1e-14)
    xs = np.linspace(-2.5, 2.0, 97)
    h = 1e-6
    assert np.allclose(s.d1(xs), (s.value(xs + h) - s.value(xs - h)) / (2 * h), atol=1e-6)
    inside = xs[(xs > -1.99) & (xs < 1.49)]
    assert np.allclose(s.d2(inside), (s.d1(inside + h) - s.d1(inside - h)) / (2 * h), atol=1e-4)


def test_simm_spline_reproduces_a_cubic_exactly():
    # the FMM end conditions match the third derivative: a cubic is reproduced exactly
    x = np.linspace(-1, 2, 7)
    f = lambda t: 0.3 * t**3 - t**2 + 0.5 * t - 2  # noqa: E731
    s = fn.simm_spline(x, f(x))
    t = np.linspace(-1, 2, 50)
    assert np.allclose(s.value(t), f(t), atol=1e-12)


def test_simm_spline_matches_opensim_knee_translation():
    osim = load_osim(default_model_dir() / "source" / "gait2392_thelen2003muscle.osim")
    axes = {a.name: a for a in osim.joints["knee_r"].axes}
    ref = read_csv(FIXTURES / "opensim" / "knee_tibia_in_femur.csv")
    q = ref["knee_angle_r_rad"]
    assert np.abs(axes["translation1"].function.value(q) - ref["x_m"]).max() < 1e-9
    assert np.abs(axes["translation2"].function.value(q) - ref["y_m"]).max() < 1e-9


def test_linear_extrapolation_and_round_trip():
    s = fn.simm_spline([0.0, 1.0, 2.0], [0.0, 1.0, 0.0])
    assert s.value(3.0) == pytest.approx(s.value(2.0) + s.d1(2.0) * 1.0)
    again = fn.from_dict(s.to_dict())
    assert np.allclose(again.value(np.linspace(-1, 3, 9)), s.value(np.linspace(-1, 3, 9)))
    m = fn.Multiplier(2.0, fn.Linear(3.0, 1.0))
    assert m.value(1.0) == 8.0 and m.d1(1.0) == 6.0 and m.d2(1.0) == 0.0


def test_bad_knots_raise():
    with pytest.raises(ModelFileError, match="must increase strictly"):
        fn.simm_spline([0.0, 0.0, 1.0], [1.0, 2.0, 3.0])
    with pytest.raises(ModelFileError, match="unknown function type 'Bogus'"):
        fn.from_dict({"type": "Bogus"})


def test_as_piecewise_cubic_is_exact_everywhere():
    """Multiplier(SimmSpline), Linear, Constant and a linear Polynomial become equal piecewise
    cubics (inside and outside the knots, values and derivatives); a cubic polynomial does
    not (its linear extension would differ)."""
    import numpy as np

    from limb.functions import (
        Constant,
        Linear,
        Multiplier,
        Polynomial,
        as_piecewise_cubic,
        simm_spline,
    )

    sp = simm_spline([-1.0, 0.0, 0.5, 2.0], [0.1, 0.3, -0.2, 0.4])
    xs = np.linspace(-4.0, 5.0, 181)
    for f in (sp, Multiplier(0.83, sp), Linear(0.3, -0.1), Constant(0.25),
              Polynomial((0.7, 0.2)), Polynomial((0.0, 0.0, 0.5))):
        g = as_piecewise_cubic(f)
        assert g is not None
        assert np.allclose(g.value(xs), f.value(xs), atol=1e-14)
        assert np.allclose(g.d1(xs), f.d1(xs), atol=1e-13)
    assert as_piecewise_cubic(Polynomial((1.0, 0.0, 0.0, 0.2))) is None
    assert as_piecewise_cubic(Multiplier(2.0, Polynomial((1.0, 0.0, 0.0)))) is None
