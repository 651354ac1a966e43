"""The closing kernel's per-pair tests, each compiled with numba and inlined into
`graspbench.sim.kernel.close_batch`: the kernel's own forward kinematics of the moved links, the
cheap lower bounds on a geom pair's distance (how far a geom's points moved, the gap to a plane that
bounds a static geom's box, exact support functions of round finger geoms, a body group's bounding
spheres), the per-pair answer cache, and MuJoCo's own filters and narrow-phase collider as
`mj_collision` calls them (`_mujoco_filters_pass`, `_collider_penetrates`).

Arrays are the kernel's: poses in the world frame (m), rotations as row-major 3×3 matrices (9,) or
unit quaternions (w, x, y, z); which array each function reads is named in its docstring. The
kernel's module docstring says how they are composed and why each answer is exact.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from graspbench.sim.mjffi import call_collide_obb, call_collider, call_outside_box


@njit(cache=True, inline="always")
def _mat_from_quat(w, x, y, z, out, o):
    out[o + 0] = w * w + x * x - y * y - z * z
    out[o + 1] = 2.0 * (x * y - w * z)
    out[o + 2] = 2.0 * (x * z + w * y)
    out[o + 3] = 2.0 * (x * y + w * z)
    out[o + 4] = w * w - x * x + y * y - z * z
    out[o + 5] = 2.0 * (y * z - w * x)
    out[o + 6] = 2.0 * (x * z - w * y)
    out[o + 7] = 2.0 * (y * z + w * x)
    out[o + 8] = w * w - x * x - y * y + z * z


@njit(cache=True)
def _qmul(a0, a1, a2, a3, b0, b1, b2, b3):
    return (a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3,
            a0 * b1 + a1 * b0 + a2 * b3 - a3 * b2,
            a0 * b2 - a1 * b3 + a2 * b0 + a3 * b1,
            a0 * b3 + a1 * b2 - a2 * b1 + a3 * b0)


@njit(cache=True, inline="always")
def _fk(fk_body, fk_dirty, body_parent, body_pos, body_quat, body_jnt, jnt_type, jnt_axis, jnt_pos, jnt_qadr,
        qpos0, body_geom, geom_pos, geom_quat, qpos, xpos, xquat, xmat, gxpos, gxmat, R):
    """Forward kinematics of the dirty bodies of `fk_body` (ascending ids: parents first), written
    into MuJoCo's `xpos/xquat/xmat` and `geom_xpos/geom_xmat` as `mj_kinematics` would (to rounding)."""
    for i in range(fk_body.shape[0]):
        if not fk_dirty[i]:
            continue
        fk_dirty[i] = False
        b = fk_body[i]
        p = body_parent[b]
        px, py, pz = body_pos[b, 0], body_pos[b, 1], body_pos[b, 2]
        X0 = xpos[p, 0] + xmat[p, 0] * px + xmat[p, 1] * py + xmat[p, 2] * pz
        X1 = xpos[p, 1] + xmat[p, 3] * px + xmat[p, 4] * py + xmat[p, 5] * pz
        X2 = xpos[p, 2] + xmat[p, 6] * px + xmat[p, 7] * py + xmat[p, 8] * pz
        q0, q1, q2, q3 = _qmul(xquat[p, 0], xquat[p, 1], xquat[p, 2], xquat[p, 3],
                               body_quat[b, 0], body_quat[b, 1], body_quat[b, 2], body_quat[b, 3])
        for k in range(body_jnt[b, 0], body_jnt[b, 0] + body_jnt[b, 1]):
            _mat_from_quat(q0, q1, q2, q3, R, 0)
            a = jnt_qadr[k]
            ang = qpos[a] - qpos0[a]
            if jnt_type[k] == 3:  # hinge
                jx, jy, jz = jnt_pos[k, 0], jnt_pos[k, 1], jnt_pos[k, 2]
                A0 = R[0] * jx + R[1] * jy + R[2] * jz + X0
                A1 = R[3] * jx + R[4] * jy + R[5] * jz + X1
                A2 = R[6] * jx + R[7] * jy + R[8] * jz + X2
                s, c = math.sin(0.5 * ang), math.cos(0.5 * ang)
                q0, q1, q2, q3 = _qmul(q0, q1, q2, q3, c, s * jnt_axis[k, 0], s * jnt_axis[k, 1], s * jnt_axis[k, 2])
                _mat_from_quat(q0, q1, q2, q3, R, 0)
                X0 = A0 - (R[0] * jx + R[1] * jy + R[2] * jz)
                X1 = A1 - (R[3] * jx + R[4] * jy + R[5] * jz)
                X2 = A2 - (R[6] * jx + R[7] * jy + R[8] * jz)
            else:  # slide (the engine admits hinge and slide joints only)
                ax, ay, az = jnt_axis[k, 0], jnt_axis[k, 1], jnt_axis[k, 2]
                X0 += (R[0] * ax + R[1] * ay + R[2] * az) * ang
                X1 += (R[3] * ax + R[4] * ay + R[5] * az) * ang
                X2 += (R[6] * ax + R[7] * ay + R[8] * az) * ang
        nq = math.sqrt(q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3)
        q0, q1, q2, q3 = q0 / nq, q1 / nq, q2 / nq, q3 / nq
        xpos[b, 0], xpos[b, 1], xpos[b, 2] = X0, X1, X2
        xquat[b, 0], xquat[b, 1], xquat[b, 2], xquat[b, 3] = q0, q1, q2, q3
        _mat_from_quat(q0, q1, q2, q3, R, 0)
        for t in range(9):
            xmat[b, t] = R[t]
        for g in range(body_geom[b, 0], body_geom[b, 0] + body_geom[b, 1]):
            gx, gy, gz = geom_pos[g, 0], geom_pos[g, 1], geom_pos[g, 2]
            gxpos[g, 0] = X0 + R[0] * gx + R[1] * gy + R[2] * gz
            gxpos[g, 1] = X1 + R[3] * gx + R[4] * gy + R[5] * gz
            gxpos[g, 2] = X2 + R[6] * gx + R[7] * gy + R[8] * gz
            r0, r1, r2, r3 = _qmul(q0, q1, q2, q3, geom_quat[g, 0], geom_quat[g, 1], geom_quat[g, 2], geom_quat[g, 3])
            _mat_from_quat(r0, r1, r2, r3, R, 9)
            for t in range(9):
                gxmat[g, t] = R[9 + t]


@njit(cache=True, inline="always")
def _moved(g, ref_pose, p, o, geom_vert_ptr, geom_vert, gxpos, gxmat):
    """How far (m) any point of geom `g` moved from its pose stored at `ref_pose[p, o:o+12]` to its
    current pose: the largest displacement of the vertices of its local hull (`geom_vert`, geom frame)."""
    t0 = gxpos[g, 0] - ref_pose[p, o]
    t1 = gxpos[g, 1] - ref_pose[p, o + 1]
    t2 = gxpos[g, 2] - ref_pose[p, o + 2]
    best = 0.0
    for v in range(geom_vert_ptr[g], geom_vert_ptr[g + 1]):
        x, y, z = geom_vert[v, 0], geom_vert[v, 1], geom_vert[v, 2]
        e0 = (gxmat[g, 0] - ref_pose[p, o + 3]) * x + (gxmat[g, 1] - ref_pose[p, o + 4]) * y + (gxmat[g, 2] - ref_pose[p, o + 5]) * z + t0
        e1 = (gxmat[g, 3] - ref_pose[p, o + 6]) * x + (gxmat[g, 4] - ref_pose[p, o + 7]) * y + (gxmat[g, 5] - ref_pose[p, o + 8]) * z + t1
        e2 = (gxmat[g, 6] - ref_pose[p, o + 9]) * x + (gxmat[g, 7] - ref_pose[p, o + 10]) * y + (gxmat[g, 8] - ref_pose[p, o + 11]) * z + t2
        d2 = e0 * e0 + e1 * e1 + e2 * e2
        if d2 > best:
            best = d2
    return math.sqrt(best) * (1.0 + 1e-12) + 1e-15


@njit(cache=True, inline="always")
def _obb_gap(g, h, gxpos, gxmat, aabb):
    """A lower bound (m) on the distance between geoms `g` and `h`: the largest separation of their
    oriented bounding boxes (MuJoCo's `geom_aabb`, geom frame) over the 15 axes of the separating
    axis test. Negative when the boxes overlap. (Scalars only: no allocation in the hot loop.)"""
    A = gxmat[g]
    B = gxmat[h]
    ga, ha = aabb[g], aabb[h]
    d0 = (gxpos[h, 0] + B[0] * ha[0] + B[1] * ha[1] + B[2] * ha[2]) - (gxpos[g, 0] + A[0] * ga[0] + A[1] * ga[1] + A[2] * ga[2])
    d1 = (gxpos[h, 1] + B[3] * ha[0] + B[4] * ha[1] + B[5] * ha[2]) - (gxpos[g, 1] + A[3] * ga[0] + A[4] * ga[1] + A[5] * ga[2])
    d2 = (gxpos[h, 2] + B[6] * ha[0] + B[7] * ha[1] + B[8] * ha[2]) - (gxpos[g, 2] + A[6] * ga[0] + A[7] * ga[1] + A[8] * ga[2])
    ea0, ea1, ea2 = ga[3], ga[4], ga[5]
    eb0, eb1, eb2 = ha[3], ha[4], ha[5]
    # C[i][j] = a_i . b_j, with a_i, b_j the boxes' axes (columns of the rotation matrices)
    c00 = A[0] * B[0] + A[3] * B[3] + A[6] * B[6]
    c01 = A[0] * B[1] + A[3] * B[4] + A[6] * B[7]
    c02 = A[0] * B[2] + A[3] * B[5] + A[6] * B[8]
    c10 = A[1] * B[0] + A[4] * B[3] + A[7] * B[6]
    c11 = A[1] * B[1] + A[4] * B[4] + A[7] * B[7]
    c12 = A[1] * B[2] + A[4] * B[5] + A[7] * B[8]
    c20 = A[2] * B[0] + A[5] * B[3] + A[8] * B[6]
    c21 = A[2] * B[1] + A[5] * B[4] + A[8] * B[7]
    c22 = A[2] * B[2] + A[5] * B[5] + A[8] * B[8]
    a00, a01, a02, a10, a11, a12, a20, a21, a22 = (abs(c00), abs(c01), abs(c02), abs(c10), abs(c11), abs(c12),
                                                   abs(c20), abs(c21), abs(c22))
    t0 = d0 * A[0] + d1 * A[3] + d2 * A[6]
    t1 = d0 * A[1] + d1 * A[4] + d2 * A[7]
    t2 = d0 * A[2] + d1 * A[5] + d2 * A[8]
    u0 = d0 * B[0] + d1 * B[3] + d2 * B[6]
    u1 = d0 * B[1] + d1 * B[4] + d2 * B[7]
    u2 = d0 * B[2] + d1 * B[5] + d2 * B[8]
    best = abs(t0) - (ea0 + eb0 * a00 + eb1 * a01 + eb2 * a02)
    best = max(best, abs(t1) - (ea1 + eb0 * a10 + eb1 * a11 + eb2 * a12))
    best = max(best, abs(t2) - (ea2 + eb0 * a20 + eb1 * a21 + eb2 * a22))
    best = max(best, abs(u0) - (eb0 + ea0 * a00 + ea1 * a10 + ea2 * a20))
    best = max(best, abs(u1) - (eb1 + ea0 * a01 + ea1 * a11 + ea2 * a21))
    best = max(best, abs(u2) - (eb2 + ea0 * a02 + ea1 * a12 + ea2 * a22))
    # a_i x b_j: separation |t_{i+2} C_{i+1,j} - t_{i+1} C_{i+2,j}| - radii, over |a_i x b_j|
    best = max(best, _edge_gap(t2 * c10 - t1 * c20, ea1 * a20 + ea2 * a10, eb1 * a02 + eb2 * a01, c00))
    best = max(best, _edge_gap(t2 * c11 - t1 * c21, ea1 * a21 + ea2 * a11, eb0 * a02 + eb2 * a00, c01))
    best = max(best, _edge_gap(t2 * c12 - t1 * c22, ea1 * a22 + ea2 * a12, eb0 * a01 + eb1 * a00, c02))
    best = max(best, _edge_gap(t0 * c20 - t2 * c00, ea0 * a20 + ea2 * a00, eb1 * a12 + eb2 * a11, c10))
    best = max(best, _edge_gap(t0 * c21 - t2 * c01, ea0 * a21 + ea2 * a01, eb0 * a12 + eb2 * a10, c11))
    best = max(best, _edge_gap(t0 * c22 - t2 * c02, ea0 * a22 + ea2 * a02, eb0 * a11 + eb1 * a10, c12))
    best = max(best, _edge_gap(t1 * c00 - t0 * c10, ea0 * a10 + ea1 * a00, eb1 * a22 + eb2 * a21, c20))
    best = max(best, _edge_gap(t1 * c01 - t0 * c11, ea0 * a11 + ea1 * a01, eb0 * a22 + eb2 * a20, c21))
    best = max(best, _edge_gap(t1 * c02 - t0 * c12, ea0 * a12 + ea1 * a02, eb0 * a21 + eb1 * a20, c22))
    return best - 1e-12


@njit(cache=True)
def _edge_gap(proj, ra, rb, cij):
    """Separation along a_i x b_j (|a_i x b_j| = sqrt(1 - C_ij^2)); none for (nearly) parallel axes."""
    s2 = 1.0 - cij * cij
    if s2 < 1e-12:
        return -np.inf
    return (abs(proj) - ra - rb) / math.sqrt(s2)


@njit(cache=True, inline="always")
def _support(g, sep, p, geom_vert_ptr, geom_vert, gxpos, gxmat):
    """max over the points of geom `g` (current pose) of n.x, n = sep[p, :3] (world frame, m)."""
    n0, n1, n2 = sep[p, 0], sep[p, 1], sep[p, 2]
    # n in g's frame, then the largest projection of its hull points
    l0 = gxmat[g, 0] * n0 + gxmat[g, 3] * n1 + gxmat[g, 6] * n2
    l1 = gxmat[g, 1] * n0 + gxmat[g, 4] * n1 + gxmat[g, 7] * n2
    l2 = gxmat[g, 2] * n0 + gxmat[g, 5] * n1 + gxmat[g, 8] * n2
    best = -np.inf
    for v in range(geom_vert_ptr[g], geom_vert_ptr[g + 1]):
        x = l0 * geom_vert[v, 0] + l1 * geom_vert[v, 1] + l2 * geom_vert[v, 2]
        if x > best:
            best = x
    return best + n0 * gxpos[g, 0] + n1 * gxpos[g, 1] + n2 * gxpos[g, 2] + 1e-12


@njit(cache=True, inline="always")
def _support_exact(g, sep, p, geom_kind, geom_size, geom_vert_ptr, geom_vert, gxpos, gxmat):
    """`_support` with the exact support function of a sphere, capsule, cylinder or ellipsoid
    (`geom_kind[g]` its MuJoCo type; other geoms: their hull points, exact for boxes and meshes), so
    the plane bound is tight for round finger links; slightly enlarged (1e-12 relative and absolute)."""
    kind = geom_kind[g]
    if kind != 2 and kind != 3 and kind != 5 and kind != 4:
        return _support(g, sep, p, geom_vert_ptr, geom_vert, gxpos, gxmat)
    n0, n1, n2 = sep[p, 0], sep[p, 1], sep[p, 2]
    l0 = gxmat[g, 0] * n0 + gxmat[g, 3] * n1 + gxmat[g, 6] * n2
    l1 = gxmat[g, 1] * n0 + gxmat[g, 4] * n1 + gxmat[g, 7] * n2
    l2 = gxmat[g, 2] * n0 + gxmat[g, 5] * n1 + gxmat[g, 8] * n2
    nn = math.sqrt(n0 * n0 + n1 * n1 + n2 * n2)
    if kind == 2:  # sphere
        ext = geom_size[g, 0] * nn
    elif kind == 3:  # capsule: segment along local z (half-length size[1]) swept by radius size[0]
        ext = geom_size[g, 0] * nn + geom_size[g, 1] * abs(l2)
    elif kind == 5:  # cylinder: disc of radius size[0], half-height size[1]
        ext = geom_size[g, 0] * math.sqrt(l0 * l0 + l1 * l1) + geom_size[g, 1] * abs(l2)
    else:  # ellipsoid
        a, b, c = geom_size[g, 0] * l0, geom_size[g, 1] * l1, geom_size[g, 2] * l2
        ext = math.sqrt(a * a + b * b + c * c)
    return ext * (1.0 + 1e-12) + n0 * gxpos[g, 0] + n1 * gxpos[g, 1] + n2 * gxpos[g, 2] + 1e-12


@njit(cache=True, inline="always")
def _support_neg(h, sep, p, geom_vert_ptr, geom_vert, gxpos, gxmat):
    """max over the points of geom `h` of -n.y, n = sep[p, :3]: so h lies in {y: n.y >= -result}."""
    sep[p, 0], sep[p, 1], sep[p, 2] = -sep[p, 0], -sep[p, 1], -sep[p, 2]
    r = _support(h, sep, p, geom_vert_ptr, geom_vert, gxpos, gxmat)
    sep[p, 0], sep[p, 1], sep[p, 2] = -sep[p, 0], -sep[p, 1], -sep[p, 2]
    return r


@njit(cache=True, inline="always")
def _group_gap(bg, bh, group_f, G, xpos, xmat):
    """A lower bound (m) on the distance between any geom of group `G` on body `bg` and any on `bh`:
    the gap between the two spheres of `group_f[G]` (centres in the bodies' frames) at the bodies'
    current poses."""
    c0, c1, c2 = group_f[G, 0], group_f[G, 1], group_f[G, 2]
    e0, e1, e2 = group_f[G, 4], group_f[G, 5], group_f[G, 6]
    dx = (xpos[bg, 0] + xmat[bg, 0] * c0 + xmat[bg, 1] * c1 + xmat[bg, 2] * c2) - (
        xpos[bh, 0] + xmat[bh, 0] * e0 + xmat[bh, 1] * e1 + xmat[bh, 2] * e2)
    dy = (xpos[bg, 1] + xmat[bg, 3] * c0 + xmat[bg, 4] * c1 + xmat[bg, 5] * c2) - (
        xpos[bh, 1] + xmat[bh, 3] * e0 + xmat[bh, 4] * e1 + xmat[bh, 5] * e2)
    dz = (xpos[bg, 2] + xmat[bg, 6] * c0 + xmat[bg, 7] * c1 + xmat[bg, 8] * c2) - (
        xpos[bh, 2] + xmat[bh, 6] * e0 + xmat[bh, 7] * e1 + xmat[bh, 8] * e2)
    return math.sqrt(dx * dx + dy * dy + dz * dz) - group_f[G, 3] - group_f[G, 7] - 1e-12


@njit(cache=True, inline="always")
def _cache_find(p, q, pair_kidx, cache_q, used):
    """The entry of pair `p`'s answer cache taken at exactly the current values of the pair's joints
    (`q[pair_kidx[p]]`), or -1."""
    for c in range(used):
        hit = True
        for t in range(pair_kidx.shape[1]):
            k = pair_kidx[p, t]
            if k < 0:
                break
            if q[k] != cache_q[p, c, t]:
                hit = False
                break
        if hit:
            return c
    return -1


@njit(cache=True)
def _collider_penetrates(fn, M, D, con, con_addr, g1, g2, margin, boxbox, outside_fn, geom_size, box_scratch,
                         box_addr, gxpos_addr, gxmat_addr, good):
    """Whether the pair's narrow-phase collider (`mjCOLLISIONFUNC`, geoms `g1`, `g2` in collider order)
    reports a contact with distance < 0 that `mj_collideGeoms` keeps. For box-box (`boxbox`) that is
    after MuJoCo's post-filter: a contact outside one box (by 1 %, sizes + margin) and not inside the
    other is dropped, and of contacts at identical positions only the last is kept."""
    nc = call_collider(fn, M, D, con_addr, g1, g2, margin)
    if not boxbox:
        for c in range(nc):
            if con[c, 0] < 0:
                return True
        return False
    for c in range(nc):
        good[c] = True
        point = con_addr + 8 * (con.shape[1] * c + 1)
        for t in range(3):
            box_scratch[t] = geom_size[g1, t] + margin
        out1 = call_outside_box(outside_fn, point, gxpos_addr + 24 * g1, gxmat_addr + 72 * g1, box_addr, 1.01)
        for t in range(3):
            box_scratch[t] = geom_size[g2, t] + margin
        out2 = call_outside_box(outside_fn, point, gxpos_addr + 24 * g2, gxmat_addr + 72 * g2, box_addr, 1.01)
        if (out1 == 1 and out2 != -1) or (out2 == 1 and out1 != -1):
            good[c] = False
    for i in range(nc - 1):
        if not good[i]:
            continue
        for j in range(i + 1, nc):
            if good[j] and con[i, 1] == con[j, 1] and con[i, 2] == con[j, 2] and con[i, 3] == con[j, 3]:
                good[i] = False
                break
    for c in range(nc):
        if good[c] and con[c, 0] < 0:
            return True
    return False

@njit(cache=True)
def _mujoco_filters_pass(r, flt_i, flt_f, flt_path, gxpos, geom_rbound, obb_fn, obb_addr, obb_init):
    """Whether `mj_collision` hands filter row `r`'s geom pair to its collider at the current poses
    (those of `mj_kinematics`: `xipos`/`ximat` are read): MuJoCo's bounding-sphere filter
    (`mj_filterSphere`, the same arithmetic) and, for a body pair that goes through the midphase,
    MuJoCo's own `mj_collideOBB` on every node pair of the pair's path down the two bodies' BVH
    trees (`mj_collideTree`), then on the two geoms' boxes. (A pair exactly at contact, where the
    collider's tolerance reports a penetration of ~1e-11 m, can fail these box tests: the reference
    then sees no contact, and neither must the engine.)

    flt_i[r]: [mode (0 sphere filter only, 1 midphase, 2 never), lower body, upper body, geom of the
    lower body, geom of the upper body, path start, path end]; flt_f[r]: [geom margin, body margin];
    flt_path (Q, 2): absolute BVH node ids of each node pair on a path. obb_addr: addresses of
    bvh_aabb, geom_aabb, xipos, ximat, geom_xpos, geom_xmat, product (36), offset (12) scratch,
    obb_init (1,) uint8 scratch."""
    mode = flt_i[r, 0]
    if mode == 2:
        return False
    n1, n2 = flt_i[r, 3], flt_i[r, 4]
    margin = flt_f[r, 0]
    if geom_rbound[n1] > 0 and geom_rbound[n2] > 0:
        d0 = gxpos[n1, 0] - gxpos[n2, 0]
        d1 = gxpos[n1, 1] - gxpos[n2, 1]
        d2 = gxpos[n1, 2] - gxpos[n2, 2]
        bound = geom_rbound[n1] + geom_rbound[n2] + margin
        if d0 * d0 + d1 * d1 + d2 * d2 > bound * bound:
            return False
    if mode == 0:
        return True
    b1, b2 = flt_i[r, 1], flt_i[r, 2]
    init_addr = obb_init.ctypes.data
    for t in range(flt_i[r, 5], flt_i[r, 6]):
        obb_init[0] = 1
        if call_collide_obb(obb_fn, obb_addr[0] + 48 * flt_path[t, 0], obb_addr[0] + 48 * flt_path[t, 1],
                            obb_addr[2] + 24 * b1, obb_addr[3] + 72 * b1, obb_addr[2] + 24 * b2,
                            obb_addr[3] + 72 * b2, flt_f[r, 1], obb_addr[6], obb_addr[7], init_addr) == 0:
            return False
    obb_init[0] = 1
    return call_collide_obb(obb_fn, obb_addr[1] + 48 * n1, obb_addr[1] + 48 * n2, obb_addr[4] + 24 * n1,
                            obb_addr[5] + 72 * n1, obb_addr[4] + 24 * n2, obb_addr[5] + 72 * n2, margin,
                            0, 0, init_addr) != 0
