"""How adem's CUDA kernels are compiled: no fused multiply-add, at most 128 registers.

FMA contraction (NVVM's default, ``-fma=1``) rounds ``a * b + c`` once instead of twice,
so that the two sides of a pair, whose arithmetic mirrors each other, would round
differently on the GPU (Newton's third law would no longer hold bitwise) and the GPU would
not round as the CPU engine does (which does not contract).  numba-cuda 0.30 has no switch
for it (its ``fastmath`` turns contraction *on*; NVIDIA/numba-cuda#118, PR #839), so
``no_contraction`` wraps numba-cuda's NVVM entry point to add ``fma=0`` to the options of
every compilation of adem's own code (IR that defines a function of the ``adem`` package);
other numba-cuda code of the process compiles as before, and an explicit ``fma`` option
or ``fastmath=True`` (which sets fma) still wins.  Kernels are compiled without link-time
optimisation (``KERNEL["lto"]``) so that the PTX NVVM wrote, without FMA, is what runs.

``KERNEL["launch_bounds"]``: at most THREADS threads a block and at least
MIN_BLOCKS blocks an SM, which caps ptxas at 65536 / (THREADS · MIN_BLOCKS) = 128
registers a thread (STEPS_KERNEL: 170) (benchmarks/cuda_compile.py checks it; benchmarks/README.md says what
a device run should measure to confirm it).
"""
from __future__ import annotations

import functools

THREADS = 128       # threads per block of the per-grain kernels (at most)
MIN_BLOCKS = 4      # blocks per SM the register budget is sized for: 128 registers a thread
KERNEL = {"lto": False, "launch_bounds": (THREADS, MIN_BLOCKS)}  # cuda.jit options of every kernel
# the persistent kernel (kernels.steps: every phase of a step in one kernel) needs 142
# registers: capped at 128 it spills, so it is sized for 3 blocks an SM (at most 170)
STEPS_MIN_BLOCKS = 3
STEPS_KERNEL = {**KERNEL, "launch_bounds": (THREADS, STEPS_MIN_BLOCKS)}
# the persistent kernel of a law with per-pair history (kernels.WIDE_LAWS: the JKR + Wada
# law's spills 156 B at 170 registers): 2 blocks an SM (at most 255 registers)
WIDE_STEPS_KERNEL = {**KERNEL, "launch_bounds": (THREADS, 2)}

_MARK = "_ZN4adem"  # the mangled names of functions of the adem package begin so


def _ours(llvmir) -> bool:
    modules = [llvmir] if isinstance(llvmir, (str, bytes)) else list(llvmir)
    return any(_MARK in (m.decode() if isinstance(m, bytes) else str(m)) for m in modules)


def no_contraction() -> None:
    """Compile adem's CUDA code with ``-fma=0`` from now on (idempotent; see the module)."""
    from numba.cuda.cudadrv import nvvm

    if getattr(nvvm.compile_ir, "adem_no_fma", False):
        return
    compile_ir = nvvm.compile_ir

    @functools.wraps(compile_ir)
    def wrapped(llvmir, **options):
        if "fma" not in options and not options.get("fastmath") and _ours(llvmir):
            options["fma"] = False
        return compile_ir(llvmir, **options)

    wrapped.adem_no_fma = True
    nvvm.compile_ir = wrapped


_DTYPES = {"b1": "boolean", "u1": "uint8", "i1": "int8", "i4": "int32", "i8": "int64", "f4": "float32",
           "f8": "float64"}


def signature(spec: str) -> tuple:
    """The argument types of a kernel from a short spec, one word an argument: a dtype code
    (b1 u1 i1 i4 i8 f4 f8) for a scalar, with ``[]``, ``[,]`` or ``[,,]`` for a C-contiguous
    array of 1, 2 or 3 dimensions; e.g. ``"i8 f8[,] i4[]"``."""
    from numba import types

    out = []
    for word in spec.split():
        code, _, dims = word.partition("[")
        dtype = getattr(types, _DTYPES[code])
        out.append(types.Array(dtype, dims.count(",") + 1, "C") if dims else dtype)
    return tuple(out)
