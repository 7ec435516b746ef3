"""A software prefetch for the compiled kernels: ``prefetch(arr, i)`` asks the CPU to
bring the cache line that holds ``arr[i]`` (a 1-D array) into all cache levels, without
waiting for it and without a fault for any address (llvm.prefetch, read, high locality).
"""
from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic


@intrinsic
def prefetch(typingctx, arr, idx):
    sig = types.void(arr, idx)

    def codegen(context, builder, signature, args):
        aryty = signature.args[0]
        ary = context.make_array(aryty)(context, builder, args[0])
        ptr = cgutils.get_item_pointer(context, builder, aryty, ary, [args[1]], wraparound=False)
        ptr = builder.bitcast(ptr, ir.IntType(8).as_pointer())
        opaque = getattr(ptr.type, "is_opaque", False)  # LLVM with opaque pointers (llvmlite ≥ 0.44)
        i32 = ir.IntType(32)
        fnty = ir.FunctionType(ir.VoidType(), (ptr.type, i32, i32, i32))
        name = "llvm.prefetch.p0" if opaque else "llvm.prefetch.p0i8"
        fn = cgutils.get_or_insert_function(builder.module, fnty, name)
        builder.call(fn, (ptr, ir.Constant(i32, 0), ir.Constant(i32, 3), ir.Constant(i32, 1)))
        return context.get_dummy_value()
    return sig, codegen
