"""Calls into a C library from a compiled kernel, by the function's address.

numba calls a ctypes function from nopython code, but bakes its address into the machine code,
so such a kernel cannot be cached on disk.  These intrinsics take the address as an argument
instead (``ctypes.cast(lib.f, ctypes.c_void_p).value``): the kernel is cached, and the library
it calls can be any build loaded in this process.  One intrinsic per C signature the loops use
(the emulated board's entry points, dsp_c/host/mc_fw_hal_emu.c).
"""

from __future__ import annotations

from llvmlite import ir
from numba import types
from numba.extending import intrinsic

_I64, _I32 = ir.IntType(64), ir.IntType(32)
_VOIDP = ir.IntType(8).as_pointer()


def _fn(builder, addr, ret, params):
    return builder.inttoptr(addr, ir.FunctionType(ret, params).as_pointer())


@intrinsic
def call_i64_p_i64_i64_i64_i64(typingctx, fn, p, a, b, c, d):
    """``int64_t f(void *p, int64_t a, int64_t b, int64_t c, int64_t d)`` at address ``fn``."""
    sig = types.int64(types.int64, types.int64, types.int64, types.int64, types.int64, types.int64)

    def codegen(context, builder, signature, args):
        f = _fn(builder, args[0], _I64, [_VOIDP, _I64, _I64, _I64, _I64])
        return builder.call(f, [builder.inttoptr(args[1], _VOIDP), *args[2:]])

    return sig, codegen


@intrinsic
def call_i32_p_i64_i64(typingctx, fn, p, a, b):
    """``int32_t f(void *p, int64_t a, int64_t b)`` at address ``fn``."""
    sig = types.int32(types.int64, types.int64, types.int64, types.int64)

    def codegen(context, builder, signature, args):
        f = _fn(builder, args[0], _I32, [_VOIDP, _I64, _I64])
        return builder.call(f, [builder.inttoptr(args[1], _VOIDP), args[2], args[3]])

    return sig, codegen


@intrinsic
def call_u32_p_words_u32(typingctx, fn, p, words, n):
    """``uint32_t f(const void *p, int64_t *words, uint32_t n)`` at address ``fn``, ``words`` a
    C-contiguous int64 array."""
    if not (isinstance(words, types.Array) and words.dtype == types.int64 and words.layout == "C"):
        return None
    sig = types.uint32(types.int64, types.int64, words, types.uint32)

    def codegen(context, builder, signature, args):
        f = _fn(builder, args[0], _I32, [_VOIDP, _I64.as_pointer(), _I32])
        data = context.make_array(signature.args[2])(context, builder, args[2]).data
        return builder.call(f, [builder.inttoptr(args[1], _VOIDP), data, args[3]])

    return sig, codegen


@intrinsic
def call_v_p_u64_7w_u32(typingctx, fn, p, t, a, b, c, d, e, f, g, n):
    """``void f(void *p, uint64_t t, int64_t *a, ..., int64_t *g, uint32_t n)`` at address ``fn``,
    ``a`` .. ``g`` C-contiguous int64 arrays (any dimension)."""
    arrays = (a, b, c, d, e, f, g)
    if not all(isinstance(x, types.Array) and x.dtype == types.int64 and x.layout == "C" for x in arrays):
        return None
    sig = types.void(types.int64, types.int64, types.int64, *arrays, types.uint32)

    def codegen(context, builder, signature, args):
        h = _fn(builder, args[0], ir.VoidType(), [_VOIDP, _I64, *([_I64.as_pointer()] * 7), _I32])
        data = [context.make_array(signature.args[3 + i])(context, builder, args[3 + i]).data for i in range(7)]
        builder.call(h, [builder.inttoptr(args[1], _VOIDP), args[2], *data, args[10]])
        return context.get_dummy_value()

    return sig, codegen
