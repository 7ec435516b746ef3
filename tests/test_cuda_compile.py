"""The CUDA kernels compiled for an H100 (sm_90) without a GPU (benchmarks/cuda_compile.py):
every kernel compiles, none spills, the pair kernel fits 128 registers, no FMA contraction.
Skipped, saying why, where libNVVM or ptxas is missing."""
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parent.parent / "benchmarks" / "cuda_compile.py"


@pytest.fixture(scope="module")
def compiled(tmp_path_factory):
    """(the run, its rows, the PTX folder) of one compilation for both tests."""
    tmp_path = tmp_path_factory.mktemp("ptx")
    return (*_compile(tmp_path), tmp_path)


def _compile(tmp_path):
    env = {**os.environ, "NUMBA_ENABLE_CUDASIM": "0"}
    run = subprocess.run([sys.executable, str(SCRIPT), "--arch", "sm_90", "--out", str(tmp_path), "--json"],
                         capture_output=True, text=True, env=env, timeout=600)
    if run.returncode == 2:
        pytest.skip(run.stderr.strip())
    return run, [json.loads(line) for line in run.stdout.splitlines() if line.startswith("{")]


def test_every_kernel_compiles_for_sm90_without_spills_or_fma(compiled):
    from adem.engine.cuda import kernels

    run, rows, tmp_path = compiled
    names = [r["kernel"] for r in rows]
    assert [n for n in names if "/" not in n] == list(kernels.SIGNATURES), run.stderr
    # the kernels that call the law, once more for the JKR + Wada law
    assert [n for n in names if "/" in n] == [f"{n}/jkr_wada" for n in kernels.SIGNATURES if n in kernels.LAW_KERNELS]
    for r in rows:
        assert (tmp_path / f"{r['kernel'].replace('/', '.')}.ptx").stat().st_size > 0
        assert r["spill_stores"] == 0 and r["spill_loads"] == 0, r
        assert r["fma_f64"] == 0 and r["fma_f32"] == 0, r
    for name, most in (("forces", 128), ("pairs", 128), ("pairs/jkr_wada", 170), ("steps/jkr_wada", 255)):
        pair = next(r for r in rows if r["kernel"] == name)
        assert pair["registers"] <= most, pair
