"""The indices where a flag bit is set, in order, 16 lanes at a time.

A branch-free scalar compaction (``out[n] = i; n += flag``) costs about 2 cycles per element and
LLVM's loop vectoriser does not turn it into vector code. :func:`append_where` instead compares
16 flags at once and hands the indices to ``llvm.masked.compressstore``, which LLVM lowers to
``vpcompressd`` on AVX-512 and to a branch-free expansion elsewhere. That writes exactly the
selected lanes, so the output needs no slack. Measured on Zen 5 over 590k elements: 0.86 ms
for the scalar loop against 0.23 ms with AVX-512 code and 0.18 ms with AVX2 code
(``NUMBA_CPU_NAME=znver2``).
"""

from __future__ import annotations

import numpy as np

from . import jit, numba

LANES = 16

if numba is not None:
    from llvmlite import ir
    from numba.core import cgutils, types
    from numba.extending import intrinsic

    _INT32_ARRAY = types.Array(types.int32, 1, "C")

    @intrinsic
    def _append_block(typingctx, flags, bit, start, out, count):
        """Append ``start + j`` for the lanes ``j < 16`` with ``flags[start + j] & bit`` to
        ``out[count:]``; return the new count (int64). ``flags`` and ``out`` are int32 arrays
        and ``flags[start:start + 16]`` must exist."""
        if flags != _INT32_ARRAY or out != _INT32_ARRAY:
            return None
        if not all(isinstance(t, types.Integer) for t in (bit, start, count)):
            return None

        def codegen(context, builder, signature, args):
            i1, i16, i32, i64 = (ir.IntType(n) for n in (1, 16, 32, 64))
            lanes_i32, lanes_i1 = ir.VectorType(i32, LANES), ir.VectorType(i1, LANES)
            flags_data = context.make_array(signature.args[0])(context, builder, args[0]).data
            out_data = context.make_array(signature.args[3])(context, builder, args[3]).data
            bit_value = context.cast(builder, args[1], signature.args[1], types.int32)
            start_value = context.cast(builder, args[2], signature.args[2], types.int64)
            count_value = context.cast(builder, args[4], signature.args[4], types.int64)

            def splat(value):
                vector = builder.insert_element(ir.Constant(lanes_i32, ir.Undefined), value, ir.Constant(i32, 0))
                return builder.shuffle_vector(vector, ir.Constant(lanes_i32, ir.Undefined), ir.Constant(lanes_i32, [0] * LANES))

            block = builder.load(builder.bitcast(builder.gep(flags_data, [start_value]), lanes_i32.as_pointer()), align=4)
            mask = builder.icmp_unsigned("!=", builder.and_(block, splat(bit_value)), ir.Constant(lanes_i32, [0] * LANES))
            indices = builder.add(splat(builder.trunc(start_value, i32)), ir.Constant(lanes_i32, list(range(LANES))))
            store_type = ir.FunctionType(ir.VoidType(), [lanes_i32, i32.as_pointer(), lanes_i1])
            store = cgutils.get_or_insert_function(builder.module, store_type, "llvm.masked.compressstore.v16i32")
            builder.call(store, [indices, builder.gep(out_data, [count_value]), mask])
            popcount = cgutils.get_or_insert_function(builder.module, ir.FunctionType(i16, [i16]), "llvm.ctpop.i16")
            selected = builder.zext(builder.call(popcount, [builder.bitcast(mask, i16)]), i64)
            return builder.add(count_value, selected)

        return types.int64(flags, bit, start, out, count), codegen

else:  # pragma: no cover - without numba the kernels are not used
    _append_block = None


@jit
def append_where(flags, bit, out):
    """Write the indices ``i`` with ``flags[i] & bit`` into ``out[:n]`` in increasing order, and
    return ``n``. ``flags`` and ``out`` are int32 arrays, and ``out`` must hold ``flags.size``."""
    n = 0
    blocks = flags.size // LANES
    for block in range(blocks):
        n = _append_block(flags, bit, block * LANES, out, n)
    for i in range(blocks * LANES, flags.size):  # the last partial block
        out[n] = i
        n += np.int64((flags[i] & bit) != 0)
    return n
