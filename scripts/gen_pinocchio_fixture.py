#!/usr/bin/env python3
"""Reference values for the MOCA model from Pinocchio (PyPI `pin`).

Writes controller/tests/fixtures/pinocchio.json, read by
controller/tests/model_pinocchio.rs. Deterministic (seeded).

Run:  /work/main/.venv/bin/python scripts/gen_pinocchio_fixture.py

Two Pinocchio models of the same URDF (controller/urdf/moca.urdf):
- the arm on a fixed base (Pinocchio's universe = the root link
  moca_base_link): TCP pose, Jacobian, M, C dq = nle - g, g, all re-expressed
  in the arm's base frame panda_link0 (the root->link0 mount is fixed);
- the whole body with a planar root joint (x, y, yaw): the TCP pose in the
  world and J_wb. Pinocchio's planar joint takes (x, y, cos yaw, sin yaw)
  and its velocity in the root link's local frame; the script maps the
  velocity to the world-frame (dx, dy, dyaw) of the Rust model.
Gravity is (0, 0, -9.81) in the world; the planar base is flat, so the
arm's dynamics do not depend on x, y, yaw.
"""
import json
import pathlib

import numpy as np
import pinocchio as pin

ROOT = pathlib.Path(__file__).resolve().parent.parent
URDF = ROOT / "controller" / "urdf" / "moca.urdf"
OUT = ROOT / "controller" / "tests" / "fixtures" / "pinocchio.json"
TCP = "moca_tcp"
ARM_BASE = "panda_link0"
N = 60
SEED = 20261213


def main():
    rng = np.random.default_rng(SEED)
    arm = pin.buildModelFromUrdf(str(URDF))
    arm.gravity.linear = np.array([0.0, 0.0, -9.81])
    ad = arm.createData()
    wb = pin.buildModelFromUrdf(str(URDF), pin.JointModelPlanar())
    wb.gravity.linear = np.array([0.0, 0.0, -9.81])
    wd = wb.createData()
    assert arm.nq == 7 and arm.nv == 7, (arm.nq, arm.nv)
    assert wb.nq == 11 and wb.nv == 10, (wb.nq, wb.nv)
    tcp_a = arm.getFrameId(TCP)
    base_a = arm.getFrameId(ARM_BASE)
    tcp_w = wb.getFrameId(TCP)
    lo = arm.lowerPositionLimit
    hi = arm.upperPositionLimit
    vmax = arm.velocityLimit

    samples = []
    for k in range(N):
        qr = lo + (hi - lo) * rng.random(7)
        dqr = vmax * (2.0 * rng.random(7) - 1.0)
        if k == 0:
            qr = np.zeros(7)  # the reference pose of robot.md
        base = np.array([rng.uniform(-3, 3), rng.uniform(-3, 3), rng.uniform(-np.pi, np.pi)])
        dbase = 2.0 * rng.random(3) - 1.0

        # Arm on the fixed base, expressed in link0.
        pin.framesForwardKinematics(arm, ad, qr)
        o_m_0 = ad.oMf[base_a]  # root -> link0 (fixed)
        r0 = o_m_0.rotation
        m_tcp = o_m_0.inverse() * ad.oMf[tcp_a]
        j = pin.computeFrameJacobian(arm, ad, qr, tcp_a, pin.LOCAL_WORLD_ALIGNED)
        j0 = np.vstack([r0.T @ j[:3], r0.T @ j[3:]])
        mass = pin.crba(arm, ad, qr)
        mass = np.triu(mass) + np.triu(mass, 1).T
        nle = pin.nonLinearEffects(arm, ad, qr, dqr)
        g = pin.computeGeneralizedGravity(arm, ad, qr)

        # Whole body with a planar root joint.
        c, s = np.cos(base[2]), np.sin(base[2])
        qw = np.concatenate([[base[0], base[1], c, s], qr])
        pin.framesForwardKinematics(wb, wd, qw)
        w_tcp = wd.oMf[tcp_w]
        jp = pin.computeFrameJacobian(wb, wd, qw, tcp_w, pin.LOCAL_WORLD_ALIGNED)
        rot2 = np.array([[c, -s], [s, c]])
        # local (vx, vy) = R^T (dx, dy): J_world[:, 0:2] = J_local[:, 0:2] R^T
        jwb = np.hstack([jp[:, 0:2] @ rot2.T, jp[:, 2:3], jp[:, 3:]])

        samples.append(
            {
                "q": list(base) + list(qr),
                "dq": list(dbase) + list(dqr),
                "tcp_pos_arm": list(m_tcp.translation),
                "tcp_rot_arm": m_tcp.rotation.tolist(),
                "jacobian_arm": j0.tolist(),
                "mass": mass.tolist(),
                "coriolis": list(nle - g),
                "gravity": list(g),
                "ee_pos_world": list(w_tcp.translation),
                "ee_rot_world": w_tcp.rotation.tolist(),
                "jacobian_wb": jwb.tolist(),
            }
        )

    doc = {
        "generator": "scripts/gen_pinocchio_fixture.py",
        "pinocchio_version": pin.__version__,
        "urdf": "controller/urdf/moca.urdf",
        "seed": SEED,
        "gravity": [0.0, 0.0, -9.81],
        "samples": samples,
    }
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(doc, separators=(",", ":")) + "\n")
    print(f"wrote {OUT} ({OUT.stat().st_size} bytes, {N} samples)")


if __name__ == "__main__":
    main()
