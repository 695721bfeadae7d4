"""The 2022 paper's validation analyses on limb's bundled data (section 2.5, Tables 3-5).

    python examples/paper_validation.py [--table] [--cutoff-hz 3] [--degree 2]

1. fDOF R^2 of every coordinate on knee flexion per load condition of the synthetic squat
   (``limb/data/squat/``, 0/6/12 kg), median (IQR) over the measurements.
2. Table 3: FDM vs SGM and vs the purely geometric model, knee generalized force, ICC(A,1) and
   SEM % of range per trial (``online.trial.fdm_vs_sgm``), median (IQR) over the trials: on
   the closed-chain squat of the paper's protocol (``squat_closed_<L>kg``, the foot on a force
   plate), then on the robot leg press (``squat_<L>kg``, the foot moved by the robot).
3. Table 4: Spearman's rho between EMG and the vasti forces, per cycle and phase (knee flexing /
   extending), mean (SD): on the synthetic squat with a **synthetic** EMG (first-order low-pass
   + delay + multiplicative noise of the model's own activation), and on the real CEINMS-RT
   walk36 trial (``limb/data/ceinmsrt_subj06/walk36_knee/``, 19-39 s: measured vasti EMG vs
   the floating-base estimate).
4. Table 5: force-EMG calibration curves fitted on L0 and L2 of the synthetic squat, L1 forces
   predicted from its synthetic EMG alone, ICC(A,1) median (p25) and SEM % median (p75) per
   cycle.

``--table`` uses the default coefficient table (``offline_tables.cache.default_table()``, built on
first use and cached) for the squat forces; the default is direct computation.
"""

from __future__ import annotations

import argparse
import math
from importlib import resources
from pathlib import Path

import numpy as np

from limb.app.validation import (
    PHASES,
    VASTI,
    MuscleTrial,
    calibration_table,
    fdof_r2,
    mean_sd,
    model_agreement_summary,
    spearman_table,
    squat_trial,
    walk_trial,
)
from limb.io.loads import loads_from_columns
from limb.io.storage import read_storage
from limb.squat import LOADS_KG
from limb.trial import trial_coordinates
from online.trial import fdm_vs_sgm

DATA = Path(str(resources.files("limb"))) / "data"
SQUAT = DATA / "squat"
WALK = DATA / "ceinmsrt_subj06" / "walk36_knee"
SHORT = {"vas_lat_r": "VL", "vas_med_r": "VM"}


def _squat_files(load: float, kind: str = "") -> tuple[Path, Path]:
    tag = f"{kind}{load:g}kg"
    return SQUAT / f"squat_{tag}_ik.mot", SQUAT / f"squat_{tag}_loads.mot"


def _spearman_rows(label: str, trials: list[MuscleTrial]) -> None:
    tab = spearman_table(trials)
    for m in VASTI:
        cells = []
        for p in PHASES:
            recs = tab[(m, p)]
            undefined = sum(1 for r in recs if not math.isfinite(r.value))
            s = mean_sd([r.value for r in recs])
            cells.append(f"{s.mean:6.3f} ({s.sd:5.3f}) n={s.n:<3d}"
                         + (f" [{undefined} undef]" if undefined else ""))
        print(f"  {label:38s} {SHORT[m]:3s} " + "   ".join(cells))


def _noise_free_check(cutoff_hz: float) -> None:
    """Table 3 on the L0 squats regenerated without measurement noise, drift and force noise:
    what is left of FDM - SGM is the inertia of the motion itself."""
    from limb.io.coordinates import coordinates_to_opensim
    from limb.io.loads import FootLoads
    from limb.io.storage import Storage
    from limb.model import FLOATING_COORDINATES
    from limb.squat import closed_chain_squat, synthetic_squat

    for squat, make in (("closed-chain squat", closed_chain_squat),
                        ("leg press", synthetic_squat)):
        for label, kw in (("noise-free", {"noise_deg": 0.0, "force_noise_n": 0.0}),
                          ("noise- and drift-free", {"noise_deg": 0.0, "force_noise_n": 0.0,
                                                     "drift_deg": 0.0})):
            tr = make(0.0, seed=0, **kw)  # type: ignore[operator]
            labels, deg = coordinates_to_opensim(tr.q)
            if tr.pelvis is not None:
                labels = FLOATING_COORDINATES + labels
                deg = np.hstack([np.degrees(tr.pelvis[:, :3]), tr.pelvis[:, 3:], deg])
            kin = Storage("squat", labels, tr.time, deg, True, {})
            r = fdm_vs_sgm(kin, FootLoads(tr.time, tr.force, tr.point, tr.moment, "calcn_r"),
                           cutoff_hz=cutoff_hz)
            d = r.fdm - r.sgm
            print(f"  check, {squat} L0 {label}: SGM ICC {r.sgm_agreement.icc:.6f} SEM "
                  f"{r.sgm_agreement.sem_percent:.3f} %, FDM - SGM (inertia) SD {d.std():.3f} "
                  f"N m, max |.| {abs(d).max():.3f} N m")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--table", action="store_true", help="squat forces from the default table")
    ap.add_argument("--cutoff-hz", type=float, default=3.0,
                    help="Table 3 low-pass of the squat coordinates [Hz]")
    ap.add_argument("--degree", type=int, default=2, help="calibration polynomial degree")
    ap.add_argument("--noise-free-check", action="store_true",
                    help="Table 3 also on the L0 squat without noise and drift")
    args = ap.parse_args()
    table = None
    if args.table:
        from limb.model import LimbModel
        from offline_tables.cache import load_default_table

        table = load_default_table(LimbModel()).value

    # ---------------------------------------------------------------- 1. fDOF R^2
    from limb.conventions import COORDINATES

    kins = {f"L{i} ({load:g} kg)": read_storage(_squat_files(load)[0])
            for i, load in enumerate(LOADS_KG)}
    fd = fdof_r2({c: trial_coordinates(st, COORDINATES) for c, st in kins.items()})
    print("1. fDOF: R^2 [%] of each coordinate on knee flexion (natural cubic spline, 5 knots),"
          " synthetic squat")
    print(f"  {'coordinate':22s}" + "".join(f"{c:>14s}" for c in fd.conditions))
    for j, c in enumerate(fd.coordinates):
        if c == "knee_flexion":
            continue
        print(f"  {c:22s}" + "".join(f"{100 * fd.r2[i, j]:14.2f}"
                                     for i in range(len(fd.conditions))))
    for label, coords in (("all 5 coordinates", None),
                          ("paper's 5-DOF limb (no subtalar)",
                           ["hip_flexion", "hip_adduction", "hip_rotation",
                            "ankle_dorsiflexion"])):
        s = fd.summary(coords)
        print(f"  median (IQR) over {s.n} measurements, {label}: {100 * s.median:.1f} % "
              f"({100 * s.iqr:.1f}; p25 {100 * s.p25:.1f} %)")
    print("  pooled over the 5 coordinates (1 - sum SS_res / sum SS_tot) per condition: "
          + ", ".join(f"{100 * v:.2f} %" for v in fd.pooled))
    print("  paper: median 99.2 %, lower quartile 98.5 % (45 measurements)\n")

    # ---------------------------------------------------------------- 2. Table 3
    print(f"2. Table 3: FDM vs SGM and purely geometric model (PGM), knee generalized force, "
          f"coordinates low-passed at {args.cutoff_hz:g} Hz; ICC(A,1), SEM = SD sqrt(1 - ICC) "
          f"% of the pooled range")
    for kind, title in (("closed_", "closed-chain squat (the paper's protocol: foot on a "
                                    "force plate)"),
                        ("", "robot leg press (pelvis fixed, the robot moves the foot)")):
        print(f"  {title}")
        sgm, pgm = [], []
        for i, load in enumerate(LOADS_KG):
            kin_p, loads_p = _squat_files(load, kind)
            r = fdm_vs_sgm(read_storage(kin_p), loads_from_columns(read_storage(loads_p)),
                           cutoff_hz=args.cutoff_hz)
            sgm.append(r.sgm_agreement)
            pgm.append(r.pgm_agreement)
            print(f"    L{i} ({load:4.1f} kg)  SGM ICC {r.sgm_agreement.icc:.6f} SEM "
                  f"{r.sgm_agreement.sem_percent:.3f} %   PGM ICC {r.pgm_agreement.icc:.5f} "
                  f"SEM {r.pgm_agreement.sem_percent:.3f} %   (range "
                  f"{r.sgm_agreement.value_range:.1f} N m, n = {r.sgm_agreement.n})")
        for label, ags, paper in (("SGM", sgm, "1.000 (0.000)   0.042 (0.016)"),
                                  ("PGM", pgm, "0.999 (0.001)   0.957 (0.386)")):
            ic, se = model_agreement_summary(ags)
            print(f"    {label}: ICC median (IQR) {ic.median:.4f} ({ic.iqr:.4f}), SEM % median "
                  f"(IQR) {se.median:.3f} ({se.iqr:.3f}), n = {ic.n} trials   [paper: {paper}]")
    if args.noise_free_check:
        _noise_free_check(args.cutoff_hz)
    print()

    # ---------------------------------------------------------------- 3. Table 4
    squats = []
    for i, load in enumerate(LOADS_KG):
        kin_p, loads_p = _squat_files(load)
        squats.append(squat_trial(read_storage(kin_p), loads_from_columns(read_storage(loads_p)),
                                  name=f"L{i}", table=table, emg_seed=10 * i))
    print("3. Table 4: Spearman rho EMG vs vasti force, mean (SD) over cycles x trials")
    print(f"  {'data':38s} {'':3s} {'extension':>22s}   {'flexion':>22s}")
    _spearman_rows("squat, SYNTHETIC EMG, SGM closed form", squats)
    ik = read_storage(WALK / "ik.sto")
    grf = loads_from_columns(read_storage(WALK / "XLD.mot"))
    emg = read_storage(WALK / "emgFilt.sto")
    for solver, dynamic, delay in (("qp", False, 0.0), ("closed-form", False, 0.0),
                                   ("qp", True, 0.0), ("qp", False, 0.1)):
        w = walk_trial(ik, grf, emg, solver=solver, dynamic=dynamic, emg_delay_s=delay)
        label = (f"walk36 real EMG, {'FDM' if dynamic else 'SGM'} {solver}"
                 + (f", EMG +{delay:g} s" if delay else ""))
        _spearman_rows(label, [w])
    print(f"  walk36: {w.bounds.size - 1} gait cycles (19-39 s), phases pooled within a cycle")
    from limb.stats import spearman_rho

    for solver in ("qp", "closed-form"):
        cells = []
        for delay in (0.0, 0.05, 0.1, 0.15):
            w = walk_trial(ik, grf, emg, solver=solver, emg_delay_s=delay)
            # flagged samples (e.g. swing-phase loads far from the foot) have NaN forces
            ok = np.isfinite(w.emg["vas_lat_r"]) & np.isfinite(w.emg["vas_med_r"])
            for m in VASTI:
                ok &= np.isfinite(w.forces[m])
            rho = [spearman_rho(w.emg[m][ok], w.forces[m][ok]) for m in VASTI]
            cells.append(f"+{delay:g} s: VL {rho[0]:.2f} VM {rho[1]:.2f}")
        zero = float(np.mean(w.forces["vas_lat_r"] <= 1e-6))
        print(f"  walk36 whole-trial rho (all samples), SGM {solver:11s} " + "; ".join(cells)
              + f"  (VL force <= 0 in {100 * zero:.0f} % of samples)")
    print("  paper (squat, measured EMG): VL 0.947 (0.038) / 0.931 (0.068), "
          "VM 0.957 (0.032) / 0.959 (0.019)\n")

    # ---------------------------------------------------------------- 4. Table 5
    print(f"4. Table 5: force-EMG calibration (polynomial degree {args.degree}, per phase) "
          f"on L0 + L2, L1 predicted from its SYNTHETIC EMG; per cycle")
    cal = calibration_table([squats[0], squats[2]], squats[1], degree=args.degree)
    for m in VASTI:
        for p in PHASES:
            c = cal[(m, p)]
            print(f"  {SHORT[m]} ({p:9s}) ICC median (p25) {c.icc.median:.3f} ({c.icc.p25:.3f})"
                  f"   SEM % median (p75) {c.sem_percent.median:.2f} ({c.sem_percent.p75:.2f})"
                  f"   n = {c.icc.n} cycles")
    print("  paper: ICC 0.966-0.974 (p25 0.909-0.958), SEM 5.5-5.6 % (p75 5.7-7.8 %)")
    for n in squats[0].notes:
        print(f"  note: {n}")


if __name__ == "__main__":
    main()
