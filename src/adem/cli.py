"""Command line: ``adem build | run | resume | analyze | show | plot | export | study``.

Lengths given on the command line are in grain radii; everything written is SI.  Errors
print one line on stderr (exit code 2); SIGINT and SIGTERM end a command without a
traceback (exit codes 130 and 143; a run writes a checkpoint first, adem.experiments.runs).
"""
from __future__ import annotations

import argparse
import os
import signal
import sys

from .engine import BackendUnavailable

__all__ = ["main", "parser"]


_BUILD_OPTIONS = {"cuboid": ("length", "width", "filling"), "sphere": ("radius", "filling"),
                  "bpca": ("grains",), "bcca": ("grains",)}
"""The shape options each ``adem build --shape`` needs (and the only ones it takes)."""

SCENARIOS_HELP = """scenarios (a run configuration's [scenario] kind):
  impact       a porous slab dropped onto a wall of grains: compaction wave, filling profile
  collision    two bodies (porous spheres, BPCA/BCCA aggregates) colliding: outcome, fragments
  compression  a slab under a piston or in a shrinking periodic box: P(phi), coordination
  (more with ADEM_SCENARIOS=kind=module: docs/scenarios.md)

examples:
  adem run examples/quick.toml --out runs/quick       then: adem show runs/quick
  adem build --shape sphere --radius 20 --filling 0.3 --output sphere.h5
  adem study examples/study-quick.toml --out studies/quick"""


def _version() -> str:
    from importlib import metadata

    from . import __version__

    try:
        return metadata.version("adhesive-dem")
    except metadata.PackageNotFoundError:      # run from a source tree that is not installed
        return __version__


def _run_folder(path: str) -> str:
    """``path`` if it is a run folder (holds config.toml), else a one-line error."""
    if not os.path.isdir(path):
        raise FileNotFoundError(f"{path}: {'not a folder' if os.path.exists(path) else 'no such run folder'}")
    if not os.path.exists(os.path.join(path, "config.toml")):
        raise FileNotFoundError(f"{path}: not a run folder (no config.toml; adem run makes one)")
    return path


def _cmd_build(args) -> None:
    from .build import bcca_aggregate, bpca_aggregate, porous_cuboid, porous_sphere, save_body
    from .model.material import Material

    needed = _BUILD_OPTIONS[args.shape]
    missing = [f"--{name}" for name in needed if getattr(args, name) is None]
    if missing:
        raise ValueError(f"--shape {args.shape} needs {', '.join(missing)}")
    extra = sorted({o for names in _BUILD_OPTIONS.values() for o in names} - set(needed))
    given = [f"--{name}" for name in extra if getattr(args, name) is not None]
    if given:
        raise ValueError(f"--shape {args.shape} takes no {', '.join(given)} (it takes "
                         f"{', '.join('--' + name for name in needed)})")
    if os.path.exists(args.output) and not args.force:
        raise FileExistsError(f"{args.output} exists; use --force to replace it")
    material = Material.silica(surface_energy=args.surface_energy)
    if args.shape == "cuboid":
        body = porous_cuboid(args.length, args.width, args.filling, args.seed, material=material)
    elif args.shape == "sphere":
        body = porous_sphere(args.radius, args.filling, args.seed, material=material)
    else:
        body = (bpca_aggregate if args.shape == "bpca" else bcca_aggregate)(args.grains, args.seed,
                                                                             material=material)
    save_body(body, args.output)
    filling = "" if body.filling_target is None else f", filling factor {body.filling:.6f}"
    print(f"{body.n} grains{filling}, box {body.box.lx:.4e} × {body.box.ly:.4e} × "
          f"{body.box.lz:.4e} m → {args.output}")


def _cmd_run(args) -> None:
    from .experiments.runs import start_run

    start_run(args.config, args.out, force=args.force, progress=not args.quiet)
    _summary(args.out)


def _cmd_resume(args) -> None:
    from .experiments.runs import resume_run

    resume_run(_run_folder(args.dir), progress=not args.quiet)
    _summary(args.dir)


def _cmd_analyze(args) -> None:
    from .experiments.runs import analyze_run

    analyze_run(_run_folder(args.dir), plots=not args.no_plots, progress=not args.quiet)
    _summary(args.dir)


def _cmd_show(args) -> None:
    from .experiments import rundir

    run_dir = _run_folder(args.dir)
    if not os.path.exists(os.path.join(run_dir, "results.json")):
        status_path = os.path.join(run_dir, "status.json")
        status = rundir.read_json(status_path) if os.path.exists(status_path) else {}
        raise FileNotFoundError(f"{run_dir}: no results yet (state {status.get('state', 'unknown')!r}, step "
                                f"{status.get('step')}); adem resume {run_dir} finishes the run")
    _summary(run_dir)


def _cmd_plot(args) -> None:
    from .experiments.runs import plot_run

    run_dir = _run_folder(args.dir)
    if not os.path.exists(os.path.join(run_dir, "results.json")):
        raise FileNotFoundError(f"{run_dir}: no results.json to plot (adem analyze {run_dir} makes it)")
    for path in plot_run(run_dir):
        print(path)


def _cmd_export(args) -> None:
    from . import io
    from .io.config import contact_from_config, load_config
    from .experiments import rundir

    if os.path.isdir(args.source):
        frames = [rundir.read_frame(p) for p in rundir.frame_paths(os.path.join(args.source, "frames"))]
        if not frames:
            raise FileNotFoundError(f"{args.source}: no frames (not a run folder?)")
        config_path = os.path.join(args.source, "config.toml")  # the run's contact law, into the files
        law = (contact_from_config(load_config(config_path)).to_dict() if os.path.exists(config_path) else None)
        if args.format == "lammps-dump":
            out = args.output or os.path.join(args.source, "frames.dump")
            io.write_lammps_dump([f[2] for f in frames], out, steps=[f[0] for f in frames],
                                 times=[f[1] for f in frames], contact=law)
        elif args.format == "vtk":
            out = args.output or os.path.join(args.source, "vtk")
            os.makedirs(out, exist_ok=True)
            for step, _, state in frames:
                io.write_vtk(state, os.path.join(out, f"frame_{step:012d}.vtk"), contact=law)
        else:
            raise ValueError("a run folder exports as lammps-dump or vtk")
    else:
        from .build import load_body

        if args.format != "lammps-data":
            raise ValueError("a body file exports as lammps-data")
        if not args.output:
            raise ValueError("--output is required for lammps-data")
        body = load_body(args.source)
        out = args.output
        io.write_lammps_data(body.state, out, contact=body.parameters.get("contact"))  # the law it was built for
    print(out)


def _cmd_study(args) -> None:
    from .experiments.study import run_study

    out = run_study(args.study, args.out, scheduler=args.scheduler, workers=args.workers,
                    threads_per_worker=args.threads_per_worker, retry_failed=args.retry_failed,
                    progress=not args.quiet, backend=args.backend, ensemble_grains=args.ensemble_grains)
    print(f"{out['points']} points: {len(out['finished'])} finished ({len(out['ran'])} run now), "
          f"{len(out['failed'])} failed")
    for name, failure in out["failed"].items():
        print(f"  failed {name}: {failure['error']}")
    print(f"table:   {out['table_csv']}\nfits:    {out['fits_json']}\nreport:  {out['report']}")
    if out["failed"]:
        raise SystemExit(1)


def _summary(run_dir: str) -> None:
    """The run's headline numbers with units, its warnings and where its files are, from
    results.json (adem.experiments.summary)."""
    from .experiments import rundir
    from .experiments.runs import scenario
    from .experiments.summary import summary_lines
    from .io.config import load_config

    config = load_config(os.path.join(run_dir, "config.toml"))
    results = rundir.read_json(os.path.join(run_dir, "results.json"))
    print(f"{config['scenario']['kind']} run {run_dir}")
    for line in summary_lines(config["scenario"]["kind"], results):
        print(f"  {line}")
    for line in scenario(config).warnings(results):
        print(f"  warning: {line}")
    print(f"  results: {os.path.join(run_dir, 'results.json')} (SI units)\n"
          f"  plots:   {os.path.join(run_dir, 'plots')}")


def _sub(sub, name: str, help: str, description: str, func) -> argparse.ArgumentParser:
    p = sub.add_parser(name, help=help, description=description)
    p.set_defaults(func=func)
    return p


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="adem", formatter_class=argparse.RawDescriptionHelpFormatter, epilog=SCENARIOS_HELP,
        description="Adhesive granular mechanics of micrometre grains (DEM): build porous bodies, run\n"
                    "wall impacts, collisions and compressions, analyse and plot them.  SI units\n"
                    "throughout; lengths on the command line are in grain radii.")
    p.add_argument("--version", action="version", version=f"adem {_version()}")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    b = _sub(sub, "build", "build a body and save it (HDF5)",
             "Build a porous cuboid (periodic slab) or sphere, or a BPCA or BCCA aggregate, of silica grains "
             "bonded at the equilibrium overlap, and save it as an HDF5 body file (a run's aggregate.file, "
             "a collision body's file).", _cmd_build)
    b.add_argument("--shape", choices=tuple(_BUILD_OPTIONS), default="cuboid",
                   help="cuboid (default): periodic porous slab; sphere: open porous sphere; bpca, bcca: open "
                   "ballistic aggregates")
    b.add_argument("--length", type=float, help="cuboid: along z, in grain radii")
    b.add_argument("--width", type=float, help="cuboid: periodic x and y, in grain radii")
    b.add_argument("--radius", type=float, help="sphere: its radius, in grain radii")
    b.add_argument("--filling", type=float, help="cuboid, sphere: target global filling factor")
    b.add_argument("--grains", type=int, help="bpca, bcca: number of grains (bcca: a power of two)")
    b.add_argument("--seed", type=int, default=1, help="random seed of the builder (default 1)")
    b.add_argument("--surface-energy", type=float, default=0.025,
                   help="γ [J/m²] of one surface (sets δ_eq of the bonds; default 0.025)")
    b.add_argument("--output", required=True, help="the body file to write (HDF5)")
    b.add_argument("--force", action="store_true", help="replace an existing output file")

    r = _sub(sub, "run", "run an experiment (impact, collision, compression) from a TOML file",
             "Run one experiment from a TOML configuration ([scenario] kind = impact, collision or "
             "compression) into a run folder: config, log, time series, frames, checkpoints, results.json, "
             "plots. Ctrl-C (SIGINT) or SIGTERM stops it at the next check step with a checkpoint; "
             "adem resume continues it. Prints a summary of the results at the end.", _cmd_run)
    r.add_argument("config", help="run configuration, TOML (examples/quick.toml, collision-quick.toml, ...)")
    r.add_argument("--out", required=True, help="run folder to create (must not exist or be empty, unless --force; "
                   "a folder whose run stopped before its first step is reused)")
    r.add_argument("--force", action="store_true", help="replace an existing run folder")
    r.add_argument("--quiet", action="store_true", help="no progress bar or messages")

    s = _sub(sub, "resume", "continue an interrupted or killed run from its last checkpoint",
             "Continue a run folder from its newest usable checkpoint (bitwise as if never stopped), or redo "
             "the analysis of a run that stopped while analysing.", _cmd_resume)
    s.add_argument("dir", help="run folder (from adem run)")
    s.add_argument("--quiet", action="store_true", help="no progress bar or messages")

    a = _sub(sub, "analyze", "recompute the results of a run from its saved frames",
             "Recompute every measurement of a run folder from its frames and time series, write "
             "results.json and the plots. The compression's half-rate check is reused from the folder "
             "(half_rate.csv) when an earlier analysis kept it.", _cmd_analyze)
    a.add_argument("dir", help="run folder (from adem run)")
    a.add_argument("--no-plots", action="store_true", help="results.json only, no figures")
    a.add_argument("--quiet", action="store_true", help="no progress bar or messages")

    sh = _sub(sub, "show", "print a finished run's summary (from results.json, nothing recomputed)",
              "Print the headline results of a run folder with their units, from its results.json.", _cmd_show)
    sh.add_argument("dir", help="run folder (from adem run)")

    pl = _sub(sub, "plot", "redraw the plots of a run folder",
              "Redraw every figure of a run folder (PNG and PDF in DIR/plots) from its results.json and frames.",
              _cmd_plot)
    pl.add_argument("dir", help="run folder (from adem run)")

    st = _sub(sub, "study", "run a parameter study (many runs over axes) on Dask",
              "Run every point of a parameter study (a base configuration and axes of values) on a Dask "
              "cluster, each in its own run folder, then collect a table, fits and a report. Run it again "
              "to resume.", _cmd_study)
    st.add_argument("study", help="study TOML file ([study] base = ..., axes)")
    st.add_argument("--out", required=True, help="study folder (run again to resume it)")
    st.add_argument("--scheduler", help="address of a running Dask scheduler, tcp://HOST:PORT (default: a local "
                    "cluster)")
    st.add_argument("--workers", type=int, help="local cluster workers (default: cores / threads per worker)")
    st.add_argument("--threads-per-worker", type=int, help="threads per worker = Numba threads per run (default 1)")
    st.add_argument("--retry-failed", action="store_true", help="rerun the points that failed before")
    st.add_argument("--backend", choices=("cpu", "cuda"),
                    help="run.backend of every point (default: the configuration's); cuda packs the points into "
                         "ensembles, one worker per GPU")
    st.add_argument("--ensemble-grains", type=int, default=2_000_000,
                    help="with --backend cuda: about this many grains per ensemble (default 2e6)")
    st.add_argument("--quiet", action="store_true", help="no progress bar or status lines")

    e = _sub(sub, "export", "export a run folder's frames or a body file for other codes",
             "Export the frames of a run folder (LAMMPS dump for OVITO, or legacy VTK for ParaView) or a body "
             "file from adem build (LAMMPS data, read by LAMMPS and LIGGGHTS).", _cmd_export)
    e.add_argument("source", help="a run folder, or a body file (HDF5) from adem build")
    e.add_argument("--format", required=True, choices=("lammps-dump", "vtk", "lammps-data"),
                   help="lammps-dump or vtk (a run folder), lammps-data (a body file)")
    e.add_argument("--output", help="file or folder to write (default: in the run folder; required for "
                   "lammps-data)")
    return p


def _terminate(signum, frame):
    from .experiments.runs import RunInterrupted

    raise RunInterrupted(signum, "terminated")


def main(argv=None) -> int:
    args = parser().parse_args(argv)
    signal.signal(signal.SIGTERM, _terminate)      # like Ctrl-C: no traceback (runs checkpoint first)
    try:
        args.func(args)
    except KeyboardInterrupt as exc:               # SIGINT, or SIGTERM (runs.RunInterrupted)
        print(f"adem {args.command}: {exc or 'interrupted'}", file=sys.stderr)
        return getattr(exc, "exit_code", 128 + signal.SIGINT)
    except (ValueError, OSError, BackendUnavailable) as exc:
        print(f"adem {args.command}: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
