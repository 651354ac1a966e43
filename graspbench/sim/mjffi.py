"""MuJoCo's C functions, callable from numba-compiled code.

The closing engine's kernel (`graspbench.sim.kernel`) runs in nopython mode and calls three of
MuJoCo's C entry points directly — `mj_kinematics`, `mj_geomDistance`, and the pair-wise narrow-phase
colliders of `mjCOLLISIONFUNC` (the very functions `mj_collision` calls for each geom pair) — on the
`mjModel*`/`mjData*` behind a `mujoco.MjModel`/`MjData` (`._address`). Function addresses come from the
`libmujoco` shipped inside the `mujoco` package (the library the bindings themselves use) and are
passed to the kernel as integers, so compiled code can be cached on disk (no address is baked in).
"""

from __future__ import annotations

import ctypes
import functools
from pathlib import Path

import mujoco
from llvmlite import ir
from numba import types
from numba.extending import intrinsic

_I8P = ir.IntType(8).as_pointer()
_I32 = ir.IntType(32)
_DBL = ir.DoubleType()


@functools.lru_cache(maxsize=1)
def library() -> ctypes.CDLL:
    """The `libmujoco` of the installed `mujoco` package (already loaded by the bindings)."""
    folder = Path(mujoco.__file__).parent
    candidates = sorted(folder.glob("libmujoco.so*")) + sorted(folder.glob("libmujoco*.dylib")) + sorted(
        folder.glob("mujoco*.dll"))
    if not candidates:
        raise ImportError(f"no libmujoco next to {mujoco.__file__}: the closing engine needs MuJoCo's C library")
    return ctypes.CDLL(str(candidates[0]))


def address(name: str) -> int:
    """Address of an exported MuJoCo function."""
    return int(ctypes.cast(getattr(library(), name), ctypes.c_void_p).value)


def collision_function(type1: int, type2: int) -> int:
    """Address of `mjCOLLISIONFUNC[type1][type2]` (0 where MuJoCo has no collider for the pair)."""
    n = int(mujoco.mjtGeom.mjNGEOMTYPES)
    table = (ctypes.c_void_p * (n * n)).in_dll(library(), "mjCOLLISIONFUNC")
    return int(table[type1 * n + type2] or 0)


@intrinsic
def call_model_data(typingctx, fn, m, d):
    """`void fn(const mjModel*, mjData*)`, e.g. `mj_kinematics`."""
    sig = types.void(types.intp, types.intp, types.intp)

    def codegen(context, builder, signature, args):
        fnty = ir.FunctionType(ir.VoidType(), [_I8P, _I8P])
        f = builder.inttoptr(args[0], fnty.as_pointer())
        builder.call(f, [builder.inttoptr(args[1], _I8P), builder.inttoptr(args[2], _I8P)])
        return context.get_dummy_value()

    return sig, codegen


@intrinsic
def call_geom_distance(typingctx, fn, m, d, g1, g2, distmax, fromto):
    """`mjtNum mj_geomDistance(const mjModel*, mjData*, int g1, int g2, mjtNum distmax, mjtNum fromto[6])`;
    `fromto` is an address (0 for NULL)."""
    sig = types.float64(types.intp, types.intp, types.intp, types.int64, types.int64, types.float64, types.intp)

    def codegen(context, builder, signature, args):
        fnty = ir.FunctionType(_DBL, [_I8P, _I8P, _I32, _I32, _DBL, _I8P])
        f = builder.inttoptr(args[0], fnty.as_pointer())
        return builder.call(f, [builder.inttoptr(args[1], _I8P), builder.inttoptr(args[2], _I8P),
                                builder.trunc(args[3], _I32), builder.trunc(args[4], _I32), args[5],
                                builder.inttoptr(args[6], _I8P)])

    return sig, codegen


@intrinsic
def call_collider(typingctx, fn, m, d, con, g1, g2, margin):
    """`int mjfCollision(const mjModel*, mjData*, mjPreContact* con, int g1, int g2, mjtNum margin)`:
    writes up to `mjMAXCONPAIR` pre-contacts (dist, pos[3], normal[3], tangent[3]) at `con` and
    returns their number."""
    sig = types.int64(types.intp, types.intp, types.intp, types.intp, types.int64, types.int64, types.float64)

    def codegen(context, builder, signature, args):
        fnty = ir.FunctionType(_I32, [_I8P, _I8P, _I8P, _I32, _I32, _DBL])
        f = builder.inttoptr(args[0], fnty.as_pointer())
        r = builder.call(f, [builder.inttoptr(args[1], _I8P), builder.inttoptr(args[2], _I8P),
                             builder.inttoptr(args[3], _I8P), builder.trunc(args[4], _I32),
                             builder.trunc(args[5], _I32), args[6]])
        return builder.sext(r, ir.IntType(64))

    return sig, codegen


# mjPreContact (mjdata.h): dist, pos[3], normal[3], tangent[3] — ten mjtNum per pre-contact.
PRECONTACT_DOUBLES = 10
MAXCONPAIR = 50


@intrinsic
def call_outside_box(typingctx, fn, point, pos, mat, size, inflate):
    """`int mju_outsideBox(const mjtNum point[3], const mjtNum pos[3], const mjtNum mat[9],
    const mjtNum size[3], mjtNum inflate)`: 1 outside the inflated box, -1 inside the deflated one,
    0 between (the test `mj_collideGeoms` filters box-box contacts with); arguments are addresses."""
    sig = types.int64(types.intp, types.intp, types.intp, types.intp, types.intp, types.float64)

    def codegen(context, builder, signature, args):
        fnty = ir.FunctionType(_I32, [_I8P, _I8P, _I8P, _I8P, _DBL])
        f = builder.inttoptr(args[0], fnty.as_pointer())
        r = builder.call(f, [builder.inttoptr(args[1], _I8P), builder.inttoptr(args[2], _I8P),
                             builder.inttoptr(args[3], _I8P), builder.inttoptr(args[4], _I8P), args[5]])
        return builder.sext(r, ir.IntType(64))

    return sig, codegen


@intrinsic
def call_collide_obb(typingctx, fn, aabb1, aabb2, xpos1, xmat1, xpos2, xmat2, margin, product, offset, initialize):
    """`int mj_collideOBB(const mjtNum aabb1[6], const mjtNum aabb2[6], const mjtNum xpos1[3],
    const mjtNum xmat1[9], const mjtNum xpos2[3], const mjtNum xmat2[9], mjtNum margin,
    mjtNum product[36], mjtNum offset[12], mjtByte* initialize)`: whether two oriented boxes overlap
    (MuJoCo's midphase test); arguments are addresses (0 for NULL) but `margin`."""
    sig = types.int64(types.intp, types.intp, types.intp, types.intp, types.intp, types.intp, types.intp,
                      types.float64, types.intp, types.intp, types.intp)

    def codegen(context, builder, signature, args):
        fnty = ir.FunctionType(_I32, [_I8P] * 6 + [_DBL] + [_I8P] * 3)
        f = builder.inttoptr(args[0], fnty.as_pointer())
        ptrs = [builder.inttoptr(a, _I8P) for a in args[1:7]]
        rest = [builder.inttoptr(a, _I8P) for a in args[8:11]]
        r = builder.call(f, ptrs + [args[7]] + rest)
        return builder.sext(r, ir.IntType(64))

    return sig, codegen
