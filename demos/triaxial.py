"""Drained triaxial compression of a cylindrical specimen with the 3D-H law.

Run it (inside the image, from the project folder)::

    mpirun -n 2 python demos/triaxial.py            # the default test (about 2 minutes)
    mpirun -n 2 python demos/triaxial.py --quick    # a coarser version (seconds)
    python demos/triaxial.py --help                 # every option

What it does, from top to bottom:

1. reads the options and checks them: a bad value (a parameter out of range,
   an unknown orientation set, a confining pressure <= 0, a missing mesh)
   stops here with a message naming it, before any mesh is read;
2. builds the 3D-H material (``--material elastic`` for the reference law) and,
   at one material point, compresses it isotropically to the confining
   pressure (paper section 4.2); that state is copied to every quadrature
   point of the specimen;
3. compresses the specimen axially by displacing the top platen, with the
   lateral pressure held (drained), in load steps that are cut back and
   retried when Newton fails and grown again after easy steps; buckling events
   of the meso-structures are committed and re-equilibrated inside each step;
4. writes, in the results folder: ``history.csv`` (one row per load step),
   ``history.png`` (q, eps_v and q/p against eps_a), ``fields.xdmf/.h5``
   (displacement, stress and the per-point quantities -- void ratio, buckled
   and sliding fractions, mean opening angles -- as cell averages, every
   ``--write-every`` steps; open in ParaView) and ``run.json`` (options,
   parameters, mesh checksum, versions).

Signs in the outputs follow soil mechanics: compression positive. A run that
collapses exits with status 1 and keeps what it wrote.
"""

import argparse
import sys
import time
from pathlib import Path

from mpi4py import MPI

from h3d_fenicsx.fem.output import rank0_print
from h3d_fenicsx.fem.solver import StepFailure
from h3d_fenicsx.fem.triaxial import TriaxialSettings, run_triaxial
from h3d_fenicsx.law import parameters as h3d_parameters
from h3d_fenicsx.law.elastic import LinearElastic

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
    parser.add_argument("--output", type=Path, default=Path("results"), help="results folder")
    h3d_parameters.add_arguments(parser)
    elastic = parser.add_argument_group("linear elastic law (--material elastic)")
    elastic.add_argument("--young", type=float, default=50.0, help="Young's modulus E (MPa)")
    elastic.add_argument("--poisson", type=float, default=0.3, help="Poisson's ratio")
    args = parser.parse_args(argv)
    preset = QUICK if args.quick else DEFAULTS
    for key in ("mesh", "degree", "step", "final_strain"):
        if getattr(args, key) is None:
            setattr(args, key, preset[key])
    for key in ("orientations", "substeps"):  # --quick: its fidelity, unless given
        if key in preset and getattr(args, f"h3d_{key}") is None:
            setattr(args, f"h3d_{key}", preset[key])
    return args


def build_material(args, log):
    """The law, and (3D-H) its state after isotropic compression to p0."""
    if args.material == "elastic":
        return LinearElastic(args.young * 1e6, args.poisson), None
    from h3d_fenicsx.law.h3d import H3DMaterial
    from h3d_fenicsx.point.drivers import isotropic_compression

    params = h3d_parameters.from_args(args)
    material = H3DMaterial(params)
    if not args.p0 > 0:  # checked again by the settings; before the preload here
        raise ValueError(f"confining pressure p0 = {args.p0 * 1e3!r} Pa must be > 0")
    t0 = time.perf_counter()
    preload = isotropic_compression(material, args.p0 * 1e3, n_steps=20)
    log(f"isotropic compression at the material point to {args.p0} kPa: "
        f"e = {preload.e[-1]:.4f}, {time.perf_counter() - t0:.1f} s")
    return material, preload.state


def main(argv=None) -> int:
    comm = MPI.COMM_WORLD
    log = rank0_print(comm)
    args = parse_arguments(argv)

    # 1. Options, checked before any work.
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
        # 2. The material (and its preloaded state).
        material, initial_state = build_material(args, log)
    except (ValueError, FileNotFoundError) as exc:
        log(f"error: {exc}")
        return 2

    # 3. The test.
    t0 = time.perf_counter()
    log(f"drained triaxial test: p0 = {args.p0} kPa, to {args.final_strain} % axial strain, "
        f"increment {args.step} %, {args.platens} platens, {comm.size} MPI rank(s)")
    log(f"material: {material.describe()}")
    try:
        history, specimen, stepper = run_triaxial(
            comm, settings, material, initial_state=initial_state, log=log,
            metadata={"command_line": sys.argv},
        )
    except StepFailure as exc:
        log(f"error: the run collapsed: {exc}\n"
            f"the results up to the last converged step are in {settings.output}/")
        return 1

    # 4. Summary: where the time went.
    total = time.perf_counter() - t0
    t = specimen.timers
    log(f"done in {total:.1f} s: {len(history['step']) - 1} steps, {stepper.n_failures} cut-backs, "
        f"{int(history['events'].sum())} buckling events committed")
    # The first three cover the whole run, event loop included; the rest is mesh and
    # material setup, state copies (commit/revert), event commits and output.
    parts = {k: t.get(k, 0.0) for k in ("constitutive", "assembly", "linear solve and other")}
    parts["setup, state bookkeeping and output"] = total - sum(parts.values())
    log("time (rank 0): " + ", ".join(f"{k} {v:.1f} s" for k, v in parts.items())
        + f"; the event loop took {t.get('event loop', 0.0):.1f} s of the total (its "
        "constitutive updates, assembly and solves included)")
    log(f"results in {settings.output}/: history.csv, history.png, fields.xdmf, run.json")
    return 0


if __name__ == "__main__":
    sys.exit(main())
