#!/usr/bin/env python3
"""Copy and trim the data that ``limb.ankle`` ships or tests with.

Usage::

    python tools/make_ankle_data.py CEINMS_SUBJ06_DIR OPENSIM_FIXTURE_DIR TECCHIO_DIR

* ``CEINMS_SUBJ06_DIR``: the CEINMS-RT subject-06 folder (``walk36/`` inside). Writes
  ``limb/data/ceinmsrt_subj06/walk36/{emgFilt.sto, ik.sto, id.sto, XLD.mot}`` trimmed to the
  columns the ankle model and the EMG-informed estimate use: the nine EMG channels, the pelvis
  and right-leg coordinates, the right leg's moments, the right foot's ground reaction (every
  row, the time column kept, values as read, printed with ``%.10g``).
* ``OPENSIM_FIXTURE_DIR``: ``tests/fixtures/opensim`` (from ``tools/opensim_reference.py``).
  Writes ``limb/data/gait2392/ankle_muscle_lengths.csv`` (copied) and
  ``subtalar_sweep_lengths.csv`` (the four muscles' columns of
  ``moment_arms_subtalar_inversion.csv``).
* ``TECCHIO_DIR``: the Tecchio et al. 2023 folder (``raw/*.mat`` inside). Copies the trials
  ``Pas_-15, Pas_25, Pas_Sho2Long, Ref_Long_01`` (MATLAB v7.3) into
  ``tests/fixtures/tecchio2023_ta``.
"""

from __future__ import annotations

import argparse
import csv
import shutil
from pathlib import Path

import numpy as np

from limb.io.storage import read_storage, write_storage

ROOT = Path(__file__).resolve().parents[1]
MUSCLES = ("tib_ant_r", "soleus_r", "med_gas_r", "lat_gas_r")
CHANNELS = (*MUSCLES, "semimem_r", "bifemlh_r", "vas_lat_r", "vas_med_r", "rect_fem_r")
LEG = ("hip_flexion_r", "hip_adduction_r", "hip_rotation_r", "knee_angle_r", "ankle_angle_r",
       "subtalar_angle_r")
KEEP = {
    "emgFilt.sto": CHANNELS,
    "ik.sto": ("pelvis_tilt", "pelvis_list", "pelvis_rotation", "pelvis_tx", "pelvis_ty",
               "pelvis_tz", *LEG),
    "id.sto": tuple(f"{c}_moment" for c in LEG),
    "XLD.mot": ("ground_force_vx", "ground_force_vy", "ground_force_vz", "ground_force_px",
                "ground_force_py", "ground_force_pz", "ground_torque_x", "ground_torque_y",
                "ground_torque_z"),
}
TECCHIO = ("Pas_-15", "Pas_25", "Pas_Sho2Long", "Ref_Long_01")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("ceinms")
    ap.add_argument("opensim")
    ap.add_argument("tecchio")
    args = ap.parse_args()
    out = ROOT / "limb" / "data" / "ceinmsrt_subj06" / "walk36"
    out.mkdir(parents=True, exist_ok=True)
    for fname, cols in KEEP.items():
        s = read_storage(Path(args.ceinms) / "walk36" / fname)
        data = np.stack([s.column(c) for c in cols], axis=1)
        write_storage(out / fname, cols, s.time, data, name=s.name or fname,
                      in_degrees=s.in_degrees,
                      comments=[f"Trimmed by limb tools/make_ankle_data.py to {len(cols)} "
                                f"of {len(s.labels)} columns; see PROVENANCE.md"])
    shutil.copyfile(Path(args.ceinms) / "LICENSE", out.parent / "LICENSE.txt")
    g = ROOT / "limb" / "data" / "gait2392"
    g.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(Path(args.opensim) / "ankle_muscle_lengths.csv",
                    g / "ankle_muscle_lengths.csv")
    with (Path(args.opensim) / "moment_arms_subtalar_inversion.csv").open() as fh:
        rows = list(csv.reader(fh))
    head = rows[0]
    keep = [0] + [head.index(f"{m}_{k}") for m in MUSCLES for k in ("length_m", "moment_arm_m")]
    with (g / "subtalar_sweep_lengths.csv").open("w", newline="") as fh:
        w = csv.writer(fh, lineterminator="\n")
        for r in rows:
            w.writerow([r[i] for i in keep])
    t = ROOT / "tests" / "fixtures" / "tecchio2023_ta"
    t.mkdir(parents=True, exist_ok=True)
    for name in TECCHIO:
        shutil.copyfile(Path(args.tecchio) / "raw" / f"{name}.mat", t / f"{name}.mat")
    shutil.copyfile(Path(args.tecchio) / "LICENSE", t / "LICENSE")


if __name__ == "__main__":
    main()
