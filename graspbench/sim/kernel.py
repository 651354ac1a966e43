"""The closing engine's compiled kernel: Simox's `closeActors` for many hand poses, in numba.

Exactly the reference loop of `graspbench.sim.closing` (`method="naive"`): actor order, J0 before
J1, a step that hits is reverted, rounds while a round took more than 2 iterations, contacts = links
whose last step hit. Only *how* a check is answered differs. A check of actor `a` asks "does any
geom pair that `mj_collision` would test, with one geom of `a`, penetrate?" (and which of `a`'s
links penetrate the object). Per pair, cheapest first (the per-pair tests are in
`graspbench.sim.kernel_pairs`):

1. the pair's answer at the very same joint values: the last exact one (a reverted step is retried
   each iteration), or one of the pair's last `k + 1` distinct answers in this closing (`k`: its joints;
   while a joint is blocked its actor's other steps revisit the same few configurations every
   iteration; on the LEAP hand this answers ~60 % of the distance and ~87 % of the collider queries);
2. a lower bound on its distance: the last exact distance less `Σ_k |Δq_k|·charge_k` (`charge` =
   how fast a unit of joint `k` can shrink the pair's distance, from `HandScene._joint_geom_radius`),
   or how far the geoms' points moved, or the gap to a plane that bounds a static geom (with the exact
   support function of round finger geoms: sphere, capsule, cylinder, ellipsoid);
   above `CLEAR` the pair certainly does not penetrate; for a pair penetrating at its reference (by
   `mj_geomDistance`), that distance *plus* the motion bounds it from above: below `-CLEAR` it
   certainly still penetrates (a penetration depth is 1-Lipschitz in the points' motion);
3. the bounding-sphere distance and `mj_geomDistance` at poses from the kernel's own forward
   kinematics of the moved links: beyond ±`CLEAR` the sign is certain (the own kinematics differs
   from `mj_kinematics` by rounding, ~1e-16 m);
4. within ±`CLEAR` of contact: `mj_kinematics`, MuJoCo's own filters of `mj_collision` for the pair
   (the bounding-sphere test and, for bodies with several geoms, the midphase `mj_collideOBB` tests
   down both bodies' BVH trees: `_mujoco_filters_pass`), and the pair's own narrow-phase collider
   (`mjCOLLISIONFUNC`, called as `mj_collideGeoms` calls it: geoms ordered by type, the pair's
   margin) — the reference's own computation, bit for bit. (The filters matter at exact contact: a
   mesh face resting on a face, where the collider's tolerance reports ~1e-11 m of penetration and
   the midphase's boxes drop the pair; the broad phase's sweep-and-prune, on float32 bounds of whole
   bodies' bounding spheres, is not replicated: it could differ only where two bodies' sphere boxes
   meet within ~1e-7 m while their geoms touch.)

A step of a joint also rewrites its coupled joints (`graspbench.hands.couplings.apply_followers`,
the reference's own function), and the distance charges include them (each weighted by its
coupling's gain bound). A box-box pair's collider answer goes through MuJoCo's box-box post-filter
(`_collider_penetrates`), and such a pair is never declared penetrating from a distance alone.

Hand-hand pairs are grouped by body pair: a sphere around each body's geoms of the group (around
their hull points) bounds every pair's distance from below, and while the spheres are apart (with the
same window arithmetic as a pair, at the group's largest rate) none of the group's pairs is looked at
(the LEAP hand has 1372 hand-hand geom pairs in 94 groups, ~15 mesh pairs each; a check's answer does
not depend on the order of its pairs). Whole checks are skipped while every pair of the actor is
certainly clear for the coming iterations (each joint steps at most once per iteration). Contacts are computed at the final joints
after `mj_kinematics`, with the reference's `mj_geomDistance` calls; a touching pair (distance
≤ 1e-6, whose normal the reference takes from MuJoCo's contact frame) is flagged for the Python
reference to compute.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from graspbench.hands.couplings import apply_followers
from graspbench.sim.kernel_pairs import (_cache_find, _collider_penetrates, _fk, _group_gap, _moved,
                                         _mujoco_filters_pass, _obb_gap, _support_exact, _support_neg)
from graspbench.sim.mjffi import call_geom_distance, call_model_data

CLEAR = 1e-5  # m: a pair whose distance bound is above this certainly does not penetrate
DIST_CAP = 0.05  # m: distances are asked for up to this
_NEVER = -(1 << 60)
_FOREVER = 1 << 40


@njit(cache=True)
def close_batch(fn, M, D, qpos, xpos, xquat, xmat, gxpos, gxmat, geom_rbound, geom_aabb,
                root_adr, roots, q0, qadr, lo, hi, step, actor_j,
                fk_body, body_parent, body_pos, body_quat, body_jnt, jnt_type, jnt_axis, jnt_pos, jnt_qadr, qpos0,
                body_geom, geom_pos, geom_quat, joint_fk_ptr, joint_fk, geom_vert_ptr, geom_vert,
                actor_pairs, pair_i, pair_f, pair_kidx, pair_kch, pair_fn,
                actor_groups, group_i, group_f, init_i, init_f, init_fn,
                link_geom_ptr, link_geom, object_geoms,
                check_initial, max_rounds, contact_distance, con, con_addr, fromto, fromto_addr,
                fol_i, fol_f, fol_ptr, geom_size, box_scratch, box_addr, gxpos_addr, gxmat_addr, con_good,
                flt_i, flt_f, flt_path, obb_addr, obb_init, geom_kind,
                q_out, init_out, init_link, hit_out, touch, cpoint, cnormal, cdist, need_py, stats,
                wmode, wcen, wab, wB, wrv, wm, wsq, wsj, wsi, wsd, wsh, wfin, wfq, wfqp, wfh,
                ck_idx, ck_q, ck_hit, ck_links, ck_m, act_rel_ptr, act_rel, wstart, wa, wk):
    """Close the hand from joints `q0` at each of `N` root poses.

    fn: (4,) intp, addresses of mj_kinematics, mj_geomDistance, mju_outsideBox and mj_collideOBB. M, D: mjModel*/mjData*. qpos,
    xpos, xquat, xmat, gxpos, gxmat: MuJoCo's own arrays (views). roots: (N, 7) float64, the hand's
    free-joint qpos (m, quaternion wxyz) of each closing, at qpos[root_adr:root_adr+7].
    geom_rbound (ngeom,), geom_aabb (ngeom, 6): MuJoCo's bounding spheres and boxes. q0, lo, hi,
    step: (n_joints,) float64 rad or m (lo/hi already widened by 1e-12 as in the reference); qadr:
    (n_joints,) qpos addresses. actor_j: (n_actors, 2) joint index range of each actor.
    Pairs (see `graspbench.sim.engine`): actor_pairs (n_actors, 2) range into pair_i (P, 8) int64
    [g, h, collider g1, collider g2, object pair, link, h moves, box-box], pair_f (P, 3) [rbound sum, margin, rate],
    pair_kidx/pair_kch (P, K) joints moving the pair and their distance charge (m per unit; -1 pads),
    pair_fn (P,) collider addresses. Groups of an actor's hand-hand pairs (actor_groups (n_actors, 2) range
    into group_i (G, 4) [first pair, end pair, body of g, body of h], group_f (G, 9) [centre (body frame)
    and radius of a sphere around the group's geoms of g's body, the same for h's body, the largest
    rate of its pairs]): while the spheres are apart, every pair of the group is certainly clear.
    init_*: the same for the initial-collision test (hand × object,
    [g, h, g1, g2, link, box-box]). con: (50, 10) float64 pre-contact buffer at address con_addr; fromto: (6,)
    float64 at fromto_addr. Couplings (`graspbench.sim.scene.HandScene._index_couplings`): fol_i (F, 2),
    fol_f (F, 9), fol_ptr (n_joints + 1,): a step of joint j rewrites followers fol_ptr[j]..fol_ptr[j+1]-1.
    Box-box pairs (pair_i[:, 7], init_i[:, 5]): geom_size (ngeom, 3), box_scratch (3,) at box_addr,
    gxpos_addr/gxmat_addr the addresses of geom_xpos/geom_xmat, con_good (50,) bool scratch.
    MuJoCo's own pair filters before any collider call (`_mujoco_filters_pass`): rows flt_i (P + I, 7),
    flt_f (P + I, 2) for the closing pairs then the initial pairs, flt_path (Q, 2), obb_addr (8,),
    obb_init (1,) uint8. geom_kind (ngeom,) int64: MuJoCo geom types (exact support of round geoms).
    Outputs per closing n: q_out (N, n_joints); init_out (N,) bool and
    init_link (N, n_hand_links) bool; hit_out (N, n_links) bool: links whose last step hit the object
    (the contacts' links); touch (N, n_links) bool: a contact was found within contact_distance, cpoint/cnormal (N, n_links, 3) object frame,
    cdist (N, n_links) m; need_py (N,) bool: a touching contact to be computed by the reference;
    stats (N, 16) int64: iterations, rounds, MuJoCo queries (distances and colliders), of them
    distances during checks, colliders during checks; pair evaluations (sphere test or better);
    steps; steps checked (not skipped by the clear window); pair visits in checks, of them skipped as
    certainly clear (`pair_until`); group visits, of them skipped (`grp_until`); answers from the last
    exact one at the same joints; answers by the joint-charge bound alone; motion (`_moved`) bounds
    evaluated; checks answered from the warm-start record (mode 2).

    Cross-copy warm start (`graspbench.sim.warm`): `wmode` 0 off; 1 record (one closing, the nominal
    pose): object pairs are accepted as clear (or penetrating) by a bound only with the slack that the
    displaced copies need, no window skips object pairs, and per iteration `tick` the state at its
    start is stored (wsq (T, nq) qpos, wsj (T, n_joints) joints, wsi (T, 4) [rounds, iterations so
    far, total of earlier rounds, active actors], wsd (T, n_actors), wsh (T, n_links)) with
    wm (T, KB) the least certified slack (m) of its object-pair answers less wB[k] times their reach
    (see `warm.py`; -inf where a hand-hand answer was within rounding of contact), and the final state
    (wfin (5,) [valid, rounds, total, ticks, checks recorded], wfq, wfqp, wfh); 2 resume: closing n starts at the
    stored start of iteration wstart[n] (>= 1), or at the stored final state (0), or from scratch (-1).
    wcen (3,) m world: the centre of the copies' displacements; wab (2,) [a, b] the largest
    translation (m) at the centre and rotation norm |R - I| of a copy; wrv (ngeom,) m: the radius of each
    geom's hull points about its origin.
    Per check of the record (iteration tick, joint j): ck_idx (T, n_joints) its row (-1 none) in
    ck_q (Nc, n_joints) the tentative joints, ck_hit (Nc,) its answer, ck_links (Nc, n_links) the links
    its object pairs hit, ck_m (Nc, KB) its least slack as wm. In mode 2 a check of actor a at
    (tick, j) takes the record's answer where the joints that move a's pairs (act_rel[act_rel_ptr[a]:
    act_rel_ptr[a + 1]]) equal the record's and ck_m[row, wk[n]] > wa[n] (copy n's bounds, `warm.py`)."""
    N = roots.shape[0]
    nJ = q0.shape[0]
    nA = actor_j.shape[0]
    P = pair_i.shape[0]
    K = pair_kidx.shape[1]
    nfk = fk_body.shape[0]
    kin, dist_fn, outside_fn, obb_fn = fn[0], fn[1], fn[2], fn[3]
    nF = fol_i.shape[0]
    q = np.empty(nJ)
    fk_dirty = np.zeros(nfk, dtype=np.bool_)
    R = np.empty(18)
    dref = np.empty(P)
    # per penetrating pair: an upper bound (m) on its signed distance at `ref` (its mj_geomDistance,
    # where that decided the penetration; NaN where the collider did)
    dpen = np.full(P, np.nan)
    ref = np.empty((P, K))
    state = np.zeros(P, dtype=np.int8)  # 0 unknown, 1 clear at `ref`, 2 penetrating at `ref`
    ref_pose = np.empty((P, 24))  # both geoms' poses (xpos, xmat) at `ref`
    sep = np.empty((P, 4))  # unit n (g towards h) and min over h of n.y: h lies in {y: n.y >= sep[3]}
    #                         (sep[3]: -inf none, +inf not computed yet)
    # per pair, the exact answers (distance bound, penetration, witness direction) at its last C distinct
    # joint values (ring buffer, reset per closing): a pair moved by k joints sees at most k + 1 of them
    # per iteration while its joints are blocked
    C = K + 1
    cache_q = np.empty((P, C, K))
    cache_lb = np.empty((P, C))
    cache_pen = np.zeros((P, C), dtype=np.bool_)
    cache_dir = np.empty((P, C, 4))  # unit direction, and 1.0 where one is stored
    cache_n = np.zeros(P, dtype=np.int64)
    cache_next = np.zeros(P, dtype=np.int64)
    free_until = np.empty(nA, dtype=np.int64)
    pair_until = np.empty(P, dtype=np.int64)  # a pair is certainly clear at checks up to this iteration
    grp_until = np.empty(group_i.shape[0], dtype=np.int64)  # the same for a group of pairs
    done = np.zeros(nA, dtype=np.bool_)
    rho = np.zeros(P)  # record mode: reach (m) of g about wcen at `ref`
    KB = wB.shape[0]
    wrec = wmode == 1
    nq = qpos.shape[0]
    nL = touch.shape[1]
    hit_link = np.zeros(nL, dtype=np.bool_)
    for n in range(N):
        for t in range(7):
            qpos[root_adr + t] = roots[n, t]
        for j in range(nJ):
            q[j] = q0[j]
            qpos[qadr[j]] = q0[j]
        apply_followers(qpos, fol_i, fol_f, 0, nF)
        call_model_data(kin, M, D)
        exact = True  # MuJoCo's poses are those of mj_kinematics at the current joints
        fk_dirty[:] = False
        fk_any = False
        queries = 0
        if check_initial:
            anyhit = False
            for ip in range(init_i.shape[0]):
                g, h = init_i[ip, 0], init_i[ip, 1]
                dx = gxpos[g, 0] - gxpos[h, 0]
                dy = gxpos[g, 1] - gxpos[h, 1]
                dz = gxpos[g, 2] - gxpos[h, 2]
                if math.sqrt(dx * dx + dy * dy + dz * dz) - init_f[ip, 0] > init_f[ip, 1] + 1e-9:
                    continue
                if _obb_gap(g, h, gxpos, gxmat, geom_aabb) > init_f[ip, 1] + 1e-9:
                    continue
                queries += 1
                if not _mujoco_filters_pass(P + ip, flt_i, flt_f, flt_path, gxpos, geom_rbound, obb_fn, obb_addr,
                                            obb_init):
                    continue
                if _collider_penetrates(init_fn[ip], M, D, con, con_addr, init_i[ip, 2], init_i[ip, 3], init_f[ip, 1],
                                        init_i[ip, 5], outside_fn, geom_size, box_scratch, box_addr, gxpos_addr,
                                        gxmat_addr, con_good):
                    init_link[n, init_i[ip, 4]] = True
                    anyhit = True
            if anyhit:
                init_out[n] = True
                for j in range(nJ):
                    q_out[n, j] = q0[j]
                stats[n, 2] = queries
                continue
        state[:] = 0
        cache_n[:] = 0
        cache_next[:] = 0
        free_until[:] = _NEVER
        pair_until[:] = _NEVER
        grp_until[:] = _NEVER
        tick = 0
        rounds = 0
        total = 0
        iterations = 0
        active = nA
        ncheck = 0
        resume = False
        skip = False
        if wmode == 2 and wstart[n] >= 0:
            # ---- warm start: the nominal closing's certified prefix (`graspbench.sim.warm`)
            t0 = wstart[n]
            if t0 == 0:
                skip = True
                for j in range(nJ):
                    q[j] = wfq[j]
                for i in range(nq):
                    if i < root_adr or i >= root_adr + 7:
                        qpos[i] = wfqp[i]
                for L in range(nL):
                    hit_link[L] = wfh[L]
                rounds = wfin[1]
                total = wfin[2]
            else:
                resume = True
                for j in range(nJ):
                    q[j] = wsj[t0, j]
                for i in range(nq):
                    if i < root_adr or i >= root_adr + 7:
                        qpos[i] = wsq[t0, i]
                for L in range(nL):
                    hit_link[L] = wsh[t0, L]
                for a in range(nA):
                    done[a] = wsd[t0, a]
                rounds = wsi[t0, 0]
                iterations = wsi[t0, 1]
                total = wsi[t0, 2]
                active = wsi[t0, 3]
                tick = t0 - 1
            call_model_data(kin, M, D)
            exact = True
            fk_dirty[:] = False
            fk_any = False
        while not skip:
            if resume:
                resume = False
            else:
                rounds += 1
                done[:] = False
                hit_link[:] = False
                iterations = 0
                active = nA
            while active > 0:
                if wmode == 1 and tick + 1 >= wsq.shape[0]:
                    wmode = 0  # (cannot happen: the table holds every possible iteration) no record
                    wfin[0] = -1
                if wmode == 1:  # the state at the start of iteration tick + 1
                    t1 = tick + 1
                    for i in range(nq):
                        wsq[t1, i] = qpos[i]
                    for j in range(nJ):
                        wsj[t1, j] = q[j]
                    for L in range(nL):
                        wsh[t1, L] = hit_link[L]
                    for a in range(nA):
                        wsd[t1, a] = done[a]
                    wsi[t1, 0], wsi[t1, 1], wsi[t1, 2], wsi[t1, 3] = rounds, iterations, total, active
                iterations += 1
                tick += 1
                for a in range(nA):
                    if done[a]:
                        continue
                    moved = False
                    for j in range(actor_j[a, 0], actor_j[a, 1]):
                        old = q[j]
                        v = old + step[j]
                        if v < lo[j] or v > hi[j]:
                            continue
                        q[j] = v
                        qpos[qadr[j]] = v
                        if fol_ptr[j + 1] > fol_ptr[j]:
                            apply_followers(qpos, fol_i, fol_f, fol_ptr[j], fol_ptr[j + 1])
                        exact = False
                        for t in range(joint_fk_ptr[j], joint_fk_ptr[j + 1]):
                            fk_dirty[joint_fk[t]] = True
                        fk_any = True
                        hit = False
                        stats[n, 6] += 1
                        if tick > free_until[a]:
                            stats[n, 7] += 1
                            # ---- the check of actor a at the tentative joints
                            window = _FOREVER
                            G = actor_groups[a, 0]  # the next group of hand-hand pairs
                            p = actor_pairs[a, 0] - 1
                            rc = -1
                            if wmode == 1 and ncheck < ck_q.shape[0] and tick < ck_idx.shape[0]:
                                rc = ncheck  # record this check
                                ncheck += 1
                                ck_idx[tick, j] = rc
                                for t in range(nJ):
                                    ck_q[rc, t] = q[t]
                            elif wmode == 2 and tick < ck_idx.shape[0] and ck_idx[tick, j] >= 0:
                                r0 = ck_idx[tick, j]
                                if ck_m[r0, wk[n]] > wa[n]:
                                    reuse = True
                                    for t in range(act_rel_ptr[a], act_rel_ptr[a + 1]):
                                        if q[act_rel[t]] != ck_q[r0, act_rel[t]]:
                                            reuse = False
                                            break
                                    if reuse:  # the nominal's certified answer at these joints
                                        stats[n, 15] += 1
                                        hit = ck_hit[r0]
                                        for L in range(nL):
                                            if ck_links[r0, L]:
                                                hit_link[L] = True
                                        window = 0
                                        p = actor_pairs[a, 1]  # no pair to visit
                            while True:
                                p += 1  # (here, so that `continue` moves on to the next pair)
                                if p >= actor_pairs[a, 1]:
                                    break
                                if hit and pair_i[p, 4] == 0:
                                    break  # object pairs come first: the answer is known
                                if G < actor_groups[a, 1] and p == group_i[G, 0]:
                                    # ---- a group of pairs (two bodies): apart spheres around their
                                    # geoms bound the distance of each of its pairs from below
                                    G += 1
                                    stats[n, 10] += 1
                                    if grp_until[G - 1] >= tick:
                                        stats[n, 11] += 1
                                        if grp_until[G - 1] - tick < window:
                                            window = grp_until[G - 1] - tick
                                        p = group_i[G - 1, 1] - 1  # past the group
                                        continue
                                    if fk_any:
                                        fk_any = False
                                        _fk(fk_body, fk_dirty, body_parent, body_pos, body_quat, body_jnt,
                                            jnt_type, jnt_axis, jnt_pos, jnt_qadr, qpos0, body_geom, geom_pos,
                                            geom_quat, qpos, xpos, xquat, xmat, gxpos, gxmat, R)
                                    glb = _group_gap(group_i[G - 1, 2], group_i[G - 1, 3], group_f, G - 1, xpos, xmat)
                                    if glb > CLEAR:
                                        free = _FOREVER
                                        if group_f[G - 1, 8] > 0:
                                            x = (glb - CLEAR) / group_f[G - 1, 8]
                                            free = int(math.floor(x)) - 2 if x < 1e9 else _FOREVER
                                        if free >= 1:
                                            grp_until[G - 1] = tick + free
                                        if free < window:
                                            window = free
                                        p = group_i[G - 1, 1] - 1  # past the group
                                        continue
                                stats[n, 8] += 1
                                if pair_until[p] >= tick:  # certainly clear until then (see below)
                                    stats[n, 9] += 1
                                    if pair_until[p] - tick < window:
                                        window = pair_until[p] - tick
                                    continue
                                cv = 0.0
                                rho_now = 0.0
                                thr = CLEAR
                                same = state[p] != 0
                                if same:
                                    for t in range(K):
                                        k = pair_kidx[p, t]
                                        if k < 0:
                                            break
                                        if q[k] != ref[p, t]:
                                            same = False
                                            break
                                lb = dref[p]
                                if same:
                                    stats[n, 12] += 1
                                    pen = state[p] == 2
                                    cv = dpen[p] if pen else lb
                                    rho_now = rho[p]
                                else:
                                    for t in range(K):
                                        k = pair_kidx[p, t]
                                        if k < 0:
                                            break
                                        lb -= abs(q[k] - ref[p, t]) * pair_kch[p, t]
                                    pen = False
                                    if wmode == 1 and pair_i[p, 4] == 1 and state[p] != 0:
                                        # record: the copies' slack at the pair's reach (ref + motion)
                                        rho_now = rho[p] + (dref[p] - lb)
                                        thr = CLEAR + wab[0] + wab[1] * rho_now
                                    cv = lb
                                    if state[p] != 0 and lb > thr:
                                        stats[n, 13] += 1
                                    else:
                                        if fk_any:
                                            fk_any = False
                                            _fk(fk_body, fk_dirty, body_parent, body_pos, body_quat, body_jnt,
                                                jnt_type, jnt_axis, jnt_pos, jnt_qadr, qpos0, body_geom, geom_pos,
                                                geom_quat, qpos, xpos, xquat, xmat, gxpos, gxmat, R)
                                        g, h = pair_i[p, 0], pair_i[p, 1]
                                        fresh = True
                                        if wmode == 1 and pair_i[p, 4] == 1:  # record: g's reach now
                                            ex = gxpos[g, 0] - wcen[0]
                                            ey = gxpos[g, 1] - wcen[1]
                                            ez = gxpos[g, 2] - wcen[2]
                                            rho_now = math.sqrt(ex * ex + ey * ey + ez * ez) + wrv[g]
                                            thr = CLEAR + wab[0] + wab[1] * rho_now
                                        if state[p] == 1:
                                            stats[n, 14] += 1
                                            # the last exact distance less how far the geoms' points moved since
                                            lb = dref[p] - _moved(g, ref_pose, p, 0, geom_vert_ptr, geom_vert, gxpos, gxmat)
                                            if pair_i[p, 6]:
                                                lb -= _moved(h, ref_pose, p, 12, geom_vert_ptr, geom_vert, gxpos, gxmat)
                                            elif sep[p, 3] > -np.inf:
                                                # h is static: the gap to the plane that bounds it along sep[p, :3]
                                                if sep[p, 3] == np.inf:  # that plane, once per exact answer
                                                    sep[p, 3] = -_support_neg(h, sep, p, geom_vert_ptr, geom_vert,
                                                                              gxpos, gxmat)
                                                lb2 = sep[p, 3] - _support_exact(g, sep, p, geom_kind, geom_size,
                                                                                 geom_vert_ptr, geom_vert, gxpos, gxmat)
                                                if lb2 > lb:
                                                    lb = lb2
                                            fresh = not lb > thr
                                            cv = lb
                                        elif state[p] == 2 and not pair_i[p, 7] and dpen[p] < -CLEAR:
                                            # penetrating at `ref`: its signed distance there plus how far
                                            # the geoms' points moved since bounds it from above (a
                                            # penetration depth is 1-Lipschitz in the points' motion)
                                            ub = dpen[p] + _moved(g, ref_pose, p, 0, geom_vert_ptr, geom_vert,
                                                                  gxpos, gxmat)
                                            if pair_i[p, 6]:
                                                ub += _moved(h, ref_pose, p, 12, geom_vert_ptr, geom_vert,
                                                             gxpos, gxmat)
                                            if ub < -thr:  # -CLEAR (record: less the copies' slack)
                                                pen = True
                                                fresh = False
                                                cv = ub
                                        if fresh:
                                            # ---- an exact answer for this pair
                                            stats[n, 5] += 1
                                            dx = gxpos[g, 0] - gxpos[h, 0]
                                            dy = gxpos[g, 1] - gxpos[h, 1]
                                            dz = gxpos[g, 2] - gxpos[h, 2]
                                            cd = math.sqrt(dx * dx + dy * dy + dz * dz)
                                            lb = cd - pair_f[p, 0]
                                            sep[p, 3] = -np.inf
                                            if cd > 1e-9:  # separating direction: from g's centre to h's
                                                sep[p, 0], sep[p, 1], sep[p, 2] = -dx / cd, -dy / cd, -dz / cd
                                                sep[p, 3] = 0.0
                                            if lb <= thr:
                                                lb = _obb_gap(g, h, gxpos, gxmat, geom_aabb)
                                            if lb <= thr:
                                                # this pair's answer at these very joints, if it was
                                                # computed earlier in this closing (blocked joints retry
                                                # the same few configurations every iteration)
                                                c = _cache_find(p, q, pair_kidx, cache_q, cache_n[p])
                                                if c >= 0:
                                                    lb = cache_lb[p, c]
                                                    pen = cache_pen[p, c]
                                                    if cache_dir[p, c, 3] > 0.0:
                                                        sep[p, 0], sep[p, 1], sep[p, 2] = (
                                                            cache_dir[p, c, 0], cache_dir[p, c, 1], cache_dir[p, c, 2])
                                                else:
                                                    wit = False
                                                    queries += 1
                                                    stats[n, 3] += 1
                                                    lb = call_geom_distance(dist_fn, M, D, g, h, DIST_CAP, fromto_addr)
                                                    ex = fromto[3] - fromto[0]
                                                    ey = fromto[4] - fromto[1]
                                                    ez = fromto[5] - fromto[2]
                                                    nr = math.sqrt(ex * ex + ey * ey + ez * ez)
                                                    if lb > CLEAR and lb < DIST_CAP and nr > 1e-9:
                                                        # the witness direction (any direction gives a valid bound)
                                                        sep[p, 0], sep[p, 1], sep[p, 2] = ex / nr, ey / nr, ez / nr
                                                        wit = True
                                                    if lb < -CLEAR and not pair_i[p, 7]:
                                                        pen = True
                                                    elif lb <= CLEAR:
                                                        # within rounding of contact: the reference's collider
                                                        if not exact:
                                                            call_model_data(kin, M, D)
                                                            exact = True
                                                            fk_dirty[:] = False
                                                            fk_any = False
                                                        queries += 1
                                                        stats[n, 4] += 1
                                                        pen = _mujoco_filters_pass(
                                                            p, flt_i, flt_f, flt_path, gxpos, geom_rbound, obb_fn,
                                                            obb_addr, obb_init) and _collider_penetrates(
                                                            pair_fn[p], M, D, con, con_addr, pair_i[p, 2], pair_i[p, 3],
                                                            pair_f[p, 1], pair_i[p, 7], outside_fn, geom_size,
                                                            box_scratch, box_addr, gxpos_addr, gxmat_addr, con_good)
                                                        lb = 0.0
                                                    c = cache_next[p]
                                                    cache_next[p] = c + 1 if c + 1 < cache_q.shape[1] else 0
                                                    if cache_n[p] <= c:
                                                        cache_n[p] = c + 1
                                                    for t in range(K):
                                                        k = pair_kidx[p, t]
                                                        if k < 0:
                                                            break
                                                        cache_q[p, c, t] = q[k]
                                                    cache_lb[p, c] = lb
                                                    cache_pen[p, c] = pen
                                                    cache_dir[p, c, 3] = 1.0 if wit else 0.0
                                                    if wit:
                                                        cache_dir[p, c, 0], cache_dir[p, c, 1], cache_dir[p, c, 2] = (
                                                            sep[p, 0], sep[p, 1], sep[p, 2])
                                            dpen[p] = lb if pen and lb < -CLEAR else np.nan
                                            cv = lb
                                            rho[p] = rho_now
                                            if pen:
                                                lb = -1.0
                                            if (not pen and sep[p, 3] == 0.0 and not pair_i[p, 6]
                                                    and geom_vert_ptr[h + 1] > geom_vert_ptr[h]):
                                                # the plane through h's extreme point along -sep (h lies beyond
                                                # it) is computed when first needed (h is static meanwhile)
                                                sep[p, 3] = np.inf
                                            else:
                                                sep[p, 3] = -np.inf
                                            dref[p] = lb
                                            state[p] = 2 if pen else 1
                                            for t in range(K):
                                                k = pair_kidx[p, t]
                                                if k < 0:
                                                    break
                                                ref[p, t] = q[k]
                                            for t in range(3):
                                                ref_pose[p, t] = gxpos[g, t]
                                                ref_pose[p, 12 + t] = gxpos[h, t]
                                            for t in range(9):
                                                ref_pose[p, 3 + t] = gxmat[g, t]
                                                ref_pose[p, 15 + t] = gxmat[h, t]
                                if wmode == 1:
                                    # record: the certified slack of this answer (m)
                                    sl = -CLEAR - cv if pen else cv - CLEAR
                                    if not sl > -1e300:
                                        sl = -np.inf
                                    if pair_i[p, 4] == 1:
                                        if pen and rc >= 0:
                                            ck_links[rc, pair_i[p, 5]] = True
                                        for k in range(KB):
                                            x = sl - wB[k] * rho_now
                                            if x < wm[tick, k]:
                                                wm[tick, k] = x
                                            if rc >= 0 and x < ck_m[rc, k]:
                                                ck_m[rc, k] = x
                                    elif not sl > 0.0:
                                        for k in range(KB):
                                            wm[tick, k] = -np.inf
                                            if rc >= 0:
                                                ck_m[rc, k] = -np.inf
                                if pen:
                                    hit = True
                                    if pair_i[p, 4] == 1:
                                        hit_link[pair_i[p, 5]] = True
                                else:
                                    # the pair stays clear while each of its joints takes fewer than
                                    # (lb - CLEAR) / rate more steps; checked at iteration tick + k, a
                                    # joint has stepped at most k + 1 times since now
                                    free = _FOREVER
                                    if pair_f[p, 2] > 0:
                                        x = (lb - CLEAR) / pair_f[p, 2]
                                        free = int(math.floor(x)) - 2 if x < 1e9 else _FOREVER
                                    if wmode == 1 and pair_i[p, 4] == 1:
                                        free = 0  # record: every object pair answered at every check
                                    if free >= 1:
                                        pair_until[p] = tick + free
                                    if free < window:
                                        window = free
                            if not hit and window >= 1:
                                free_until[a] = tick + window
                            if rc >= 0:
                                ck_hit[rc] = hit
                        if hit:
                            q[j] = old
                            qpos[qadr[j]] = old
                            if fol_ptr[j + 1] > fol_ptr[j]:
                                apply_followers(qpos, fol_i, fol_f, fol_ptr[j], fol_ptr[j + 1])
                            exact = False
                            for t in range(joint_fk_ptr[j], joint_fk_ptr[j + 1]):
                                fk_dirty[joint_fk[t]] = True
                            fk_any = True
                        else:
                            moved = True
                    if not moved:
                        done[a] = True
                        active -= 1
            total += iterations
            if iterations <= 2 or rounds >= max_rounds:
                break
        if wrec and not init_out[n]:
            wfin[3], wfin[4] = tick, ncheck  # (what the caller resets)
        if wmode == 1 and not init_out[n]:
            wfin[0], wfin[1], wfin[2] = 1, rounds, total
            for j in range(nJ):
                wfq[j] = q[j]
            for i in range(nq):
                wfqp[i] = qpos[i]
            for L in range(nL):
                wfh[L] = hit_link[L]
        for j in range(nJ):
            q_out[n, j] = q[j]
        # ---- contacts of the links whose last step hit, as `HandScene.contacts_of_links`
        call_model_data(kin, M, D)
        exact = True
        fk_dirty[:] = False
        fk_any = False
        for L in range(nL):
            if not hit_link[L]:
                continue
            found = False
            touching = False
            best = 0.0
            for t in range(link_geom_ptr[L], link_geom_ptr[L + 1]):
                g = link_geom[t]
                for u in range(object_geoms.shape[0]):
                    h = object_geoms[u]
                    dx = gxpos[g, 0] - gxpos[h, 0]
                    dy = gxpos[g, 1] - gxpos[h, 1]
                    dz = gxpos[g, 2] - gxpos[h, 2]
                    limit = best if found else contact_distance  # farther cannot win (or count)
                    if math.sqrt(dx * dx + dy * dy + dz * dz) - geom_rbound[g] - geom_rbound[h] > limit + 1e-6:
                        continue  # mj_geomDistance would answer `contact_distance`, or lose to `best`
                    if _obb_gap(g, h, gxpos, gxmat, geom_aabb) > limit + 1e-6:
                        continue
                    queries += 1
                    dist = call_geom_distance(dist_fn, M, D, g, h, contact_distance, fromto_addr)
                    if dist >= contact_distance or (found and not dist < best):
                        continue
                    found = True
                    best = dist
                    ex = fromto[3] - fromto[0]
                    ey = fromto[4] - fromto[1]
                    ez = fromto[5] - fromto[2]
                    nr = math.sqrt(ex * ex + ey * ey + ez * ez)
                    cpoint[n, L, 0], cpoint[n, L, 1], cpoint[n, L, 2] = fromto[3], fromto[4], fromto[5]
                    cdist[n, L] = dist
                    touching = not (dist > 1e-6 and nr > 1e-9)
                    if not touching:
                        cnormal[n, L, 0], cnormal[n, L, 1], cnormal[n, L, 2] = ex / nr, ey / nr, ez / nr
            if found:
                touch[n, L] = True
                if touching:
                    need_py[n] = True  # its normal is MuJoCo's contact frame: the reference computes it
        for L in range(nL):
            hit_out[n, L] = hit_link[L]
        stats[n, 0] = total
        stats[n, 1] = rounds
        stats[n, 2] = queries
