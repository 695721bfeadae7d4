"""EMG-informed estimation: the EMG-driven Hill model of every muscle with a channel
(:mod:`limb.emgmodel`), its calibration (:mod:`offline_tables.emg_calibration`), the hybrid and
assisted modes in the compiled tick, the batch and the Session (:mod:`online.emg`)."""

from __future__ import annotations

import re

import numpy as np
import pytest
from conftest import FIXTURES

from limb.emgmodel import EmgModel, load_emg_model
from limb.errors import InputError
from limb.io.loads import select_foot_loads
from limb.io.storage import read_storage, read_table
from limb.model import LimbModel
from limb.trial import prepare_trial
from online.emg import EmgArrays, emg_step
from online.objective import Objective
from online.session import Session

W36 = FIXTURES.parents[1] / "limb" / "data" / "ceinmsrt_subj06" / "walk36"
OB = Objective("activation", 2.0, physiology=True, min_activation=0.01)


@pytest.fixture(scope="module")
def walk():  # type: ignore[no-untyped-def]
    emg = read_table(W36 / "emgFilt.sto")
    kin = read_table(W36 / "ik.sto").slice_time(19.0, 23.0)
    loads, _ = select_foot_loads(W36 / "XLD.mot", None, "calcn_r")
    leg = LimbModel()
    prep = prepare_trial(kin, loads, leg, dynamic=True)
    model = EmgModel.default(leg.muscles, emg.labels)
    E = np.column_stack([np.interp(prep.time, emg.time, emg.column(c))
                         for c in model.channels])
    return leg, prep, model, E, emg, kin, loads


def test_default_map_drives_twelve_lines_from_nine_channels(walk) -> None:  # type: ignore[no-untyped-def]
    leg, _, model, E, *_ = walk
    assert len(model.channels) == 9 and len(model.muscles) == 12
    j = model.channels.index("vas_med_r")
    assert {model.muscles[k] for k, c in enumerate(model.channel_of) if c == j} == {
        "vas_med_r", "vas_int_r"}
    a = model.activations(E, 100.0)
    assert a.shape == (E.shape[0], 12) and a.min() >= 0.0 and a.max() <= 1.0


def test_streaming_activation_equals_the_record(walk) -> None:  # type: ignore[no-untyped-def]
    """The compiled per-tick recursion (ring buffer, two poles, shape, gains) gives the
    record's activations (:meth:`EmgModel.activations`) sample by sample."""
    leg, _, model, E, *_ = walk
    model = model.with_parameters(np.linspace(0.5, 3.0, 12), model.activation.__class__(
        delay=0.05, alpha=0.3, beta1=-0.9, beta2=0.2, shape_factor=-1.2),
        model.optimal_fiber_length, model.tendon_slack_length)
    ref = model.activations(E, 100.0)
    ea = EmgArrays.build(model, leg.muscles.names, 100.0, "hybrid", 1.0, 0.25, 0.01)
    got = np.empty_like(ref)
    for i in range(E.shape[0]):
        ea.emg_in[:] = E[i]
        emg_step(ea.emg_in, ea.em, ea.ea, ea.eh, ea.es, ea.et)
        got[i] = ea.et
    assert np.abs(got - ref).max() < 1e-12


@pytest.mark.parametrize("mode", ["hybrid", "assisted"])
def test_streaming_session_equals_the_trial_batch(walk, mode) -> None:  # type: ignore[no-untyped-def]  # noqa: E501
    """Session.tick with the envelope per tick (one compiled call: activation dynamics,
    targets, the dual QP) equals Session.run over the trial (targets computed beforehand)."""
    from dataclasses import replace

    leg, prep, model, E, *_ = walk
    prep = replace(prep, V=None)  # the tau_full sample carries no speeds: force-length only
    kw = {"emg_model": model, "emg_mode": mode, "emg_weight": 2.0, "rate_hz": 100.0}
    batch = Session(leg, None, solver="dual", objective=OB, **kw).run(prep, emg=E)
    s = Session(leg, None, solver="dual", objective=OB, **kw)
    smp = s.sample("tau_full")
    assert smp.emg is not None
    worst = 0.0
    for i in range(prep.time.size):
        smp.q[:] = prep.Q[i]
        smp.tau_full[:] = prep.tau_full[i]
        smp.emg[:] = E[i]
        r = s.tick(smp)
        assert r.emg_activations.shape == (12,)
        worst = max(worst, float(np.nanmax(np.abs(r.step.forces - batch.forces[i]))))
    # the batch's chunks start their warm starts cold: equal to the dual's tolerance
    assert worst < 1e-5 * np.nanmax(batch.forces)
    s2 = Session(leg, None, solver="dual", objective=OB, **kw)
    ref = s2.run(prep.rows(np.arange(prep.time.size)), emg=E)
    assert np.allclose(ref.forces, batch.forces, equal_nan=True)


def test_hybrid_weight_zero_is_the_plain_solve_and_a_large_weight_tracks_the_emg(walk):  # type: ignore[no-untyped-def]  # noqa: E501
    leg, prep, model, E, *_ = walk
    plain = Session(leg, None, solver="dual", objective=OB).run(prep)
    w0 = Session(leg, None, solver="dual", objective=OB, emg_model=model,
                 emg_weight=0.0).run(prep, emg=E)
    ok = np.isfinite(plain.forces).all(axis=1)
    assert np.allclose(plain.forces[ok], w0.forces[ok], atol=1e-6)
    t = model.activations(E, 100.0)
    idx = [leg.muscles.index(n) for n in model.muscles]
    dist = []
    for w in (0.1, 10.0, 1000.0):
        r = Session(leg, None, solver="dual", objective=OB, emg_model=model,
                    emg_weight=w).run(prep, emg=E)
        assert not np.any(r.flags & 16)
        dist.append(float(np.nanmean(np.abs(r.activations[:, idx] - t))))
    assert dist[0] > dist[1] > dist[2]


def test_dual_with_targets_equals_proxsuite_and_daqp(walk) -> None:  # type: ignore[no-untyped-def]
    """The dual's shifted minimiser (weights, linear term, bounds) against the reference QP
    solvers on the same EMG-informed problems."""
    leg, prep, model, E, *_ = walk
    rows = prep.rows(np.arange(0, prep.time.size, 20))
    Er = E[::20]
    for mode in ("hybrid", "assisted"):
        d = Session(leg, None, solver="dual", objective=OB, emg_model=model,
                    emg_mode=mode, emg_weight=3.0).run(rows, emg=Er)
        for ref in ("qp", "daqp"):
            r = Session(leg, None, solver=ref, objective=OB, emg_model=model,
                        emg_mode=mode, emg_weight=3.0).run(rows, emg=Er)
            good = (d.flags & 8) == 0
            assert good.sum() > 5
            assert np.abs(d.activations[good] - r.activations[good]).max() < 1e-5, (mode, ref)


def test_assisted_bounds_hold_where_feasible(walk) -> None:  # type: ignore[no-untyped-def]
    leg, prep, model, E, *_ = walk
    band = 0.5
    big = model.with_parameters(np.full(12, 4.0), model.activation,
                                model.optimal_fiber_length, model.tendon_slack_length)
    r = Session(leg, None, solver="dual", objective=OB, emg_model=big, emg_mode="assisted",
                emg_band=band).run(prep, emg=E)
    t = big.activations(E, 100.0)
    idx = [leg.muscles.index(n) for n in big.muscles]
    ok = (r.flags & 8) == 0
    assert ok.sum() > 10
    a = r.activations[ok][:, idx]
    lo = np.maximum(0.01, (1 - band) * t[ok])
    hi = np.minimum(1.0, (1 + band) * t[ok])
    assert np.all(a >= lo - 1e-9) and np.all(a <= np.maximum(hi, lo) + 1e-9)


def test_calibration_fits_the_window_and_round_trips(walk, tmp_path) -> None:  # type: ignore[no-untyped-def]  # noqa: E501
    from offline_tables.emg_calibration import calibrate, predict_torques, trial_data

    leg, _, model, _, emg, kin, loads = walk
    data = trial_data(model, leg, emg, kin, loads, window=(19.5, 22.5))
    res = calibrate(model, data, max_evaluations=600)
    for n in data.coordinates:
        assert res.rmse[n] <= res.rmse_start[n] + 1e-9
    assert res.rmse["ankle_dorsiflexion"] < 0.7 * res.rmse_start["ankle_dorsiflexion"]
    m = res.model
    g = np.asarray(m.gains)
    assert np.all((g >= 0.1 - 1e-9) & (g <= 10 + 1e-9))
    assert 0.01 <= m.activation.delay <= 0.1
    r0 = np.asarray(m.optimal_fiber_length) / np.asarray(model.optimal_fiber_length)
    rs = np.asarray(m.tendon_slack_length) / np.asarray(model.tendon_slack_length)
    assert np.all((r0 > 0.85 - 1e-9) & (r0 < 1.15 + 1e-9))
    assert np.all((rs > 0.95 - 1e-9) & (rs < 1.05 + 1e-9))
    p = tmp_path / "emg_model.json"
    m.save(p)
    back = load_emg_model(p)
    assert back == m or back.to_meta() == m.to_meta()
    # the open-loop prediction with the saved model is the fit's
    d2 = trial_data(back, leg, emg, kin, loads, window=(19.5, 22.5))
    tau = predict_torques(back, d2)
    j = d2.coordinates.index("ankle_dorsiflexion")
    rm = float(np.sqrt(np.mean((tau[:, j] - d2.torques[:, j]) ** 2)))
    assert rm == pytest.approx(res.rmse["ankle_dorsiflexion"], rel=1e-6)
    # the prior's weight is saved, and a heavy prior holds the gains nearer their centre
    # (g = 1) than no prior does
    free = calibrate(model, data, max_evaluations=600, kappa=0.0)
    tight = calibrate(model, data, max_evaluations=600, kappa=1e4)
    assert free.model.info["kappa"] == 0.0 and m.info["kappa"] == 0.01  # type: ignore[index]
    spread = [float(np.mean(np.abs(np.log(np.asarray(r.model.gains))))) for r in (tight, free)]
    assert spread[0] < 0.5 * spread[1], spread
    with pytest.raises(InputError, match="kappa -1"):
        calibrate(model, data, kappa=-1.0)


def test_cli_calibrate_then_estimate(tmp_path, capsys) -> None:  # type: ignore[no-untyped-def]
    from limb.cli import main

    out = tmp_path / "emg_model.json"
    args = ["--emg", str(W36 / "emgFilt.sto"), "--kinematics", str(W36 / "ik.sto"),
            "--external-loads", str(W36 / "XLD.mot")]
    assert main(["emg", "calibrate", *args, "--window", "19:21", "--evaluations", "200",
                 "-o", str(out)]) == 0
    text = capsys.readouterr().out
    assert "ankle_dorsiflexion: RMSE" in text and "12 muscle lines" in text
    # the fit judged outside its window too (ux9: a 0.2 s window printed a better fit than a
    # good one and predicted the rest at 28-33 N m)
    assert re.search(r"ankle_dorsiflexion: RMSE \d+\.\d N m \(uncalibrated \d+\.\d; held out "
                     r"\d+\.\d\)", text), text
    assert "held out: the trial's 21-51 s outside the window, open loop" in text
    assert "runs past the kinematics" not in text
    # an absolute scale beside the RMSE (ux18 11): the window's torque variance explained
    m = re.search(r"ankle_dorsiflexion: RMSE (\d+\.\d) N m \(.*\), R\^2 (-?\d\.\d\d) of its "
                  r"(\d+\.\d) N m SD", text)
    assert m, text
    rmse, r2, sd = (float(x) for x in m.groups())
    assert 0.5 < r2 < 1.0 and r2 == pytest.approx(1.0 - (rmse / sd) ** 2, abs=0.02)
    info = load_emg_model(out).info or {}
    assert set(info["emg_p95"]) == set(load_emg_model(out).channels)
    assert info["limb_model"]["urdf_sha256"] == LimbModel().urdf_sha256
    kin = tmp_path / "k.sto"
    from limb.io.storage import write_storage

    full = read_table(W36 / "ik.sto").slice_time(19.0, 21.0)
    write_storage(kin, full.labels, full.time, full.data, in_degrees=full.in_degrees)
    res = tmp_path / "f.sto"
    assert main(["estimate", "--kinematics", str(kin), "--external-loads",
                 str(W36 / "XLD.mot"), "--emg", str(W36 / "emgFilt.sto"), "--emg-model",
                 str(out), "--mode", "hybrid", "--emg-weight", "2", "--dynamic", "-o",
                 str(res)]) == 0
    st = read_storage(res)
    assert st.has("soleus_r_emg_activation") and st.has("vas_int_r_emg_activation")
    assert any("EMG-informed (hybrid)" in c for c in st.comments)
    rc = main(["estimate", "--kinematics", str(kin), "--emg", str(W36 / "emgFilt.sto"),
               "-o", str(res)])
    assert rc == 2 and "--emg and --emg-model together" in capsys.readouterr().err
    rc = main(["estimate", "--kinematics", str(kin), "--external-loads", str(W36 / "XLD.mot"),
               "--emg", str(W36 / "emgFilt.sto"), "--emg-model", str(out), "--solver",
               "closed-form", "-o", str(res)])  # asked for: refused, not silently dual
    assert rc == 2 and capsys.readouterr().err.strip() == (
        "limb: error: --solver closed-form with --emg-model: the EMG-informed modes need a "
        "bounded solver; give --solver dual (the default with --emg-model), qp or daqp")


def test_substituted_envelopes_are_held_and_flagged_in_the_tick_and_the_trial(walk) -> None:  # type: ignore[no-untyped-def]  # noqa: E501
    """NaN envelopes are held, values above 1 saturate, deep negatives clip: the targets stand
    and the sample carries FLAG_EMG, in the streaming tick and over a trial alike; the small
    undershoot of real envelopes (-0.0005) clips unflagged."""
    from dataclasses import replace

    from limb.conventions import FLAG_EMG

    leg, prep, model, E, *_ = walk
    prep = replace(prep, V=None)
    n = 60
    prep = prep.rows(np.arange(n))
    Eb = E[:n].copy()
    Eb[10, 0] = np.nan
    Eb[20, 3] = 1.7
    Eb[30, 5] = -0.4
    Eb[40, 2] = -0.0005
    bad = {10, 20, 30}
    e, rows = model.sanitise(Eb)
    assert set(np.flatnonzero(rows)) == bad
    assert e[10, 0] == Eb[9, 0] and e[20, 3] == 1.0 and e[30, 5] == 0.0 and e[40, 2] == 0.0
    kw = {"emg_model": model, "emg_mode": "hybrid", "emg_weight": 2.0, "rate_hz": 100.0}
    out = Session(leg, None, solver="dual", objective=OB, **kw).run(prep, emg=Eb)
    # each substituted sample flags its row and the rows its delay and the activation
    # dynamics' settling carry it to (the flag span), in the trial and the tick alike
    span = model.activation.flag_span(100.0)
    assert span == 14  # (a 4-sample delay, 10 of settling to 1 %, at 100 Hz)
    reached = {r + j for r in bad for j in range(span + 1) if r + j < n}
    assert set(np.flatnonzero(out.flags & FLAG_EMG)) == reached
    assert np.all(np.isfinite(out.forces))
    s = Session(leg, None, solver="dual", objective=OB, **kw)
    smp = s.sample("tau_full")
    assert smp.emg is not None
    got = set()
    for i in range(n):
        smp.q[:] = prep.Q[i]
        smp.tau_full[:] = prep.tau_full[i]
        smp.emg[:] = Eb[i]
        r = s.tick(smp)
        if r.flags & FLAG_EMG:
            got.add(i)
        assert np.all(np.isfinite(r.step.forces))
    assert got == reached


def test_emg_that_starts_after_the_kinematics_is_held_at_zero_and_flagged(walk) -> None:  # type: ignore[no-untyped-def]  # noqa: E501
    """A trial whose EMG record starts 0.5 s after its kinematics (the first sample, run on
    its own to load the kernels, has no envelope at all): those samples get zero envelopes,
    flagged ``emg`` and counted, the rest as with the whole record (it was an IndexError)."""
    from limb.conventions import FLAG_EMG
    from online.trial import estimate_trial

    _, _, model, _, emg, kin, loads = walk
    late = emg.slice_time(19.5, 23.5)
    kw = {"solver": "dual", "emg_model": model, "emg_mode": "hybrid", "emg_weight": 2.0}
    res = estimate_trial(kin, loads, emg=late, **kw)
    flags = res.batch.flags
    early = res.time < late.time[0]
    assert early.sum() >= 40
    assert np.array_equal(flags[early] & FLAG_EMG, np.full(early.sum(), FLAG_EMG))
    # and the rows the zero stand-ins' delay and settling reach (the flag span), no others
    span = model.activation.flag_span(100.0)
    last = int(np.flatnonzero(early)[-1])
    assert np.all(flags[last + 1:last + 1 + span] & FLAG_EMG)
    assert not np.any(flags[last + 1 + span:] & FLAG_EMG)
    assert np.all(np.isfinite(res.batch.forces[flags & ~FLAG_EMG == 0]))
    assert res.emg_activations is not None and np.all(res.emg_activations[early] == 0.0)


def test_an_emg_informed_tick_without_envelopes_is_flagged(walk) -> None:  # type: ignore[no-untyped-def]  # noqa: E501
    """A tick of an EMG-informed session given no EMG: no targets (NaN EMG activations, the
    plain solve), flagged ``emg`` on the compiled tick and the estimator's step alike (it
    was unflagged: a NaN output without a flag)."""
    from limb.conventions import FLAG_EMG
    from online.session import Sample

    leg, prep, model, E, *_ = walk
    kw = {"emg_model": model, "emg_mode": "hybrid", "emg_weight": 2.0, "rate_hz": 100.0}
    s = Session(leg, None, solver="dual", objective=OB, **kw)
    r = s.tick(Sample(prep.Q[5].copy(), tau_full=prep.tau_full[5].copy()))
    assert r.flags & FLAG_EMG and np.all(np.isnan(r.emg_activations))
    assert np.all(np.isfinite(r.step.forces))
    plain = Session(leg, None, solver="dual", objective=OB).tick(
        Sample(prep.Q[5].copy(), tau_full=prep.tau_full[5].copy()))
    assert np.allclose(r.step.forces, plain.step.forces, atol=1e-6)
    own = s.sample("tau_full")
    own.q[:], own.tau_full[:] = prep.Q[5], prep.tau_full[5]
    own.emg[:] = E[5]
    assert not s.tick(own).flags & FLAG_EMG  # with its envelopes: unflagged
    assert s.estimator.step(prep.Q[5], tau_full=prep.tau_full[5]).flags & FLAG_EMG


def test_envelopes_in_volts_are_flagged_and_refused_by_the_calibration(walk) -> None:  # type: ignore[no-untyped-def]  # noqa: E501
    """walk36's envelopes x1e-3 (volts, not normalised): every estimate sample flagged
    ``emg`` with one warning (they moved the knee contact by up to 447 N, unflagged); one
    silent channel is named; a calibration on them, or on negated envelopes, is refused."""
    from dataclasses import replace

    from limb.conventions import FLAG_EMG
    from offline_tables.emg_calibration import check_calibration_emg
    from online.trial import estimate_trial

    _, _, model, E, emg, kin, loads = walk
    volts = replace(emg, data=emg.data * 1e-3)
    kw = {"solver": "dual", "emg_model": model, "emg_mode": "hybrid"}
    res = estimate_trial(kin.slice_time(19.0, 20.0), loads, emg=volts, **kw)
    assert np.all(res.batch.flags & FLAG_EMG)
    assert sum(n.startswith("warning: the EMG envelopes peak at") for n in res.notes) == 1
    one = emg.data.copy()
    one[:, emg.labels.index("tib_ant_r")] *= 1e-3
    res = estimate_trial(kin.slice_time(19.0, 20.0), loads, emg=replace(emg, data=one), **kw)
    assert [n for n in res.notes if "tib_ant_r" in n] == [
        "warning: EMG channel tib_ant_r peaks below 0.01 of the maximum over the trial (a "
        "detached electrode?): its muscles' targets are near zero"]
    check_calibration_emg(E, model.channels)  # the real envelopes pass
    with pytest.raises(InputError, match="not normalised"):
        check_calibration_emg(E * 1e-3, model.channels)
    with pytest.raises(InputError, match=r"^EMG channel tib_ant_r is negative in 97 % of the "
                       r"calibration window"):
        check_calibration_emg(-E, model.channels)
    # raw EMG (ux18 10: the envelope times zero-mean noise, calibrated without a word): one
    # channel negative in over a quarter of the window is refused, as the estimate warns
    rng = np.random.default_rng(0)
    raw = E.copy()
    raw[:, 1] *= rng.standard_normal(E.shape[0])
    with pytest.raises(InputError) as e:
        check_calibration_emg(raw, model.channels)
    assert str(e.value).startswith(f"EMG channel {model.channels[1]} is negative in ")
    assert "raw EMG, or a sign flipped?" in str(e.value)
    few = E.copy()
    few[::10, 1] = -0.05  # a filter's undershoot on 10 % of the samples: calibrated
    check_calibration_emg(few, model.channels)


def test_calibration_drops_gaps_and_counts_saturated_envelopes(walk) -> None:  # type: ignore[no-untyped-def]  # noqa: E501
    """A NaN in the calibration window's EMG drops that sample; an envelope above 1 is
    saturated (counted), as the tick does; the clean window reports nothing."""
    from dataclasses import replace

    from offline_tables.emg_calibration import trial_data

    leg, _, model, _, emg, kin, loads = walk
    clean = trial_data(model, leg, emg, kin, loads, window=(19.5, 21.5))
    assert clean.dropped == 0 and clean.substituted == 0
    data = emg.data.copy()
    t = emg.time
    i_nan = int(np.argmin(np.abs(t - 20.0)))
    i_high = int(np.argmin(np.abs(t - 21.0)))
    data[i_nan, 1] = np.nan
    data[i_high, 1 + 2] = 1.5
    bad = trial_data(model, leg, replace(emg, data=data), kin, loads, window=(19.5, 21.5))
    assert bad.dropped >= 1 and bad.substituted >= 1
    assert bad.time.size == clean.time.size - bad.dropped
    assert np.all(np.isfinite(bad.envelope)) and bad.envelope.max() <= 1.0


def test_an_emg_model_of_another_limb_model_is_refused_by_name(walk) -> None:  # type: ignore[no-untyped-def]  # noqa: E501
    from limb.errors import UnknownNameError

    leg, _, model, *_ = walk
    names = tuple(n for n in leg.muscles.names if n != "soleus_r")
    with pytest.raises(UnknownNameError, match="unknown muscle 'soleus_r'"):
        EmgArrays.build(model, names, 100.0, "hybrid", 1.0, 0.25, 0.01)


def test_an_emg_session_ticked_at_another_rate_than_its_own_is_flagged(walk) -> None:  # type: ignore[no-untyped-def]  # noqa: E501
    """A Session built for 100 Hz EMG (its activation dynamics in samples) ticked with
    sample times 1 ms apart: flagged ``emg`` from the third such interval on; at 100 Hz, 20 %
    jitter, or no times (all 0): never."""
    from limb.conventions import FLAG_EMG

    leg, prep, model, E, *_ = walk
    kw = {"emg_model": model, "emg_mode": "hybrid", "emg_weight": 2.0, "rate_hz": 100.0}
    s = Session(leg, None, solver="dual", objective=OB, **kw)
    own = s.sample("tau_full")
    rng = np.random.default_rng(0)
    for dt, expect in ((0.001, [0, 0, 0, 1, 1, 1]), (0.01, [0] * 6), (None, [0] * 6)):
        got = []
        t = 100.0
        for i in range(6):
            own.q[:], own.tau_full[:], own.emg[:] = prep.Q[i], prep.tau_full[i], E[i]
            if i and dt is not None:  # (each interval dt +- 20 %)
                t += dt * (1 + 0.2 * rng.uniform(-1, 1))
            own.time = 0.0 if dt is None else t
            got.append(int(bool(s.tick(own).flags & FLAG_EMG)))
        assert got == expect, (dt, got)
        s.warmup(batch=False)  # (resets the session, its clock included)


@pytest.mark.parametrize("fault", ["frozen", "zeros", "volts", "one_channel_flat"])
def test_an_envelope_that_is_not_a_live_signal_is_flagged_in_the_tick_and_the_record(
        walk, fault) -> None:  # type: ignore[no-untyped-def]
    """A stale stream (the last envelope repeated), a dropout to exact zeros, a channel stuck
    at one level, or envelopes in volts: the tick flagged none of them (ux9: the knee contact
    moved by up to 246 N with 0 of 401 ticks flagged). Now each is flagged from its
    EMG_FROZEN_S-th sample (volts: every sample), by the tick and the record alike."""
    leg, _, model, E, *_ = walk
    X = E.copy()
    n = model.frozen_samples(100.0)
    assert n == 10
    if fault == "frozen":
        X[150:250] = X[150]
    elif fault == "zeros":
        X[150:250] = 0.0
    elif fault == "volts":
        X = X * 1e-4
    else:
        X[:, 0] = 0.02
    _, rec = model.flagged_activations(X, 100.0)
    ea = EmgArrays.build(model, leg.muscles.names, 100.0, "hybrid", 1.0, 0.25, 0.01)
    tick = np.zeros(X.shape[0], dtype=bool)
    for i in range(X.shape[0]):
        ea.emg_in[:] = X[i]
        tick[i] = emg_step(ea.emg_in, ea.em, ea.ea, ea.eh, ea.es, ea.et)
    np.testing.assert_array_equal(tick, rec)
    assert not model.flagged_activations(E, 100.0)[1].any()  # the real walk: none
    span = model.activation.flag_span(100.0)
    if fault in ("frozen", "zeros"):
        np.testing.assert_array_equal(np.flatnonzero(rec), np.arange(150 + n - 1, 250 + span))
    elif fault == "volts":
        assert rec.all()
    else:
        assert rec[n - 1:].all() and not rec[:n - 1].any()


def test_envelopes_on_the_kinematics_refuse_a_wrong_clock_and_warn_of_dead_channels(walk) -> None:  # type: ignore[no-untyped-def]  # noqa: E501
    """ux9: EMG time in ms made every target a constant with no flag; EMG that misses the
    kinematics gave targets of 0; percent envelopes and frozen channels only counted."""
    from limb.emgmodel import envelopes_on

    _, prep, model, _, emg, *_ = walk
    cols = model.channel_columns(emg.labels)
    D = emg.data[:, cols]
    E, notes, raw = envelopes_on(emg.time, D, model.channels, prep.time, "emg.sto")
    assert notes == [] and raw == [] and np.isfinite(E).all()
    with pytest.raises(InputError, match=r"^emg\.sto is sampled every 10 s \(0\.1 Hz\): "
                       r"envelopes come at 20 Hz or more; .*give it in seconds$"):
        envelopes_on(emg.time * 1000.0, D, model.channels, prep.time, "emg.sto")
    with pytest.raises(InputError, match=r"^emg\.sto \(100-160\.96 s\) and the kinematics "
                       r"\(19-23 s\) do not overlap: give both on one clock"):
        envelopes_on(emg.time + 100.0, D, model.channels, prep.time, "emg.sto")
    X = D.copy()
    X[:, 0] *= 100.0  # percent
    i = np.flatnonzero((emg.time > 20.0) & (emg.time < 21.0))
    X[i, 2] = 0.0  # a dropout
    _, notes, _ = envelopes_on(emg.time, X, model.channels, prep.time, "emg.sto")
    assert len(notes) == 2
    assert notes[0].startswith(f"warning: EMG channel {model.channels[0]} (") and \
        "above 1 in over 5 % of the samples" in notes[0] and "percent? divide by 100" in notes[0]
    assert notes[1] == (f"warning: EMG channel {model.channels[2]} ({i.size} samples) holds one "
                        "value for 0.1 s or longer: a frozen stream, a dropout written as "
                        "zeros, a stuck or clipped channel; those samples are flagged emg")
    # raw, rectified EMG at 1 kHz (an envelope times noise): not an envelope
    t1k = np.arange(emg.time[0], emg.time[-1], 1e-3)
    R = np.abs(np.random.default_rng(0).standard_normal((t1k.size, 1))) * np.interp(
        t1k, emg.time, D[:, 1])[:, None]
    _, notes, raw = envelopes_on(t1k, np.hstack([np.column_stack(
        [np.interp(t1k, emg.time, D[:, 0])]), R]), model.channels[:2], prep.time, "emg.sto")
    assert raw == [model.channels[1]]
    assert notes[-1].startswith(f"warning: EMG channel {model.channels[1]} looks raw, not an "
                                "envelope") and notes[-1].endswith("every sample is flagged emg")


@pytest.mark.parametrize("fault", ["short", "percent", "flat"])
def test_a_calibration_window_that_cannot_fit_the_model_is_refused(walk, fault) -> None:  # type: ignore[no-untyped-def]  # noqa: E501
    from dataclasses import replace

    from offline_tables.emg_calibration import trial_data

    leg, _, model, _, emg, kin, loads = walk
    data = emg.data.copy()
    window = (19.5, 21.5)
    if fault == "short":
        window, msg = (19.5, 20.0), (r"^--window 19\.5:20 holds 0\.5 s of the kinematics .*give a "
                                     r"window of at least 1 s \(a gait cycle, stance and swing\)")
    elif fault == "percent":
        data *= 100.0
        msg = r"^EMG channel \w+ is above 1 in \d+ % of the calibration window .*divide by 100"
    else:
        data[:, emg.labels.index(model.channels[0])] = 0.02
        msg = (rf"^EMG channel {model.channels[0]} holds one value \(0\.02\) for 10 samples or "
               r"more in the calibration window: a flat, stuck or clipped channel")
    with pytest.raises(InputError, match=msg):
        trial_data(model, leg, replace(emg, data=data), kin, loads, window=window)


def test_an_emg_model_says_when_its_limb_model_or_envelope_scale_is_not_its_calibrations(walk) -> None:  # type: ignore[no-untyped-def]  # noqa: E501
    """ux9: a model calibrated on subject01 ran on the default limb, and envelopes at 0.3x
    the calibration's (mV for V), without a word."""
    from dataclasses import replace

    from limb.emgmodel import calibration_notes

    leg, _, model, E, *_ = walk
    me = {"folder": "default", "urdf_sha256": leg.urdf_sha256,
          "muscle_set_sha256": leg.muscle_set_sha256}
    p95 = {c: float(np.percentile(E[:, j], 95)) for j, c in enumerate(model.channels)}
    m = replace(model, info={"limb_model": me, "emg_p95": p95})
    assert calibration_notes(m, me, E) == []
    assert calibration_notes(model, me, 0.01 * E) == []  # an older model: nothing recorded
    other = replace(m, info={"limb_model": {**me, "folder": "s01", "urdf_sha256": "x"}})
    assert calibration_notes(other, me, E) == [
        "warning: the EMG model was calibrated on another limb model (s01) than this "
        "estimate's (default): its gains and lengths are that model's; calibrate it on this "
        "one (limb emg calibrate --model ...)"]
    X = E.copy()
    X[:, 1] *= 0.3
    (note,) = calibration_notes(m, me, X)
    assert note.startswith(f"warning: EMG channel {model.channels[1]} x0.3 against the "
                           "calibration window (95th percentiles)")
    assert calibration_notes(m, me, E * 2.0) == []  # within a factor 3: a faster walk


def test_a_window_past_the_trials_end_is_cut_and_said(tmp_path, capsys) -> None:  # type: ignore[no-untyped-def]  # noqa: E501
    """ux18 15: --window 58:65 on walk36 (ending at 60.96 s) calibrated on 58-60.96 s unsaid."""
    from limb.cli import main

    args = ["--emg", str(W36 / "emgFilt.sto"), "--kinematics", str(W36 / "ik.sto"),
            "--external-loads", str(W36 / "XLD.mot")]
    assert main(["emg", "calibrate", *args, "--window", "59:65", "--evaluations", "50",
                 "-o", str(tmp_path / "m.json")]) == 0
    text = capsys.readouterr().out
    assert ("limb emg calibrate: note: --window 59:65 runs past the kinematics (0-60.96 s): "
            "calibrated on 59-60.96 s") in text
