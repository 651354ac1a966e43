"""Fit the 2F-85's four-bar couplings for hand.toml (run: python fit_couplings.py).

Each finger is a four-bar linkage: base - driver (+ coupler, rigid) - follower - spring link - base,
closed by a <connect> equality between follower and coupler. For driver angles 0..0.9 rad this
solves the connect constraint for the spring-link and follower angles (scipy least squares, residual
~1e-16 m), fits a quartic in the driver angle to each, and prints the [[couplings]] entries.
"""

from pathlib import Path

import mujoco
import numpy as np
from scipy.optimize import least_squares

HERE = Path(__file__).resolve().parent


def connect_residual(m, d, e, joints, values):
    """World distance (3,) m between the two anchors of connect equality `e` at joint `values`."""
    d.qpos[:] = m.qpos0
    for n, v in zip(joints, values):
        d.qpos[m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n)]] = v
    mujoco.mj_kinematics(m, d)
    b1, b2 = m.eq_obj1id[e], m.eq_obj2id[e]
    p1 = d.xpos[b1] + d.xmat[b1].reshape(3, 3) @ m.eq_data[e, :3]
    p2 = d.xpos[b2] + d.xmat[b2].reshape(3, 3) @ m.eq_data[e, 3:6]
    return p1 - p2


def main():
    m = mujoco.MjModel.from_xml_path(str(HERE / "2f85.xml"))
    d = mujoco.MjData(m)
    body = lambda n: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, n)  # noqa: E731
    ths = np.linspace(0.0, 0.9, 46)
    for side, follower in (("left", "left_follower"), ("right", "right_follower_joint")):
        e = next(i for i in range(m.neq) if m.eq_type[i] == mujoco.mjtEq.mjEQ_CONNECT
                 and m.eq_obj1id[i] == body(f"{side}_follower"))
        joints = [f"{side}_driver_joint", f"{side}_spring_link_joint", follower]
        x, sol = np.zeros(2), []
        for th in ths:
            r = least_squares(lambda x: connect_residual(m, d, e, joints, [th, *x]), x, xtol=1e-15, ftol=1e-15,
                              gtol=1e-15)
            x = r.x
            sol.append(x.copy())
        sol = np.array(sol)
        for k, joint in enumerate(joints[1:]):
            c = np.polynomial.polynomial.polyfit(ths, sol[:, k], 4)
            err = np.abs(np.polynomial.polynomial.polyval(ths, c) - sol[:, k]).max()
            src = joints[0] if side == "left" else "right_driver_joint"
            print(f"[[couplings]]   # fit error {err:.1e} rad\njoint = \"{joint}\"\ndriver = \"{src}\"\n"
                  f"polycoef = [{', '.join(f'{v:.9e}' for v in c)}]\n")


if __name__ == "__main__":
    main()
