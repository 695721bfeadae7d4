import numpy as np
import pinocchio as pin

from online.chain import ChainArrays, tau_full_py


def test_chain_generalized_forces_match_pinocchio(limb_model):
    pm = limb_model.pin_model
    foot = pm.frames[pm.getFrameId("calcn_r")].parentJoint
    ch = ChainArrays.from_model(pm, foot)
    rng = np.random.default_rng(0)
    for _ in range(10):
        q = rng.uniform(limb_model.ranges[:, 0], limb_model.ranges[:, 1])
        cfg = limb_model.configuration(q)
        F, P, M = rng.normal(0, 100, 3), rng.normal(0, 0.3, 3), rng.normal(0, 5, 3)
        g = pin.computeGeneralizedGravity(pm, cfg.data, cfg.q_full)
        J = pin.getJointJacobian(pm, cfg.data, foot, pin.ReferenceFrame.WORLD)
        ref = -g + J[:3].T @ F + J[3:].T @ (np.cross(P, F) + M)
        assert np.abs(tau_full_py(ch, cfg.q_full, F, P, M) - ref).max() < 1e-10


def _tree_model(branched: bool) -> pin.Model:
    """A chain of revolute and prismatic joints about random axes, with (``branched``) a
    second branch off the first joint, random placements and inertias."""
    pin.seed(3)
    m = pin.Model()
    joints = [pin.JointModelRZ(), pin.JointModelRX(), pin.JointModelPY(), pin.JointModelRY(),
              pin.JointModelRX()]
    parents = [0, 1, 2, 1 if branched else 3, 4]
    for k, (jm, p) in enumerate(zip(joints, parents, strict=True)):
        j = m.addJoint(p, jm, pin.SE3.Random(), f"j{k}")
        m.appendBodyToJoint(j, pin.Inertia.Random(), pin.SE3.Identity())
    return m


def test_chain_generalized_forces_match_pinocchio_on_a_tree_and_a_chain():
    """The serial chain's O(nj) gravity sum and the general one (a model with a branch) both
    equal Pinocchio's gravity and load terms."""
    rng = np.random.default_rng(1)
    for branched in (False, True):
        pm = _tree_model(branched)
        data = pm.createData()
        foot = 3  # (j2: a prismatic joint's body, on the main branch)
        ch = ChainArrays.from_model(pm, foot)
        assert (ch.parent == np.arange(-1, pm.nv - 1)).all() != branched
        for _ in range(5):
            q = rng.uniform(-1, 1, pm.nq)
            F, P, M = rng.normal(0, 100, 3), rng.normal(0, 0.3, 3), rng.normal(0, 5, 3)
            g = pin.computeGeneralizedGravity(pm, data, q)
            pin.computeJointJacobians(pm, data, q)
            J = pin.getJointJacobian(pm, data, foot, pin.ReferenceFrame.WORLD)
            ref = -g + J[:3].T @ F + J[3:].T @ (np.cross(P, F) + M)
            assert np.abs(tau_full_py(ch, q, F, P, M) - ref).max() < 1e-9
