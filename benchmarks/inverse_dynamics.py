"""Benchmark: floating-base inverse dynamics of a trial, per frame, side by side in one run.

    OPENBLAS_NUM_THREADS=1 python benchmarks/inverse_dynamics.py [--json] [--frames N]

Workload: OpenSim's subject01 walk (``tests/fixtures/subject01``), filtered at 6 Hz, with its
velocities and accelerations and the right foot's ground reaction, repeated to ``--frames``.
Measured per frame [us] (one call over all frames, divided by their number):

- ``pinocchio_python``: :func:`limb.trial.floating_inverse_dynamics` (Pinocchio's RNEA and
  joint Jacobians, a Python loop over frames);
- ``compiled``: :class:`online.dynamics.FloatingDynamicsKernel` (the compiled chain, parallel
  over frames on every core), and ``compiled_one_thread`` on one core;
- ``biorbd`` (when ``biorbd`` is installed, ``pip install biorbd``): ``InverseDynamics`` of the
  same 14-joint chain written as a bioMod (each joint a segment whose frame puts the joint's
  axis on its local x; masses, centres of mass and inertias carried over), one frame per call,
  without the foot load (biorbd's external-force set is not built here), so it does less work.
  ``compiled_no_load`` is ours on the same terms. A check compares the two (joint torques
  without the load) on a few frames: ``biorbd_max_abs_difference``.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.common import report  # noqa: E402


def _axis_frame(axis: np.ndarray) -> np.ndarray:
    """A rotation whose first column is ``axis`` (unit)."""
    x = axis / np.linalg.norm(axis)
    t = np.array([0.0, 0.0, 1.0]) if abs(x[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    y = np.cross(t, x)
    y /= np.linalg.norm(y)
    return np.column_stack([x, y, np.cross(x, y)])


def biomod_text(chain, names: list[str]) -> str:  # type: ignore[no-untyped-def]
    """The serial chain as a bioMod: segment k's frame is ``parent * (R0_k, p0_k) * R_k *
    joint(q_k)`` with ``R_k`` putting the joint axis on the local x (so the child's RT starts
    with ``R_k^T``); inertial parameters expressed in that frame."""
    lines = ["version 4", "gravity 0 -9.80665 0", ""]
    prev_R = np.eye(3)
    for k in range(chain.nj):
        Rk = _axis_frame(chain.axis[k])
        R = prev_R.T @ chain.R0[k] @ Rk
        p = prev_R.T @ chain.p0[k]
        rt = np.eye(4)
        rt[:3, :3], rt[:3, 3] = R, p
        lines.append(f"segment {names[k]}")
        if chain.parent[k] >= 0:
            lines.append(f"    parent {names[chain.parent[k]]}")
        lines.append("    RTinMatrix 1")
        lines.append("    RT")
        for row in rt:
            lines.append("        " + " ".join(f"{v:.17g}" for v in row))
        lines.append("    rotations x" if chain.revolute[k] else "    translations x")
        com = Rk.T @ chain.com[k]
        inertia = Rk.T @ chain.inertia[k] @ Rk
        lines.append(f"    mass {chain.mass[k]:.17g}")
        lines.append("    com " + " ".join(f"{v:.17g}" for v in com))
        lines.append("    inertia")
        for row in inertia:
            lines.append("        " + " ".join(f"{v:.17g}" for v in row))
        lines.append("endsegment")
        lines.append("")
        prev_R = Rk
        if k + 1 < chain.nj and chain.parent[k + 1] != k:
            raise SystemExit("biomod_text: the chain is not serial")
    return "\n".join(lines)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--frames", type=int, default=20000)
    args = ap.parse_args()

    import numba

    from limb.io.loads import select_foot_loads
    from limb.io.storage import read_table
    from limb.model import LimbModel
    from limb.trial import (
        floating_inverse_dynamics,
        resample_loads,
        smooth_derivatives,
        trial_coordinates,
    )
    from online.dynamics import FloatingDynamicsKernel

    d = ROOT / "tests" / "fixtures" / "subject01"
    kin = read_table(d / "subject01_walk1_ik.mot")
    leg, fl = LimbModel(), LimbModel(floating_base=True)
    der = smooth_derivatives(kin.time, trial_coordinates(kin, fl.coordinates), 6.0)
    loads, _ = select_foot_loads(d / "subject01_walk1_grf.mot", d / "subject01_walk1_grf.xml")
    rl = resample_loads(loads, kin.time)
    ok = np.all(np.isfinite(rl.force), axis=1)
    reps = int(np.ceil(args.frames / ok.sum()))
    Q, V, A, F, P, M = (np.tile(x[ok], (reps, 1))[:args.frames] for x in
                        (der.q, der.v, der.a, rl.force, rl.point, rl.moment))
    N = Q.shape[0]
    out: dict[str, object] = {"frames": N, "dof": fl.n, "joints": fl.pin_model.njoints - 1}
    kern = FloatingDynamicsKernel(fl, leg)
    kern(fl, leg, Q[:10], V[:10], A[:10], F[:10], P[:10], M[:10])  # compile / load
    best = np.inf
    for _ in range(5):
        t0 = time.perf_counter()
        kern(fl, leg, Q, V, A, F, P, M)
        best = min(best, time.perf_counter() - t0)
    out["compiled_us_per_frame"] = best * 1e6 / N
    threads = numba.get_num_threads()
    numba.set_num_threads(1)
    best = np.inf
    for _ in range(3):
        t0 = time.perf_counter()
        kern(fl, leg, Q, V, A, F, P, M)
        best = min(best, time.perf_counter() - t0)
    out["compiled_one_thread_us_per_frame"] = best * 1e6 / N
    Z = np.zeros_like(F)
    best = np.inf
    for _ in range(3):
        t0 = time.perf_counter()
        kern(fl, leg, Q, V, A, Z, Z, Z)
        best = min(best, time.perf_counter() - t0)
    out["compiled_no_load_one_thread_us_per_frame"] = best * 1e6 / N
    numba.set_num_threads(threads)
    n_py = min(N, 400)
    t0 = time.perf_counter()
    floating_inverse_dynamics(fl, leg, Q[:n_py], V[:n_py], A[:n_py], F[:n_py], P[:n_py],
                              M[:n_py])
    out["pinocchio_python_us_per_frame"] = (time.perf_counter() - t0) * 1e6 / n_py
    out["pinocchio_python_over_compiled"] = (out["pinocchio_python_us_per_frame"]  # type: ignore[operator]
                                             / out["compiled_us_per_frame"])
    try:
        import biorbd
    except ImportError:
        out["biorbd"] = None
    else:
        pm = fl.pin_model
        names = [pm.names[j] for j in range(1, pm.njoints)]
        from online.chain import ChainArrays

        ch = ChainArrays.from_model(pm, pm.njoints - 1)
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / "limb_floating.bioMod"
            path.write_text(biomod_text(ch, names))
            bm = biorbd.Model(str(path))
        out["biorbd"] = biorbd.__version__
        # the same frames in the chain's joint coordinates (q_full: pelvis, leg, four-bar)
        ix = fl.index()
        QF = np.empty((N, pm.nq))
        VF = np.empty((N, pm.nv))
        AF = np.empty((N, pm.nv))
        from limb.model import Configuration

        for i in range(min(N, 2000)):
            cfg = Configuration(fl, Q[i], check=False)
            QF[i] = cfg.q_full
            VF[i] = cfg.G @ V[i]
            AF[i] = cfg.G @ A[i]
            AF[i, ix.iv_tx] += cfg.knee.ddp[0] * V[i, fl.knee_index] ** 2
            AF[i, ix.iv_ty] += cfg.knee.ddp[1] * V[i, fl.knee_index] ** 2
        nb = min(N, 2000)
        qs = [biorbd.GeneralizedCoordinates(QF[i]) for i in range(nb)]
        vs = [biorbd.GeneralizedVelocity(VF[i]) for i in range(nb)]
        accs = [biorbd.GeneralizedAcceleration(AF[i]) for i in range(nb)]
        bm.InverseDynamics(qs[0], vs[0], accs[0])
        t0 = time.perf_counter()
        for i in range(nb):
            bm.InverseDynamics(qs[i], vs[i], accs[i])
        out["biorbd_no_load_us_per_frame"] = (time.perf_counter() - t0) * 1e6 / nb
        import pinocchio as pin

        data = pm.createData()
        diff = 0.0
        for i in range(0, nb, max(1, nb // 20)):
            tb = bm.InverseDynamics(qs[i], vs[i], accs[i]).to_array()
            tp = pin.rnea(pm, data, QF[i], VF[i], AF[i])
            diff = max(diff, float(np.abs(tb - tp).max()))
        out["biorbd_max_abs_difference"] = diff  # [N m, N] against Pinocchio's RNEA
        out["biorbd_over_compiled_no_load_one_thread"] = (
            out["biorbd_no_load_us_per_frame"]  # type: ignore[operator]
            / out["compiled_no_load_one_thread_us_per_frame"])
    report(out, args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
