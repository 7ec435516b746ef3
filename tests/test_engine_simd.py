"""The contact law of the pair pass compiles to SIMD code (adem.engine.cpu.kernels.pair_forces).

The law in adem/model/contact.py is vectorised by LLVM only while it keeps to a few rules
(one return statement per function, no loops, no array handed into it, no array sliced
inside the parallel loop).  Breaking one of them keeps every result the same and makes the
engine about a third slower without a word, so this test looks at the machine code.
"""
import functools
import os
import platform
import re
import subprocess
import sys

import numba
import numpy as np
import pytest

import adem
from adem.engine.cpu import kernels as cpu
from adem.engine.frame import new_frame
from adem.model import contact


X86 = pytest.mark.skipif(platform.machine().lower() not in ("x86_64", "amd64"), reason="checks x86 instructions")


@functools.cache
def _pair_forces_asm() -> str:
    """The machine code of a fresh compilation of the pair pass (the cached one cannot be
    inspected), compiled once for both tests that read it."""
    kernel = numba.njit(parallel=True, error_model="numpy")(cpu.pair_forces.py_func)
    rng = np.random.default_rng(0)
    n, n_pairs = 50, 80
    x = rng.random((n, 3))
    pi = np.sort(rng.integers(0, n - 1, n_pairs)).astype(np.int32)  # the types of neighbors.build_pairs
    pj = pi + 1
    shift = np.zeros(n_pairs, dtype=np.int8)
    frame = new_frame(np.ones(3))
    kernel(x, np.zeros((n, 3)), np.zeros((n, 3)), np.full(n, 0.5), np.zeros(n, dtype=np.bool_), pi, pj,
           shift, shift, shift, frame, np.array([0, n_pairs]), contact.Params(*np.ones(len(contact.Params._fields))),
           cpu.memory_rows(n_pairs), cpu.history_rows(n_pairs, 0), 0,
           np.ones(n), np.ones(n), np.zeros(n), np.zeros((n, 3)), np.zeros((n, 3)), np.array([n]),
           np.zeros((1, 1, 4)), np.zeros((1, 1, 3)), cpu.scratch_buffer(1), np.zeros((1, cpu._N_CHUNK_ACC)), 0.5,
           True, 1e-3, np.zeros((n, 3)), False, np.ones(n), np.ones(n), x.copy(), 1.0, np.zeros((n, 3)),
           np.zeros(1, dtype=np.int64), np.zeros((1, 2), dtype=np.int64))
    return "".join(kernel.inspect_asm().values())


@X86
def test_contact_law_runs_on_vectors():
    asm = _pair_forces_asm()
    packed_sqrt = re.findall(r"\bv?sqrtpd\b", asm)   # square roots on vectors of doubles
    scalar_sqrt = re.findall(r"\bv?sqrtsd\b", asm)
    # the law takes three square roots per pair (|d|, the contact radius, the friction caps)
    assert len(packed_sqrt) >= 3, f"the contact law is not vectorised: {len(packed_sqrt)} packed, " \
                                  f"{len(scalar_sqrt)} scalar square roots in pair_forces"
    # the block's results go to the scratch and the pair memory with plain vector stores: a
    # signed index (wrap-around check) makes them scatters and the pass a third slower
    scatters = re.findall(r"\bvp?scatter\w+", asm)
    assert not scatters, f"pair_forces stores {len(scatters)} vectors by scatter: is an index in its loops signed?"
    # and the grains' rows are asked for ahead of their end of step (adem.engine.cpu.prefetch)
    assert re.search(r"\bprefetcht0\b", asm), "pair_forces issues no software prefetch"


def _has_avx512() -> bool:
    from numba.core.codegen import get_host_cpu_features
    return "+avx512f" in get_host_cpu_features().split(",")


@X86
def test_wide_vectors_where_the_cpu_has_them():
    # adem/__init__.py drops LLVM's preference for 256-bit vectors on AVX-512 CPUs
    if not _has_avx512():
        assert not adem._PREFERS_512_BIT
        pytest.skip("this CPU has no AVX-512")
    if not adem._PREFERS_512_BIT:
        pytest.skip("opted out (ADEM_VECTOR_BITS=256 or NUMBA_CPU_FEATURES set), or Numba was used before adem")
    zmm = len(re.findall(r"\bzmm\d+\b", _pair_forces_asm()))
    assert zmm > 100, f"AVX-512 CPU, preference set, but pair_forces uses {zmm} 512-bit registers"


def _prefers_512_bit(code="import adem", **env_vars) -> str:
    """What a fresh interpreter that runs ``code`` says adem._PREFERS_512_BIT is."""
    env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_CPU_FEATURES", "ADEM_VECTOR_BITS")}
    env.update(env_vars)
    out = subprocess.run([sys.executable, "-c", code + "; print(adem._PREFERS_512_BIT)"], env=env,
                         capture_output=True, text=True)
    return out.stdout.strip() if out.returncode == 0 else out.stderr


def test_vector_width_opt_out():
    assert _prefers_512_bit(ADEM_VECTOR_BITS="256") == "False"
    assert _prefers_512_bit(ADEM_VECTOR_BITS="512") == str(_has_avx512())
    # a value it does not know is refused by name, not taken as unset
    assert "ADEM_VECTOR_BITS must be 256 or 512" in _prefers_512_bit(ADEM_VECTOR_BITS="128")


def test_vector_width_left_alone_once_numba_has_compiled():
    if not _has_avx512():
        pytest.skip("this CPU has no AVX-512: the preference is never set")
    assert _prefers_512_bit() == "True"
    # too late once Numba has made its code generator: the code stays 256-bit and correct
    assert _prefers_512_bit("import numba; numba.njit(lambda x: x); import adem") == "False"
