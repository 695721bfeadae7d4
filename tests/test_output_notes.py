"""What a trial's outputs say of themselves (ux16 3, 4): pushing muscles and a knee contact
above the in vivo peaks are warned about, in the file header, the console and the cohort."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

import numpy as np
import pytest

from limb.cli import main
from limb.conventions import FLAGS, IN_VIVO_KNEE_PEAK_BW, PUSHING_FORCE_N
from limb.io.storage import read_storage
from online.knee import KneeLoads
from online.results import BatchResult
from online.trial import output_notes

SQUAT = Path(str(resources.files("limb"))) / "data" / "squat"
IK = SQUAT / "squat_6kg_ik.mot"
LOADS = SQUAT / "squat_6kg_loads.mot"
NAMES = ("soleus_r", "iliacus_r", "vas_lat_r")


def _batch(forces: np.ndarray, flags: np.ndarray | None = None) -> BatchResult:
    N, m = forces.shape
    b = BatchResult.empty(N, m, 6, NAMES)
    b.forces[:] = forces
    b.flags[:] = 0 if flags is None else flags
    return b


def _loads(bw: np.ndarray, mass: float = 60.0) -> KneeLoads:
    z = np.zeros_like(bw)
    return KneeLoads(bw, z, z, z, mass)


def test_a_pushing_muscle_is_named_with_its_force_time_and_row_count():
    F = np.full((4, 3), 100.0)
    F[1, 1] = -0.5  # above -PUSHING_FORCE_N: not counted
    F[2, 1] = -236.7
    F[3, 0] = -12.0
    t = np.array([0.0, 0.5, 1.25, 2.0])
    assert output_notes(t, _batch(F), None, True) == [
        "warning: muscles push in 2 of 4 rows (a force below -1 N; the most negative "
        "-236.7 N, iliacus_r at t = 1.25 s): the unbounded closed form allows it, a muscle "
        "cannot; those rows count as ok (flag 32 bounds is informational) but their knee "
        "contact balances forces no muscle makes; --solver dual bounds the forces to "
        "[0, F_max]"]
    assert PUSHING_FORCE_N == 1.0


def test_forces_at_or_above_the_pushing_tolerance_and_skipped_rows_say_nothing():
    F = np.full((3, 3), 50.0)
    F[0, 2] = -PUSHING_FORCE_N  # at the tolerance: not below it
    F[1, 0] = -500.0  # a skipped (implausible) row's leftovers
    F[2, 1] = np.nan
    flags = np.array([FLAGS["bounds"], FLAGS["implausible"], FLAGS["nonfinite"]])
    assert output_notes(np.arange(3.0), _batch(F, flags), None, True) == []


def test_a_knee_contact_above_the_in_vivo_peaks_is_warned_about_with_whose_mass():
    F = np.full((3, 3), 50.0)
    t = np.array([0.0, 1.0, 2.0])
    bw = np.array([1.0, IN_VIVO_KNEE_PEAK_BW + 0.5, 2.0])
    given = output_notes(t, _batch(F), _loads(bw), True)
    assert given == [
        f"warning: the knee contact peaks at {IN_VIVO_KNEE_PEAK_BW + 0.5:.2f} BW (t = 1 s; "
        "body weights of 60 kg, the subject's), above the highest average peak instrumented "
        "knees measure (3.46 BW, stair descent; knee bending 2.53, walking 2.61: Kutzner "
        "2010, J Biomech 43:2164): the model's knee and muscle sharing, not the body, may set "
        "it (README, 'Knee loads against in vivo measurements'; python "
        "examples/knee_load_plausibility.py compares solvers, --knee-ligaments and "
        "--tibial-slope)"]
    model = output_notes(t, _batch(F), _loads(bw, 75.16), False)
    assert "body weights of 75.16 kg, the model's; give the subject's with --mass)" in model[0]


def test_a_peak_inside_the_in_vivo_band_or_on_a_skipped_row_says_nothing():
    F = np.full((3, 3), 50.0)
    bw = np.array([2.5, IN_VIVO_KNEE_PEAK_BW, 9.0])
    flags = np.array([0, 0, FLAGS["implausible"]])
    assert output_notes(np.arange(3.0), _batch(F, flags), _loads(bw), True) == []
    nan = np.full(3, np.nan)
    assert output_notes(np.arange(3.0), _batch(F), _loads(nan), True) == []


def test_the_readme_section_the_warning_names_exists():
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    assert "## Knee loads against in vivo measurements" in readme


@pytest.mark.parametrize("solver, says", [
    ("closed-form", "warning: muscles push in 1001 of 1001 rows"),
    ("dual", "warning: the knee contact peaks at 4.93 BW"),
])
def test_limb_estimate_prints_them_and_writes_them_in_the_header(tmp_path, capsys, solver,
                                                                   says):
    out = tmp_path / "f.sto"
    rc = main(["estimate", "--kinematics", str(IK), "--external-loads", str(LOADS),
               "--solver", solver, "--mass", "60", "-o", str(out)])
    text = capsys.readouterr().out
    assert rc == 0
    printed = [ln.strip() for ln in text.splitlines() if ln.strip().startswith("warning: ")]
    assert len(printed) == 1 and printed[0].startswith(says), printed
    # after the flag counts, as the last word before the timing
    lines = text.splitlines()
    flags_at = next(i for i, ln in enumerate(lines) if ln.strip().startswith("flags: "))
    assert lines.index(next(ln for ln in lines if ln.strip() == printed[0])) > flags_at
    st = read_storage(out)
    assert [c for c in st.comments if c.startswith("warning: ")] == printed


def test_how_closely_an_emg_informed_solution_follows_its_targets_is_said():
    """ux18 12: hybrid at the default weight moved the forces by under 7 % whatever the EMG;
    the note gives the activations' RMS gap to the targets and their correlation."""
    from online.trial import emg_follow_note

    N = 100
    T = np.column_stack([np.linspace(0.0, 0.2, N), np.linspace(0.2, 0.0, N)])
    b = _batch(np.zeros((N, 3)))
    b.activations[:] = 0.0
    b.activations[:, 0] = T[:, 0] + 0.08  # soleus_r: offset
    b.activations[:, 2] = T[:, 1] * 0.5 + 0.15  # vas_lat_r: scaled and offset
    gaps = np.sqrt(np.mean((b.activations[:, [0, 2]] - T) ** 2, axis=0))
    note = emg_follow_note(b, ("soleus_r", "vas_lat_r"), T, "assisted", 1.0)
    assert note == (
        f"the EMG-driven muscles' activations follow their targets within RMS "
        f"{np.median(gaps):.3f} (median of 2 muscle lines over 100 rows; the targets' mean "
        f"{T.mean():.3f}; correlation 1.00)")
    loose = emg_follow_note(b, ("soleus_r", "vas_lat_r"), T, "hybrid", 1.0)
    assert loose is not None and loose.endswith(
        ": at --emg-weight 1 the solution follows the EMG loosely; a larger weight follows it "
        "more closely (or --mode assisted)")
    b.activations[:, 2] = T[:, 1]
    b.activations[:, 0] = T[:, 0]
    assert "loosely" not in (emg_follow_note(b, ("soleus_r", "vas_lat_r"), T, "hybrid", 1.0)
                             or "")
    b.flags[:] = FLAGS["nonfinite"]  # nothing computed: nothing to say
    assert emg_follow_note(b, ("soleus_r", "vas_lat_r"), T, "hybrid", 1.0) is None
