"""Tests of limb.ankle.dynamometer: Tecchio 2023 reading and the passive force-length fit."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from limb.ankle.dynamometer import (
    fit_passive_exponential,
    fit_passive_hill,
    passive_moment,
    read_channels,
)
from limb.ankle.geometry import gait2392_geometry
from limb.ankle.params import TABLE1
from limb.ankle.trial import lowpass
from limb.errors import DataFileError

FIX = Path(__file__).parent / "fixtures" / "tecchio2023_ta"
TA = gait2392_geometry(subtalar=False).path("tib_ant_r")


def _passive():
    qs, ms = [], []
    for n in ("Pas_-15", "Pas_25", "Pas_Sho2Long"):
        c = read_channels(FIX / f"{n}.mat")
        qs.append(-np.radians(lowpass(c.values["Angle"], c.rate_hz, 2.0))[::200])
        ms.append(lowpass(c.values["Torque"], c.rate_hz, 2.0)[::200])
    return np.concatenate(qs), np.concatenate(ms)


def test_passive_hill_fit_on_the_holds():
    q, m = _passive()
    muscle = TABLE1.muscle("tib_ant_r")
    fit = fit_passive_hill(q, m, muscle, TA)
    lo, hi = 0.85 * muscle.tendon_slack_length, 1.15 * muscle.tendon_slack_length
    assert lo <= fit.tendon_slack_length <= hi
    assert fit.rmse < 1.0  # N m, on torques of -19..-4 N m
    # the model with the fitted ls reproduces the measurements
    pred = fit.offset + fit.slope * q + passive_moment(q, muscle, TA, fit.tendon_slack_length)
    assert math.sqrt(np.mean((pred - m) ** 2)) == pytest.approx(fit.rmse, rel=1e-6)
    c0, a, k, rmse = fit_passive_exponential(q, m)
    assert k < 0 and rmse < 1.5  # stiffer towards plantarflexion (TA lengthened)


def test_missing_channel_is_named():
    with pytest.raises(DataFileError, match="missing channel 'Force'; channels are: Angle"):
        read_channels(FIX / "Pas_25.mat", ("Force",))
    with pytest.raises(DataFileError, match="not a MATLAB v7.3"):
        read_channels(FIX / "PROVENANCE.md")


def test_torques_in_n_mm_are_refused_by_the_passive_fits():
    """ux18 7: the holds' torques x1000 (N mm) were fitted: ls on its search bound, an offset
    of -12830 "N m"."""
    from limb.errors import InputError

    q, m = _passive()
    peak = float(np.max(np.abs(m))) * 1e3
    msg = (f"passive fit moments reach {peak:.6g} N m, above the 1000 N m a leg's joint can "
           "make: a torque in N mm? divide it by 1000")
    with pytest.raises(InputError) as e:
        fit_passive_hill(q, m * 1e3, TABLE1.muscle("tib_ant_r"), TA)
    assert str(e.value) == msg
    with pytest.raises(InputError) as e:
        fit_passive_exponential(q, m * 1e3)
    assert str(e.value) == msg
