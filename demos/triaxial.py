"""Drained triaxial compression of a cylindrical specimen with the 3D-H law.

Run it (inside the image, from the project folder)::

    mpirun -n 2 python demos/triaxial.py            # the default test (about 5 minutes)
    mpirun -n 2 python demos/triaxial.py --quick    # a coarser version (seconds)
    python demos/triaxial.py --help                 # every option

What it does, from top to bottom:

1. reads the options and checks them: a bad value (a parameter out of range
   or NaN, an unknown orientation set, a confining pressure <= 0, a bad
   parameter file, a mesh file that is missing or not a specimen mesh, a
   results folder that cannot be created or written) stops here with exit
   status 2 and a last line naming it, before the material point is loaded
   and before the mesh is read (files are checked on rank 0, the verdict is
   shared by all ranks);
2. builds the 3D-H material (``--material elastic`` for the reference law) and,
   at one material point, compresses it isotropically to the confining
   pressure (paper section 4.2); that state is copied to every quadrature
   point of the specimen;
3. compresses the specimen axially by displacing the top platen, with the
   lateral pressure held (drained), in load steps that are cut back and
   retried when Newton fails and grown again after easy steps; buckling events
   of the meso-structures are committed and re-equilibrated inside each step;
4. writes, in the results folder: ``history.csv`` (one row per load step),
   ``history.png`` (q, eps_v, q/p and e against eps_a, q-p, e-log p),
   ``fields.xdmf/.h5`` (displacement, stress and the per-point quantities --
   void ratio, buckled and sliding fractions, mean opening angles -- as cell
   averages, every ``--write-every`` steps; open in ParaView), ``run.json``
   (options, parameters, mesh checksum, versions) and ``checkpoint/`` (every
   ``--checkpoint-every`` steps or ``--checkpoint-minutes``, and at the end).

Long runs: SIGUSR1 to ``mpirun`` (or Ctrl-C / SIGTERM to a serial run or to the
ranks) stops the run at once on every rank: the current step is abandoned, a
checkpoint of the last committed step and the outputs are written, the command that
continues it (``--restart RESULTS``) is printed, and the demo exits with status 3.
Ctrl-C or SIGTERM to ``mpirun`` itself kills the ranks at once (Open MPI): the run then
continues from its last periodic checkpoint (every 10 minutes by default).

Signs in the outputs follow soil mechanics: compression positive. A run that
collapses exits with status 1 and keeps what it wrote; a bad input exits with 2.
"""

import argparse
import math
import os
import sys
import time
from pathlib import Path

from mpi4py import MPI

# The finite element modules (DOLFINx, PETSc) are imported in main() once the options
# have passed the checks: a bad input is refused without their start-up time.
from h3d_fenicsx.cli import add_restart_arguments, check_writable_folder, parameters_from_cli
from h3d_fenicsx.law import parameters as h3d_parameters
from h3d_fenicsx.law.elastic import LinearElastic
from h3d_fenicsx.law.orientations import ALIASES
from h3d_fenicsx.point.driver import DriverError

HERE = Path(__file__).resolve().parent
MESHES = HERE.parent / "meshes"

#: The default run and the --quick one (mesh, displacement degree, axial strain
#: increment in %, final strain in %; --quick also a coarser orientation set, within
#: about 7 % of the fine reference at the material point). The
#: default run uses the law's shipped fidelity (turned:40x40x40+sym, one implicit
#: sub-step): with 0.1 % increments the material-point response is within 1.5 % of
#: the fine reference along the whole curve (README, "Fidelity").
DEFAULTS = dict(mesh=MESHES / "cylinder_n3.msh", degree=1, step=0.1, final_strain=25.0)
QUICK = dict(mesh=MESHES / "cylinder_n2.msh", degree=1, orientations="turned:16x16x16+sym",
             substeps=1, step=0.1, final_strain=25.0)


def parse_arguments(argv=None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        description="Drained triaxial compression test by finite elements (3D-H law).",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    parser.add_argument("--material", choices=["h3d", "elastic"], default="h3d",
                        help="constitutive law at the quadrature points")
    parser.add_argument("--quick", action="store_true",
                        help=f"a quick, coarser run: {QUICK} unless given explicitly")
    parser.add_argument("--mesh", type=Path, default=None,
                        help=f"specimen mesh (.msh) [default: {DEFAULTS['mesh'].name}]")
    parser.add_argument("--p0", type=float, default=200.0, help="confining pressure (kPa)")
    parser.add_argument("--final-strain", type=float, default=None,
                        help=f"final axial strain (%%) [default: {DEFAULTS['final_strain']}]")
    parser.add_argument("--step", type=float, default=None,
                        help=f"axial strain increment (%%) [default: {DEFAULTS['step']}]")
    parser.add_argument("--max-step", type=float, default=None,
                        help="largest axial strain increment (%%) [default: --step]")
    parser.add_argument("--min-step", type=float, default=1e-4,
                        help="smallest axial strain increment before giving up (%%)")
    parser.add_argument("--platens", choices=["smooth", "rough"], default="smooth")
    parser.add_argument("--degree", type=int, default=None,
                        help=f"displacement degree [default: {DEFAULTS['degree']}]")
    parser.add_argument("--write-every", type=int, default=25, help="fields every N steps")
    add_restart_arguments(parser, "results")
    h3d_parameters.add_arguments(parser)
    elastic = parser.add_argument_group("linear elastic law (--material elastic)")
    elastic.add_argument("--young", type=float, default=50.0, help="Young's modulus E (MPa)")
    elastic.add_argument("--poisson", type=float, default=0.3, help="Poisson's ratio")
    args = parser.parse_args(argv)
    if args.output is None:
        args.output = args.restart if args.restart is not None else Path("results")
    preset = QUICK if args.quick else DEFAULTS
    for key in ("mesh", "degree", "step", "final_strain"):
        if getattr(args, key) is None:
            setattr(args, key, preset[key])
    for key in ("orientations", "substeps"):  # --quick: its fidelity, unless given
        if key in preset and getattr(args, f"h3d_{key}") is None:
            setattr(args, f"h3d_{key}", preset[key])
    return args


def build_material(args, log, preload: bool = True):
    """The law, and (3D-H, if ``preload``) its state after isotropic compression to p0."""
    if args.material == "elastic":
        return LinearElastic(args.young * 1e6, args.poisson), None
    from h3d_fenicsx.law.h3d import H3DMaterial
    from h3d_fenicsx.point.laboratory import isotropic_compression

    params = parameters_from_cli(args)
    material = H3DMaterial(params)
    if not preload:
        return material, None
    t0 = time.perf_counter()
    preload = isotropic_compression(material, args.p0 * 1e3, n_steps=20)
    log(f"isotropic compression at the material point to {args.p0} kPa: "
        f"e = {preload.e[-1]:.4f}, {time.perf_counter() - t0:.1f} s")
    return material, preload.state


def _check_values(args) -> None:
    """Check the options that are plain values (the same verdict on every rank).

    Raises:
        ValueError: The first bad value, named as typed (in the units of the option).
    """

    def check(ok, name, value, unit, rule):
        if not (math.isfinite(value) and ok):
            raise ValueError(f"{name} = {value!r}{unit} is not allowed: it must be {rule}")

    check(args.p0 > 0, "p0", args.p0, " kPa", "finite and > 0")
    check(0 < args.final_strain <= 50, "final_strain", args.final_strain, " %",
          "finite and in (0, 50] %")
    check(0 < args.step <= args.final_strain, "step", args.step, " %",
          f"finite, > 0 and <= final_strain ({args.final_strain!r} %)")
    if args.max_step is not None:
        check(args.max_step >= args.step, "max_step", args.max_step, " %",
              f"finite and >= step ({args.step!r} %)")
    check(0 < args.min_step <= args.step, "min_step", args.min_step, " %",
          f"finite, > 0 and <= step ({args.step!r} %)")
    check(args.degree in (1, 2, 3), "degree", args.degree, "", "1, 2 or 3")
    check(args.write_every >= 0, "write_every", args.write_every, "",
          "an integer >= 0 (0: fields at the end only)")
    if args.checkpoint_every is not None:
        check(args.checkpoint_every >= 1, "checkpoint_every", args.checkpoint_every, "",
              "an integer >= 1 (load steps)")
    check(args.checkpoint_minutes > 0, "checkpoint_minutes", args.checkpoint_minutes, " min",
          "finite and > 0")
    # Both laws' options are checked whichever is used: a bad value is never ignored.
    check(args.young > 0, "young", args.young, " MPa", "finite and > 0")
    check(-1 < args.poisson < 0.5, "poisson", args.poisson, "", "finite and in (-1, 0.5)")
    name = parameters_from_cli(args).orientations  # the parameter file and values
    if ALIASES.get(name, name).startswith("axisym:"):
        raise ValueError(f"orientations = {name!r} is not allowed here: an axisym: set is "
                         "valid only for loading axisymmetric about x1, and the specimen is "
                         "loaded along x3 (use a full set, e.g. turned:16x16x16+sym)")


def _check_mesh_file(path: Path) -> None:
    """Check that ``path`` is a readable specimen mesh, as cheaply as possible (rank 0).

    The header is read first (gmsh would otherwise interpret a file that is not a
    mesh as a script), then the file is merged by gmsh and its volume and physical
    groups are checked, as :func:`h3d_fenicsx.fem.mesh.read_specimen` needs them.

    Raises:
        ValueError: The file is missing, unreadable or not a specimen mesh.
    """
    from h3d_fenicsx.fem.mesh import BOTTOM, LATERAL, TOP, gmsh_model

    name = repr(str(path))
    hint = (f"; generate one with 'python -m h3d_fenicsx.fem.mesh {path}' or use one of "
            "meshes/*.msh")
    with gmsh_model(path, hint) as gmsh:
        if not gmsh.model.getEntities(3):
            raise ValueError(f"mesh file {name} is not a specimen mesh: it has no volume")
        found = {tag for dim, tag in gmsh.model.getPhysicalGroups(2)}
        missing = {BOTTOM, TOP, LATERAL} - found
        if missing:
            raise ValueError(f"mesh file {name} lacks the physical groups {sorted(missing)} "
                             f"(bottom={BOTTOM}, top={TOP}, lateral={LATERAL})")


def check_arguments(args, comm) -> str | None:
    """Check every option before any work; the first error message, the same on all ranks.

    Values are checked on every rank, files (mesh, results folder) on rank 0; one
    collective call shares the verdict, so that all ranks stop together.
    """
    error = None
    try:
        _check_values(args)
        if comm.rank == 0:
            _check_mesh_file(Path(args.mesh))
            check_writable_folder(args.output, f"output = {str(args.output)!r}")
            if args.restart is not None:
                from h3d_fenicsx.fem.checkpoint import find_checkpoint, load_meta

                load_meta(find_checkpoint(args.restart))  # complete and readable
    except ValueError as exc:
        error = str(exc)
    return next((e for e in comm.allgather(error) if e is not None), None)


def _continue_command(output: Path) -> str:
    """The command line of this run with ``--restart OUTPUT`` (and no earlier --restart)."""
    from h3d_fenicsx.fem.run_control import continue_command

    return continue_command(sys.argv[1:], output, MPI.COMM_WORLD.size, sys.argv[0])


def rank0_print(comm):
    """A print function that prints on rank 0 only (flushed)."""

    def _print(*args, **kwargs):
        if comm.rank == 0:
            print(*args, **kwargs, flush=True)

    return _print


def profile_lines(timers, counters, total: float) -> list[str]:
    """The run's profile (rank 0's timers) and its counts, as printed lines.

    The wall time is split into parts that add up to ``total``: the solves
    (constitutive updates, assembly, linear solves and the rest of SNES), the setup
    before the load stepping (mesh, spaces, forms, the isotropic stage without its
    solves), the output (history rows and their averages, fields, checkpoints, the
    plot) and what remains: the state bookkeeping of the steps (snapshots, commits,
    event commits) and Python. The event loop is a share of the solves, not a part.
    """
    from h3d_fenicsx.fem.loading import SOLVE_TIMERS

    parts = {k: timers.get(k, 0.0) for k in SOLVE_TIMERS}
    parts["setup"] = timers.get("setup", 0.0)
    parts["output"] = timers.get("output", 0.0) + timers.get("checkpoint", 0.0)
    parts["state bookkeeping and other"] = total - sum(parts.values())
    event_loop = timers.get("event loop", 0.0)
    lines = [
        "time (rank 0): " + ", ".join(f"{k} {v:.1f} s ({100 * v / total:.0f} %)"
                                      for k, v in parts.items()),
        f"the load stepping took {timers.get('load stepping', 0.0):.1f} s, the event loop "
        f"{event_loop:.1f} s ({100 * event_loop / total:.0f} % of the run; its constitutive "
        "updates, assembly and solves included)",
    ]
    names = ("constitutive updates", "stress-only updates", "tangent re-evaluations",
             "points updated", "jacobians", "linear solves", "predictor solves",
             "predictor fallbacks", "newton iterations", "event rounds",
             "re-equilibration solves", "state bytes copied", "state buffers allocated")
    for phase in ("", "increment: ", "event loop: "):
        counts = [f"{n} {counters[phase + n]}" for n in names if phase + n in counters]
        if counts:
            lines.append(f"counts (rank 0) {phase or 'total: '}" + ", ".join(counts))
    return lines


def main(argv=None) -> int:
    comm = MPI.COMM_WORLD
    log = rank0_print(comm)
    args = parse_arguments(argv)

    # 1. Options, checked before any work (status 2 and the message naming the value).
    error = check_arguments(args, comm)
    if error is not None:
        log(f"error: {error}")
        return 2
    from h3d_fenicsx.fem.checkpoint import CheckpointError
    from h3d_fenicsx.fem.solver import StepFailure
    from h3d_fenicsx.fem.triaxial import RunInterrupted, TriaxialSettings, run_triaxial

    settings = TriaxialSettings(
        mesh=args.mesh,
        confining_pressure=args.p0 * 1e3,
        final_axial_strain=args.final_strain / 100,
        axial_step=args.step / 100,
        max_axial_step=None if args.max_step is None else args.max_step / 100,
        min_axial_step=args.min_step / 100,
        platens=args.platens,
        degree=args.degree,
        quadrature_degree=max(1, 2 * (args.degree - 1)),
        write_every=args.write_every,
        output=args.output,
    )
    try:
        settings.validate()
        # 2. The material (and its preloaded state, unless the run is continued).
        if args.restart is not None:
            material, initial_state = build_material(args, log, preload=False)
        else:
            material, initial_state = build_material(args, log)
    except (ValueError, FileNotFoundError) as exc:
        log(f"error: {exc}")
        return 2
    except DriverError as exc:  # the preload did not converge: a collapse, not an input
        log(f"error: the isotropic compression at the material point failed: {exc}")
        return 1

    # 3. The test.
    t0 = time.perf_counter()
    log(f"drained triaxial test: p0 = {args.p0} kPa, to {args.final_strain} % axial strain, "
        f"increment {args.step} %, {args.platens} platens, {comm.size} MPI rank(s)")
    log(f"material: {material.describe()}")
    hook = os.environ.get("H3D_TEST_INTERRUPT_AT_STEP")  # test hook: as if SIGTERM came
    try:
        history, specimen, stepper = run_triaxial(
            comm, settings, material, initial_state=initial_state, log=log,
            metadata={"command_line": sys.argv}, restart=args.restart,
            checkpoint_every=args.checkpoint_every,
            checkpoint_wall_s=60.0 * args.checkpoint_minutes,
            interrupt_at_step=int(hook) if hook else None,
        )
    except CheckpointError as exc:
        log(f"error: cannot continue from {str(args.restart)!r}: {exc}")
        return 2
    except RunInterrupted as exc:
        log(f"interrupted: {exc}; checkpoint in {exc.checkpoint}\n"
            f"continue with: {_continue_command(args.output)}")
        return 3
    except StepFailure as exc:
        log(f"error: the run collapsed: {exc}\n"
            f"the results up to the last converged step are in {settings.output}/ "
            f"(with a checkpoint of it in {settings.output}/checkpoint)")
        return 1

    # 4. Summary: where the time went, and the work counted.
    total = time.perf_counter() - t0
    log(f"done in {total:.1f} s: {len(history['step']) - 1} steps, {stepper.n_failures} cut-backs, "
        f"{int(history['events'].sum())} buckling events committed")
    for line in profile_lines(specimen.timers, specimen.counters, total):
        log(line)
    log(f"results in {settings.output}/: history.csv, history.png, fields.xdmf, run.json")
    return 0


if __name__ == "__main__":
    sys.exit(main())
