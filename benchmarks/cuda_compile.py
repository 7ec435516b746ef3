#!/usr/bin/env python
"""Compile every kernel the CUDA engine launches for one GPU architecture, without a GPU.

    python benchmarks/cuda_compile.py --arch sm_90 --out results/ptx
    python benchmarks/cuda_compile.py --arch sm_90 --json        # one JSON line a kernel

Each kernel of adem.engine.cuda.kernels (argument types: kernels.SIGNATURES; those that call
the contact law, kernels.LAW_KERNELS, once for every law: named "<kernel>" for the seed's
law and "<kernel>/<law module>" for the others, e.g. "pairs/jkr_wada") goes through
numba-cuda's compile_ptx against this machine's libNVVM, with the engine's own options
(compiling.py: no FMA contraction, launch bounds, no LTO), into OUT/<kernel>.ptx; then
``ptxas -arch=<arch> -v`` assembles it.  Printed per kernel: registers a thread, spill
stores and loads [bytes], stack frame [bytes], the fused multiply-adds in the PTX
(``fma.rn.f64`` / ``fma.rn.f32`` lines; ptxas -v does not report them, and with explicit
``.rn`` rounding on every mul / add ptxas may not fuse them either) and the compile time.
Exit status 1 if a kernel has a spill or an FMA, or a pair kernel needs more registers than
its launch bounds allow (65536 / (threads · blocks an SM): 128, or 170 for kernels.WIDE_LAWS).

Needs libNVVM (numba-cuda finds it) and ptxas (PATH, $CUDA_HOME/bin, /usr/local/cuda*/bin),
not a GPU nor libnvrtc: numba-cuda asks the current device (for device functions) and NVRTC
(for the architecture option and libdevice's path) only for things given here instead
(_offline).
"""
from __future__ import annotations

import argparse
import contextlib
import glob
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
import types
from pathlib import Path

os.environ["NUMBA_ENABLE_CUDASIM"] = "0"  # compile for real (before Numba loads)
SRC = Path(__file__).resolve().parent.parent / "src"
if str(SRC) not in sys.path:
    sys.path.insert(0, str(SRC))

PAIR_KERNELS = ("pairs", "forces")  # and pairs/<law> (steps, all phases in one, is sized for 170: compiling.py)


def toolkit_file(*parts: str) -> str | None:
    """A file of the CUDA toolkit (e.g. "bin", "ptxas"): under $CUDA_HOME, $CUDA_PATH,
    /usr/local/cuda, /usr/local/cuda-* (newest first), or None."""
    roots = [os.environ.get("CUDA_HOME"), os.environ.get("CUDA_PATH"), "/usr/local/cuda",
             *sorted(glob.glob("/usr/local/cuda-*"), reverse=True)]
    for root in filter(None, roots):
        path = Path(root, *parts)
        if path.is_file():
            return str(path)
    return None


def find_ptxas() -> str | None:
    return shutil.which("ptxas") or toolkit_file("bin", "ptxas")


def missing() -> str | None:
    """Why kernels cannot be compiled here (None: they can)."""
    if find_ptxas() is None:
        return "no ptxas (PATH, $CUDA_HOME/bin, /usr/local/cuda*/bin)"
    try:
        from numba.cuda.cudadrv import nvvm

        nvvm.NVVM()
    except Exception as exc:  # noqa: BLE001 - the reason is the message
        return f"no libNVVM: {type(exc).__name__}: {exc}"
    return None


@contextlib.contextmanager
def _offline(cc: tuple[int, int]):
    """numba-cuda compiling for ``cc`` with neither a GPU nor NVRTC: device functions
    compile for cc instead of the current device's, the architecture option is
    compute_<cc>, and libdevice is read from the toolkit if numba-cuda cannot find it."""
    import numba.cuda.codegen as codegen
    import numba.cuda.dispatcher as dispatcher
    from numba.cuda.cudadrv import nvvm

    saved = dispatcher.get_current_device, codegen.nvrtc.get_arch_option
    dispatcher.get_current_device = lambda: types.SimpleNamespace(compute_capability=cc)
    codegen.nvrtc.get_arch_option = lambda major, minor, arch="": f"compute_{major}{minor}{arch}"
    if nvvm.LibDevice._cache_ is None:
        try:
            nvvm.LibDevice()
        except Exception:  # noqa: BLE001 - numba-cuda's search needs NVRTC; the toolkit's file then
            path = toolkit_file("nvvm", "libdevice", "libdevice.10.bc")
            if path is None:
                raise
            nvvm.LibDevice._cache_ = Path(path).read_bytes()
    try:
        yield
    finally:
        dispatcher.get_current_device, codegen.nvrtc.get_arch_option = saved


def ptxas_report(ptx_path: Path, arch: str) -> dict:
    """Registers, spills and stack of the one entry of a PTX file from ``ptxas -v``."""
    # a kernel with a grid-wide sync calls cudadevrt (linked at load time): compiled alone
    relocatable = ["-c"] if ".extern .func" in ptx_path.read_text() else []
    run = subprocess.run([find_ptxas(), f"-arch={arch}", "-v", *relocatable, str(ptx_path), "-o", os.devnull],
                         capture_output=True, text=True)
    if run.returncode != 0:
        raise RuntimeError(f"ptxas failed on {ptx_path}:\n{run.stderr}")
    text = run.stderr + run.stdout
    number = lambda pattern: int(re.search(pattern, text).group(1))  # noqa: E731
    return {"registers": number(r"Used (\d+) registers"), "spill_stores": number(r"(\d+) bytes spill stores"),
            "spill_loads": number(r"(\d+) bytes spill loads"), "stack": number(r"(\d+) bytes stack frame")}


def kernel_names() -> list[tuple[str, object, str]]:
    """(row name, law module, kernel name) of every kernel compiled: kernels.SIGNATURES in
    order, each of kernels.LAW_KERNELS once a law (the seed's first, named plainly)."""
    import importlib

    from adem.engine.cuda import kernels
    from adem.model import contact, law

    laws = [contact] + [importlib.import_module(m) for m in law.LAWS.values() if m != contact.__name__]
    out = []
    for name in kernels.SIGNATURES:
        for module in laws if name in kernels.LAW_KERNELS else laws[:1]:
            label = name if module is contact else f"{name}/{module.__name__.rsplit('.', 1)[-1]}"
            out.append((label, module, name))
    return out


def compile_kernels(arch: str, out: Path) -> list[dict]:
    """Every kernel (kernel_names) compiled for ``arch`` ("sm_90") into out/<row name>.ptx
    ("/" written "."), with its ptxas report and PTX FMA counts."""
    from numba import cuda

    from adem.engine.cuda import kernels

    cc = tuple(int(c) for c in re.fullmatch(r"sm_(\d+)(\d)a?", arch).groups())
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    with _offline(cc):
        for label, module, name in kernel_names():
            kernel, sig = kernels.kernel(name, module), kernels.SIGNATURES[name]
            options = kernel.targetoptions
            t0 = time.perf_counter()
            ptx, _ = cuda.compile_ptx(kernel.py_func, sig, cc=cc, launch_bounds=options.get("launch_bounds"))
            seconds = time.perf_counter() - t0
            path = out / f"{label.replace('/', '.')}.ptx"
            path.write_text(ptx)
            rows.append({"kernel": label, **ptxas_report(path, arch), "fma_f64": ptx.count("fma.rn.f64"),
                         "fma_f32": ptx.count("fma.rn.f32"), "arguments": len(sig),
                         "launch_bounds": options.get("launch_bounds"), "compile_seconds": round(seconds, 2)})
    return rows


def problems(rows: list[dict]) -> list[str]:
    """What the engine must not have: spills, FMAs, a pair kernel over its launch bounds' registers."""
    out = []
    for r in rows:
        if r["spill_stores"] or r["spill_loads"]:
            out.append(f"{r['kernel']}: spills ({r['spill_stores']} B stores, {r['spill_loads']} B loads)")
        if r["fma_f64"] or r["fma_f32"]:
            out.append(f"{r['kernel']}: {r['fma_f64']} fma.rn.f64, {r['fma_f32']} fma.rn.f32 in its PTX")
        if r["kernel"].split("/")[0] in PAIR_KERNELS:
            threads, blocks = r["launch_bounds"]
            if r["registers"] > 65536 // (threads * blocks):
                out.append(f"{r['kernel']}: {r['registers']} registers > {65536 // (threads * blocks)}")
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--arch", default="sm_90", help="GPU architecture, sm_XY (default sm_90: H100)")
    p.add_argument("--out", help="folder for <kernel>.ptx (default: a temporary one)")
    p.add_argument("--json", action="store_true", help="print one JSON object a kernel instead of a table")
    args = p.parse_args(argv)
    why = missing()
    if why:
        print(f"cannot compile here: {why}", file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory() as tmp:
        rows = compile_kernels(args.arch, Path(args.out or tmp))
    if args.json:
        for r in rows:
            print(json.dumps(r))
    else:
        print(f"{'kernel':<20}{'args':>5}{'regs':>6}{'spill st/ld [B]':>17}{'stack [B]':>11}"
              f"{'fma f64/f32':>13}{'compile [s]':>13}   ({args.arch})")
        for r in rows:
            print(f"{r['kernel']:<20}{r['arguments']:>5}{r['registers']:>6}"
                  f"{str(r['spill_stores']) + '/' + str(r['spill_loads']):>17}{r['stack']:>11}"
                  f"{str(r['fma_f64']) + '/' + str(r['fma_f32']):>13}{r['compile_seconds']:>13}")
    bad = problems(rows)
    for line in bad:
        print("PROBLEM:", line, file=sys.stderr)
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
