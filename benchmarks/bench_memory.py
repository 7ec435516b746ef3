#!/usr/bin/env python
"""Streaming memory bandwidth of this machine, measured the way the engine's step uses it.

    python benchmarks/bench_memory.py                  # 2 threads (the cores), 1e4 and 3e6 rows
    python benchmarks/bench_memory.py --threads 1 --rows 10000,100000,3000000

One pass of ``stream`` reads 19 float64 arrays of one row per grain and writes 7 of them
back, as one step of the engine sweeps its per-grain arrays (x, v, ω, f, τ, the stability
loads: read and written; x_ref, 1/m, 1/I, radius, norm, … read only), in one fixed chunk
per thread.  So it moves 26 × 8 = 208 bytes a row, across 19 concurrent streams, and does
almost no arithmetic: its time is what moving that data costs, with nothing to hide it
behind.  For every row count it prints GB/s (bytes read + written over the best of
``--repeat`` passes) and ns per row; and at ``--bytes-per-grain-step`` (default 464, our
estimate of the traffic of one grain-step of the engine, benchmarks/README.md) how long
that traffic takes at this bandwidth: the cost a large body adds to each grain-step if
none of its main-memory traffic overlaps the arithmetic.  Results go to
benchmarks/out/memory.json.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent

import adem  # noqa: E402,F401  (sets the threading layer before numba loads)
import numba  # noqa: E402
from numba import njit, prange  # noqa: E402

N_WRITTEN, N_READ = 7, 12  # arrays read and written back, arrays only read
BYTES_PER_ROW = (2 * N_WRITTEN + N_READ) * 8  # moved by one pass, reads and writes
BYTES_PER_GRAIN_STEP = 464.0  # our estimate of one grain-step's traffic in a large body (benchmarks/README.md)


@njit(parallel=True, cache=True)
def stream(written, read, n_chunks):
    """One pass: every row of ``written`` (N_WRITTEN, n) updated from itself and the sum of
    the rows of ``read`` (N_READ, n), chunk by chunk as the engine splits its grains."""
    n = written.shape[1]
    for c in prange(n_chunks):
        for i in range(c * n // n_chunks, (c + 1) * n // n_chunks):
            s = 0.0
            for q in range(N_READ):
                s += read[q, i]
            for q in range(N_WRITTEN):
                written[q, i] = written[q, i] * 0.999 + s * 1e-9


def make_arrays(rows: int) -> tuple:
    """The arrays ``stream`` passes over: (written, read), pages faulted in."""
    rng = np.random.default_rng(1)
    return rng.random((N_WRITTEN, rows)), rng.random((N_READ, rows))


def best_pass(arrays: tuple, threads: int, repeat: int) -> dict:
    """The best of ``repeat`` passes over ``arrays`` with ``threads`` threads (the first
    pass, which may compile or load ``stream``, is not timed)."""
    written, read = arrays
    numba.set_num_threads(threads)
    stream(written, read, threads)
    best = min(_timed(written, read, threads) for _ in range(repeat))
    rows = written.shape[1]
    return {"rows": rows, "megabytes": (N_WRITTEN + N_READ) * 8 * rows / 1e6, "seconds": best,
            "gigabytes_per_s": BYTES_PER_ROW * rows / best / 1e9, "ns_per_row": 1e9 * best / rows}


def _timed(written, read, threads) -> float:
    t0 = time.perf_counter()
    stream(written, read, threads)
    return time.perf_counter() - t0


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--threads", type=int, default=len(os.sched_getaffinity(0)))
    ap.add_argument("--rows", default="10000,3000000", help="row counts (grains) to time (default %(default)s)")
    ap.add_argument("--repeat", type=int, default=20, help="passes per row count; the best is reported")
    ap.add_argument("--bytes-per-grain-step", type=float, default=BYTES_PER_GRAIN_STEP,
                    help="the engine's traffic per grain-step to convert into time (default %(default)g B)")
    ap.add_argument("--out", default=str(HERE / "out"))
    args = ap.parse_args(argv)
    if not 1 <= args.threads <= numba.config.NUMBA_NUM_THREADS:
        ap.error(f"--threads must be in 1..{numba.config.NUMBA_NUM_THREADS} (NUMBA_NUM_THREADS)")
    rows = [int(float(r)) for r in args.rows.split(",")]
    if min(rows) < args.threads:
        ap.error("--rows: every row count must be at least --threads")
    results = []
    print(f"{N_WRITTEN + N_READ} float64 streams ({N_WRITTEN} read and written, {N_READ} read), {args.threads} "
          f"thread(s), best of {args.repeat}")
    for n in rows:
        r = best_pass(make_arrays(n), args.threads, args.repeat)
        r["ns_per_grain_step_at_this_bandwidth"] = args.bytes_per_grain_step / r["gigabytes_per_s"]
        results.append(r)
        print(f"  {n:>10d} rows ({r['megabytes']:8.1f} MB): {r['gigabytes_per_s']:6.1f} GB/s, "
              f"{r['ns_per_row']:6.2f} ns per row; {args.bytes_per_grain_step:g} B per grain-step move in "
              f"{r['ns_per_grain_step_at_this_bandwidth']:5.1f} ns")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "memory.json"
    path.write_text(json.dumps({"date": time.strftime("%Y-%m-%d %H:%M:%S"), "threads": args.threads,
                                "bytes_per_grain_step": args.bytes_per_grain_step, "results": results,
                                "command": " ".join([sys.executable] + sys.argv)}, indent=2))
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
