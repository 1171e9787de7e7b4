#!/usr/bin/env python3
"""How much room the door's reach leaves the arm (issue 13): random-restart IK with Pinocchio
(.venv's `pin`) on controller/urdf/moca.urdf for the TCP at the handle (1.96, 0.07, 0.95) with
the hand's approach axis (TCP z) along +x, roll free, the base at x = BASE_X (argument, default
1.30) facing +x; a nullspace term pulls the joints towards mid-range. Prints the best solutions
by their smallest joint-limit margin, with omega (eq. 34), sigma_min/sigma_max and the hand's
quaternion (w x y z, a mission's `quaternion`).

Measured (`.venv/bin/python scripts/reach-ik.py 1.30`): best margin 0.378 rad, every solution
with joint 5 at +-2.5 rad (a flipped wrist) and joint 4 at -2.7; at 1.2 / 1.1 / 1.0 the margin
shrinks (0.316 / 0.238 / 0.215). Written by hand: a dozen lines around Pinocchio's FK and
Jacobian; no IK library is in the project's dependencies.
"""
import sys

import numpy as np
import pinocchio as pin

URDF = __file__.rsplit("/scripts/", 1)[0] + "/controller/urdf/moca.urdf"
m = pin.buildModelFromUrdf(URDF)
d = m.createData()
fid = m.getFrameId("moca_tcp")
lo, hi = m.lowerPositionLimit, m.upperPositionLimit
mid = (lo + hi) / 2
base_x = float(sys.argv[1]) if len(sys.argv) > 1 else 1.30
handle = np.array([1.96, 0.07, 0.95]) - np.array([base_x, 0.0, 0.0])  # in the base frame
x_axis = np.array([1.0, 0.0, 0.0])


def fk(q):
    pin.framesForwardKinematics(m, d, q)
    return d.oMf[fid]


found = []
rng = np.random.default_rng(0)
for trial in range(400):
    q = lo + (hi - lo) * rng.random(7)
    for _ in range(300):
        T = fk(q)
        e = np.concatenate([handle - T.translation, np.cross(T.rotation[:, 2], x_axis)])
        pin.computeJointJacobians(m, d, q)
        A = pin.getFrameJacobian(m, d, fid, pin.LOCAL_WORLD_ALIGNED)
        dq = np.linalg.solve(A.T @ A + 1e-4 * np.eye(7), A.T @ e)
        dq += (np.eye(7) - np.linalg.pinv(A) @ A) @ (0.1 * (mid - q) / (hi - lo) ** 2)
        q = np.clip(q + 0.5 * dq, lo + 1e-3, hi - 1e-3)
    T = fk(q)
    err = np.linalg.norm(handle - T.translation) + np.linalg.norm(np.cross(T.rotation[:, 2], x_axis))
    if err < 1e-4 and T.rotation[0, 2] > 0.99:
        pin.computeJointJacobians(m, d, q)
        s = np.linalg.svd(pin.getFrameJacobian(m, d, fid, pin.LOCAL_WORLD_ALIGNED)[:3], compute_uv=False)
        omega = -np.sum(((q - mid) / (hi - lo)) ** 2) / 14
        found.append((np.min(np.minimum(q - lo, hi - q)), omega, s.min() / s.max(), q, pin.Quaternion(T.rotation)))
found.sort(key=lambda f: -f[0])
print(f"base at x = {base_x}: {len(found)} of 400 restarts converged")
for margin, omega, manip, q, h in found[:8]:
    print(f"margin {margin:.3f} omega {omega:.4f} manip {manip:.3f} q {np.round(q, 2)} "
          f"quat wxyz [{h.w:.4f}, {h.x:.4f}, {h.y:.4f}, {h.z:.4f}]")
