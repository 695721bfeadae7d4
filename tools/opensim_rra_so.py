#!/usr/bin/env python3
"""OpenSim's residual reduction (RRA) and static optimisation on subject01 walk1, the setup of
the opensim-models tutorial ``Estimating_Joint_Reaction_Loads``: the reference of limb's
OpenSim-compatible objective (``tests/test_opensim_rra_so.py``).

Needs ``pip install opensim`` (4.6; not a dependency of limb). Usage::

    python tools/opensim_rra_so.py DATA_DIR GENERIC_OSIM OUTPUT_DIR

``DATA_DIR`` holds OpenSim's subject01 example (``tests/fixtures/subject01``),
``GENERIC_OSIM`` is the unscaled gait2392 (``gait2392_thelen2003muscle.osim``, the muscles'
lengths before scaling), ``OUTPUT_DIR`` is normally ``tests/fixtures/opensim_rra``. What it runs,
in a temporary working folder (the command and the numbers of the committed run are in the
output folder's ``PROVENANCE.md``):

1. **Muscle lengths scaled.** ``subject01_simbody.osim`` as shipped keeps the generic optimal
   fibre and tendon slack lengths. OpenSim's ScaleTool scales both by the ratio of the
   musculotendon lengths after and before scaling at the default pose
   (``PathActuator::preScale``/``postScale``); the tutorial's model has that (e.g. vas_lat_r
   0.09706 / 0.18140 m), so the same ratio is applied here, muscle by muscle, from
   ``GENERIC_OSIM``.
2. **RRA** (``RRATool``) with the pipeline's tasks (``gait2392_RRA_Tasks.xml``: kp 100,
   kv 20, weights pelvis translations 5, tilt 1000, list 500, rotation 100, leg joints 20,
   lumbar 50/50/10) and actuators (``gait2392_RRA_Actuators.xml``: residuals FX 4, FY 8,
   FZ 4 N at the pelvis mass centre, MX/MY/MZ 2 N m; joint actuators hip 300/200/100, knee
   300, ankle 300, subtalar 100, mtp 100, lumbar 200 N m), the shipped IK low-passed at
   6 Hz, 0.5-2.0 s, a 1 ms window, the torso's mass centre adjusted to reduce the residuals:
   the adjusted model and its kinematics (1 kHz).
3. **Static optimisation** (``AnalyzeTool`` + ``StaticOptimization``) as the tutorial's
   ``setup_static_optimization.xml``: the adjusted model, the RRA kinematics unfiltered, the
   tutorial's weak pelvis residuals only (``gait2392_SO_weak_Residual_Actuators.xml``: FX, FY,
   FZ, MX, MY, MZ of optimal force 1, controls in [-1000, 1000]; no joint reserves),
   activation exponent 2, ``use_muscle_physiology`` true, step interval 10 (every 10th
   kinematics row: 10 ms), 0.5-1.999 s.

Written to ``OUTPUT_DIR``: ``subject01_rra_adjusted.osim``, ``subject01_walk1_rra_q.mot`` (the
pelvis and right-leg coordinates of the RRA kinematics, degrees), ``subject01_rra_so_forces.sto``
and ``subject01_rra_so_activations.sto`` (the right-leg muscles, names ending ``_r``, and the
residuals), ``rra_so_run.json`` (what ran, timings, residuals).
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from limb.errors import DependencyError, SolverError
from limb.io.atomic import atomic_write
from limb.io.storage import read_storage, write_storage

INPUTS = ("subject01_simbody.osim", "subject01_walk1_ik.mot", "subject01_walk1_grf.xml",
          "subject01_walk1_grf.mot")
T0, T1_RRA, T1_SO = 0.5, 2.0, 1.999
LEFT, RIGHT = "_l", "_r"
TASK_WEIGHTS = {"pelvis_tz": 5, "pelvis_tx": 5, "pelvis_ty": 5, "pelvis_tilt": 1000,
                "pelvis_list": 500, "pelvis_rotation": 100, "lumbar_extension": 50,
                "lumbar_bending": 50, "lumbar_rotation": 10}
LEG_TASK_WEIGHT = 20
LEG = ("hip_flexion", "hip_adduction", "hip_rotation", "knee_angle", "ankle_angle",
       "subtalar_angle", "mtp_angle")
JOINT_ACTUATORS = {"hip_flexion": 300, "hip_adduction": 200, "hip_rotation": 100,
                   "knee_angle": 300, "ankle_angle": 300, "subtalar_angle": 100,
                   "mtp_angle": 100}
LUMBAR_ACTUATOR = 200
PELVIS_COM = "-0.0724376 0 0"
KEEP_COORDINATES = ("pelvis_tilt", "pelvis_list", "pelvis_rotation", "pelvis_tx", "pelvis_ty",
                    "pelvis_tz", *(f"{c}_r" for c in LEG))


def _opensim() -> Any:
    try:
        import opensim  # noqa: PLC0415  (optional, tool-only dependency)
    except ImportError as exc:
        raise DependencyError("this tool needs OpenSim: pip install opensim") from exc
    opensim.Logger.removeFileSink()
    return opensim


def scale_muscle_lengths(generic: Path, subject: Path, out: Path) -> dict[str, float]:
    """Write ``subject`` with each muscle's optimal fibre and tendon slack lengths multiplied by
    ``L_subject / L_generic`` (musculotendon lengths at the default pose); return the ratios."""
    osim = _opensim()
    g = osim.Model(str(generic))
    sg = g.initSystem()
    m = osim.Model(str(subject))
    sm = m.initSystem()
    ratios = {}
    gm = g.getMuscles()
    mm = m.getMuscles()
    for i in range(mm.getSize()):
        mus = mm.get(i)
        name = mus.getName()
        ref = gm.get(name)
        r = mus.getLength(sm) / ref.getLength(sg)
        mus.setOptimalFiberLength(ref.getOptimalFiberLength() * r)
        mus.setTendonSlackLength(ref.getTendonSlackLength() * r)
        ratios[name] = r
    m.printToXML(str(out))
    return ratios


def _joint_task(coord: str, weight: float) -> str:
    return (f'<CMC_Joint name="{coord}"><on>true</on><weight>{weight}</weight>'
            "<wrt_body>-1</wrt_body><express_body>-1</express_body>"
            "<active>true false false</active><kp>100 1 1</kp><kv>20 1 1</kv><ka>1 1 1</ka>"
            f"<r0>0 0 0</r0><r1>0 0 0</r1><r2>0 0 0</r2><coordinate>{coord}</coordinate>"
            "<limit>0</limit></CMC_Joint>")


def write_rra_files(work: Path) -> None:
    """The pipeline's RRA task set and actuator set (values in the module documentation)."""
    tasks = [_joint_task(c, w) for c, w in TASK_WEIGHTS.items() if c.startswith("pelvis")]
    for side in (RIGHT, LEFT):
        tasks += [_joint_task(f"{c}{side}", LEG_TASK_WEIGHT) for c in LEG]
    tasks += [_joint_task(c, w) for c, w in TASK_WEIGHTS.items() if c.startswith("lumbar")]
    atomic_write(work / "rra_tasks.xml",
                 '<?xml version="1.0" encoding="UTF-8" ?>\n<OpenSimDocument Version="40000">'
                 f'<CMC_TaskSet name="gait2392_RRA"><objects>{"".join(tasks)}</objects>'
                 "<groups /></CMC_TaskSet></OpenSimDocument>\n")
    acts = []
    for name, d, f in (("FX", "1 0 0", 4), ("FY", "0 1 0", 8), ("FZ", "0 0 1", 4)):
        acts.append(f'<PointActuator name="{name}"><min_control>-Inf</min_control>'
                    f"<max_control>Inf</max_control><body>pelvis</body><point>{PELVIS_COM}"
                    "</point><point_is_global>false</point_is_global>"
                    f"<direction>{d}</direction><force_is_global>true</force_is_global>"
                    f"<optimal_force>{f}</optimal_force></PointActuator>")
    for name, d in (("MX", "1 0 0"), ("MY", "0 1 0"), ("MZ", "0 0 1")):
        acts.append(f'<TorqueActuator name="{name}"><min_control>-Inf</min_control>'
                    "<max_control>Inf</max_control><bodyA>pelvis</bodyA><bodyB>ground</bodyB>"
                    f"<torque_is_global>true</torque_is_global><axis>{d}</axis>"
                    "<optimal_force>2</optimal_force></TorqueActuator>")
    coords = [(f"{c}{side}", f) for side in (RIGHT, LEFT) for c, f in JOINT_ACTUATORS.items()]
    coords += [(c, LUMBAR_ACTUATOR) for c in ("lumbar_extension", "lumbar_bending",
                                              "lumbar_rotation")]
    for c, f in coords:
        acts.append(f'<CoordinateActuator name="{c}"><min_control>-Inf</min_control>'
                    f"<max_control>Inf</max_control><coordinate>{c}</coordinate>"
                    f"<optimal_force>{f}</optimal_force></CoordinateActuator>")
    atomic_write(work / "rra_actuators.xml",
                 '<?xml version="1.0" encoding="UTF-8" ?>\n<OpenSimDocument Version="40000">'
                 f'<ForceSet name="gait2392_RRA"><objects>{"".join(acts)}</objects>'
                 "<groups /></ForceSet></OpenSimDocument>\n")
    weak = []
    for name, d in (("FX", "-1 -0 -0"), ("FY", "-0 -1 -0"), ("FZ", "-0 -0 -1")):
        weak.append(f'<PointActuator name="{name}"><min_control>-1000</min_control>'
                    f"<max_control>1000</max_control><body>pelvis</body><point>{PELVIS_COM}"
                    "</point><point_is_global>false</point_is_global>"
                    f"<direction>{d}</direction><force_is_global>true</force_is_global>"
                    "<optimal_force>1</optimal_force></PointActuator>")
    for name, d in (("MX", "-1 -0 -0"), ("MY", "-0 -1 -0"), ("MZ", "-0 -0 -1")):
        weak.append(f'<TorqueActuator name="{name}"><min_control>-1000</min_control>'
                    "<max_control>1000</max_control><bodyA>pelvis</bodyA><bodyB>ground</bodyB>"
                    f"<torque_is_global>true</torque_is_global><axis>{d}</axis>"
                    "<optimal_force>1</optimal_force></TorqueActuator>")
    atomic_write(work / "so_weak_residuals.xml",
                 '<?xml version="1.0" encoding="UTF-8" ?>\n<OpenSimDocument Version="40000">'
                 f'<ForceSet name="gait2392_CMC"><objects>{"".join(weak)}</objects>'
                 "<groups /></ForceSet></OpenSimDocument>\n")


def run_rra(work: Path, model: str) -> tuple[Path, Path, float]:
    """RRA in ``work``; returns (adjusted model, kinematics, wall time [s])."""
    osim = _opensim()
    setup = work / "setup_rra.xml"
    atomic_write(setup, f"""<?xml version="1.0" encoding="UTF-8" ?>
<OpenSimDocument Version="40000">
<RRATool name="subject01_walk1_RRA">
<model_file>{model}</model_file>
<replace_force_set>true</replace_force_set>
<force_set_files>rra_actuators.xml</force_set_files>
<results_directory>ResultsRRA</results_directory>
<output_precision>10</output_precision>
<initial_time>{T0}</initial_time>
<final_time>{T1_RRA}</final_time>
<solve_for_equilibrium_for_auxiliary_states>false</solve_for_equilibrium_for_auxiliary_states>
<maximum_number_of_integrator_steps>20000</maximum_number_of_integrator_steps>
<maximum_integrator_step_size>1</maximum_integrator_step_size>
<minimum_integrator_step_size>1e-08</minimum_integrator_step_size>
<integrator_error_tolerance>1e-05</integrator_error_tolerance>
<external_loads_file>subject01_walk1_grf.xml</external_loads_file>
<desired_kinematics_file>subject01_walk1_ik.mot</desired_kinematics_file>
<task_set_file>rra_tasks.xml</task_set_file>
<lowpass_cutoff_frequency>6</lowpass_cutoff_frequency>
<optimizer_algorithm>ipopt</optimizer_algorithm>
<cmc_time_window>0.001</cmc_time_window>
<use_fast_optimization_target>false</use_fast_optimization_target>
<adjust_com_to_reduce_residuals>true</adjust_com_to_reduce_residuals>
<initial_time_for_com_adjustment>-1</initial_time_for_com_adjustment>
<final_time_for_com_adjustment>-1</final_time_for_com_adjustment>
<adjusted_com_body>torso</adjusted_com_body>
<output_model_file>subject01_rra_adjusted.osim</output_model_file>
<use_verbose_printing>false</use_verbose_printing>
</RRATool>
</OpenSimDocument>
""")
    tool = osim.RRATool(str(setup))
    t0 = time.perf_counter()
    ok = tool.run()
    elapsed = time.perf_counter() - t0
    if not ok:
        raise SolverError(f"OpenSim RRATool failed (setup {setup})")
    q = _dedupe(work / "ResultsRRA" / "subject01_walk1_RRA_Kinematics_q.sto",
                work / "rra_q.sto")
    return work / "subject01_rra_adjusted.osim", q, elapsed


def _dedupe(src: Path, dst: Path) -> Path:
    """Copy an OpenSim storage file keeping the rows on the 1 ms grid of the desired kinematics
    (RRA also writes its integrator's intermediate steps, and its final time twice: the last of
    those is kept)."""
    lines = src.read_text().splitlines()
    end = next(i for i, ln in enumerate(lines) if ln.strip().lower() == "endheader")
    head, rows = lines[:end + 2], lines[end + 2:]
    kept: dict[str, str] = {}
    for ln in rows:
        if ln.strip():
            t = float(ln.split()[0])
            if abs(t * 1e3 - round(t * 1e3)) < 1e-6:
                kept[f"{round(t * 1e3)}"] = ln
    body = list(kept.values())
    head = [f"nRows={len(body)}" if h.startswith("nRows=") else h for h in head]
    atomic_write(dst, "\n".join(head + body) + "\n")
    return dst


def run_so(work: Path, model: str, kinematics: str) -> tuple[Path, Path, float, int]:
    """The tutorial's static optimisation in ``work``; returns (forces, activations, wall time
    [s], frames)."""
    osim = _opensim()
    setup = work / "setup_so.xml"
    atomic_write(setup, f"""<?xml version="1.0" encoding="UTF-8" ?>
<OpenSimDocument Version="40000">
<AnalyzeTool name="subject01">
<model_file>{model}</model_file>
<replace_force_set>false</replace_force_set>
<force_set_files>so_weak_residuals.xml</force_set_files>
<results_directory>ResultsSO</results_directory>
<output_precision>10</output_precision>
<initial_time>{T0}</initial_time>
<final_time>{T1_SO}</final_time>
<solve_for_equilibrium_for_auxiliary_states>false</solve_for_equilibrium_for_auxiliary_states>
<maximum_number_of_integrator_steps>20000</maximum_number_of_integrator_steps>
<maximum_integrator_step_size>1</maximum_integrator_step_size>
<minimum_integrator_step_size>1e-08</minimum_integrator_step_size>
<integrator_error_tolerance>1e-05</integrator_error_tolerance>
<AnalysisSet name="Analyses"><objects>
<StaticOptimization name="StaticOptimization">
<on>true</on><start_time>{T0}</start_time><end_time>{T1_SO}</end_time>
<step_interval>10</step_interval><in_degrees>true</in_degrees>
<use_model_force_set>true</use_model_force_set><activation_exponent>2</activation_exponent>
<use_muscle_physiology>true</use_muscle_physiology>
</StaticOptimization>
</objects><groups /></AnalysisSet>
<ControllerSet name="Controllers"><objects /><groups /></ControllerSet>
<external_loads_file>subject01_walk1_grf.xml</external_loads_file>
<states_file />
<coordinates_file>{kinematics}</coordinates_file>
<speeds_file />
<lowpass_cutoff_frequency_for_coordinates>-1</lowpass_cutoff_frequency_for_coordinates>
</AnalyzeTool>
</OpenSimDocument>
""")
    tool = osim.AnalyzeTool(str(setup))
    t0 = time.perf_counter()
    ok = tool.run()
    elapsed = time.perf_counter() - t0
    if not ok:
        raise SolverError(f"OpenSim AnalyzeTool failed (setup {setup})")
    res = work / "ResultsSO"
    act = res / "subject01_StaticOptimization_activation.sto"
    return (res / "subject01_StaticOptimization_force.sto", act, elapsed,
            read_storage(act).n_rows)


def _trim(src: Path, dst: Path, name: str, note: str) -> int:
    st = read_storage(src)
    keep = [lab for lab in st.labels
            if lab.endswith(RIGHT) or lab in ("FX", "FY", "FZ", "MX", "MY", "MZ")]
    sub = st.select(keep)
    write_storage(dst, sub.labels, sub.time, sub.data, name=name, comments=[note])
    return len(keep)


def main(argv: Sequence[str] | None = None) -> int:
    """Command-line entry point."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("data", type=Path, help="folder with OpenSim's subject01 example files")
    ap.add_argument("generic", type=Path, help="the unscaled gait2392 .osim")
    ap.add_argument("out", type=Path, help="output folder, e.g. tests/fixtures/opensim_rra")
    ap.add_argument("--log-level", default="error", help="OpenSim console log level")
    args = ap.parse_args(argv)
    osim = _opensim()
    osim.Logger.setLevelString(args.log_level)
    args.out.mkdir(parents=True, exist_ok=True)
    run: dict[str, Any] = {"opensim_version": osim.__version__}
    with tempfile.TemporaryDirectory(prefix="limb_rra_so_") as tmp:
        work = Path(tmp)
        for f in INPUTS:
            shutil.copy(args.data / f, work / f)
        ratios = scale_muscle_lengths(args.generic, work / "subject01_simbody.osim",
                                      work / "subject01_scaled_muscles.osim")
        run["muscle_length_ratio"] = {k: round(v, 6) for k, v in ratios.items()
                                      if k in ("vas_lat_r", "vas_int_r", "soleus_r")}
        write_rra_files(work)
        model, q, t_rra = run_rra(work, "subject01_scaled_muscles.osim")
        run["rra_seconds"] = round(t_rra, 1)
        shutil.copy(model, args.out / "subject01_rra_adjusted.osim")
        kin = read_storage(q)
        sub = kin.select(list(KEEP_COORDINATES))
        write_storage(args.out / "subject01_walk1_rra_q.mot", sub.labels, sub.time, sub.data,
                      name="Coordinates", in_degrees=kin.in_degrees,
                      comments=[f"OpenSim {osim.__version__} RRA kinematics of subject01_walk1 "
                                "(tools/opensim_rra_so.py): pelvis and right-leg columns"])
        for side in ("avgResiduals",):
            f = work / "ResultsRRA" / f"subject01_walk1_RRA_{side}.txt"
            if f.exists():
                run["rra_avg_residuals"] = f.read_text().splitlines()[-12:]
        force, act, t_so, n = run_so(work, "subject01_rra_adjusted.osim",
                                     q.name)
        run["so_seconds"], run["so_frames"] = round(t_so, 2), n
        note = (f"OpenSim {osim.__version__} StaticOptimization (tutorial "
                "Estimating_Joint_Reaction_Loads setup) on the RRA-adjusted subject01 walk1: "
                "physiology true, exponent 2, weak pelvis residuals only; right leg kept")
        _trim(force, args.out / "subject01_rra_so_forces.sto", "subject01_rra_so_forces", note)
        _trim(act, args.out / "subject01_rra_so_activations.sto",
              "subject01_rra_so_activations", note)
        fst = read_storage(force)
        res = np.abs(np.column_stack([fst.column(c) for c in ("FX", "FY", "FZ", "MX", "MY",
                                                               "MZ")]))
        run["so_residual_max"] = [round(float(v), 3) for v in res.max(axis=0)]
    atomic_write(args.out / "rra_so_run.json", json.dumps(run, indent=2) + "\n")
    print(json.dumps(run, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
