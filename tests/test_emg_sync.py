"""An EMG out of sync with the kinematics and loads (ux9 12: a 0.2-0.5 s offset was accepted
silently by the calibration and the estimate): limb.emgmodel.emg_timing finds the lead at which
the envelopes explain the joint torques, and a lead outside the physiological range is warned
about."""

import dataclasses
from importlib import resources

import numpy as np
import pytest

from limb.conventions import EMG_LEAD_RANGE_S
from limb.emgmodel import EmgModel, emg_timing, emg_timing_note
from limb.io.loads import select_foot_loads
from limb.io.storage import read_table

WALK = resources.files("limb") / "data" / "ceinmsrt_subj06" / "walk36"


@pytest.fixture(scope="module")
def walk36(limb_model):  # type: ignore[no-untyped-def]
    emg, kin = read_table(WALK / "emgFilt.sto"), read_table(WALK / "ik.sto")
    loads, _ = select_foot_loads(WALK / "XLD.mot", None, "calcn_r")
    return emg, kin, loads, EmgModel.default(limb_model.muscles, emg.labels)


def _timing(limb_model, walk36, shift, gap=False):  # type: ignore[no-untyped-def]
    from offline_tables.emg_calibration import calibration_timing, trial_data

    emg, kin, loads, m0 = walk36
    e = dataclasses.replace(emg, time=emg.time + shift)
    if gap:  # 0.3 s of the window's EMG lost (NaN): its samples are dropped, leaving a gap
        data = e.data.copy()
        data[(e.time > 21.0) & (e.time < 21.3)] = np.nan
        e = dataclasses.replace(e, data=data)
    data = trial_data(m0, limb_model, e, kin, loads, window=(19.0, 24.0))
    assert not gap or data.dropped > 20
    return calibration_timing(data, m0.channel_of)


def test_walk36_envelopes_lead_its_torques_physiologically(limb_model, walk36) -> None:  # type: ignore[no-untyped-def]  # noqa: E501
    tm = _timing(limb_model, walk36, 0.0)
    assert tm is not None
    assert 0.08 <= tm.best <= 0.16 and EMG_LEAD_RANGE_S[0] <= tm.best <= EMG_LEAD_RANGE_S[1]
    assert tm.r2_at(tm.best) > 0.7 and tm.r2_at(tm.best) - tm.r2_at(0.0) > 0.2
    assert emg_timing_note(tm) is None
    gapped = _timing(limb_model, walk36, 0.0, gap=True)  # the leads on the window's time grid
    assert gapped is not None and abs(gapped.best - tm.best) <= 0.02
    assert emg_timing_note(gapped) is None


@pytest.mark.parametrize("shift,gap", [(0.3, False), (-0.3, False), (0.3, True)])
def test_a_shifted_emg_is_warned_about_with_the_shift_to_apply(limb_model, walk36,  # type: ignore[no-untyped-def]  # noqa: E501
                                                                shift, gap) -> None:
    tm = _timing(limb_model, walk36, shift, gap)
    assert tm is not None and abs(tm.best - (0.12 - shift)) <= 0.04
    note = emg_timing_note(tm, "emg.sto")
    assert note is not None and note.startswith(
        "warning: emg.sto looks out of sync with the kinematics and loads: its envelopes "
        f"explain the joint torques best when they {'lag' if shift > 0 else 'lead'} them by ")
    said = float(note.split("shifting the EMG's time by about ")[1].split(" s")[0])
    assert abs(said + shift) <= 0.06  # the shift that undoes it


def test_no_timing_verdict_when_the_envelopes_explain_little() -> None:
    """Envelopes unrelated to the torques (noise) explain little at any lead: no warning."""
    rng = np.random.default_rng(0)
    T = 600
    E = np.abs(rng.normal(size=(T, 2)))
    arms = np.tile([[0.05], [-0.04]], (T, 1, 1))
    tau = np.sin(np.linspace(0, 12, T))[:, None] * 40.0
    tm = emg_timing(100.0, E, np.arange(T), arms, tau, (0, 1))
    assert tm is not None and tm.r2_at(tm.best) < 0.3
    assert emg_timing_note(tm) is None
    assert emg_timing(100.0, E[:20], np.arange(20), arms[:20], tau[:20], (0, 1)) is None


def test_estimate_trial_warns_of_a_shifted_emg(limb_model, walk36) -> None:  # type: ignore[no-untyped-def]  # noqa: E501
    from offline_tables.emg_calibration import calibrate, trial_data
    from online.trial import estimate_trial

    emg, kin, loads, m0 = walk36
    res = calibrate(m0, trial_data(m0, limb_model, emg, kin, loads, window=(19.0, 24.0)),
                    max_evaluations=300)
    good = estimate_trial(kin, loads, solver="dual", emg=emg, emg_model=res.model)
    assert not [n for n in good.notes if "out of sync" in n]
    bad = estimate_trial(kin, loads, solver="dual",
                         emg=dataclasses.replace(emg, time=emg.time + 0.3),
                         emg_model=res.model)
    assert [n for n in bad.notes if "looks out of sync with the kinematics" in n]
