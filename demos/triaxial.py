"""Drained triaxial compression of a cylindrical specimen, by finite elements.

Run it (inside the image, from the project folder)::

    mpirun -n 2 python demos/triaxial.py                 # defaults
    python demos/triaxial.py --help                      # every option

What it does, from top to bottom:

1. reads the options and checks them (bad values stop here, before any mesh
   is read);
2. builds the material at every quadrature point;
3. isotropic compression to the confining pressure, then axial compression by
   a prescribed displacement of the top platen, the lateral pressure held;
4. writes, in the results folder: ``history.csv`` (one row per load step),
   ``history.png`` (q, eps_v and q/p against eps_a), ``fields.xdmf/.h5``
   (displacement, stress and per-point quantities as cell averages, every
   ``--write-every`` steps; open in ParaView) and ``run.json`` (the options,
   the parameters, the mesh checksum and the versions).

Signs in the outputs follow soil mechanics: compression positive.
"""

import argparse
import sys
import time
from pathlib import Path

from mpi4py import MPI

from h3d_fenicsx.elastic import LinearElastic
from h3d_fenicsx.output import rank0_print
from h3d_fenicsx.solver import StepFailure
from h3d_fenicsx.triaxial import TriaxialSettings, run_triaxial

HERE = Path(__file__).resolve().parent
DEFAULT_MESH = HERE.parent / "meshes" / "cylinder_n3.msh"


def parse_arguments(argv=None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        description="Drained triaxial compression test by finite elements.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    parser.add_argument("--material", choices=["elastic"], default="elastic",
                        help="constitutive law at the quadrature points")
    parser.add_argument("--mesh", type=Path, default=DEFAULT_MESH, help="specimen mesh (.msh)")
    parser.add_argument("--p0", type=float, default=200.0, help="confining pressure (kPa)")
    parser.add_argument("--final-strain", type=float, default=5.0,
                        help="final axial strain (%%)")
    parser.add_argument("--step", type=float, default=0.5, help="axial strain increment (%%)")
    parser.add_argument("--min-step", type=float, default=1e-4,
                        help="smallest axial strain increment before giving up (%%)")
    parser.add_argument("--platens", choices=["smooth", "rough"], default="smooth")
    parser.add_argument("--degree", type=int, default=2, help="displacement degree")
    parser.add_argument("--write-every", type=int, default=5, help="fields every N steps")
    parser.add_argument("--output", type=Path, default=Path("results"), help="results folder")
    elastic = parser.add_argument_group("linear elastic law")
    elastic.add_argument("--young", type=float, default=50.0, help="Young's modulus E (MPa)")
    elastic.add_argument("--poisson", type=float, default=0.3, help="Poisson's ratio")
    return parser.parse_args(argv)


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
        min_axial_step=args.min_step / 100,
        platens=args.platens,
        degree=args.degree,
        write_every=args.write_every,
        output=args.output,
    )
    try:
        settings.validate()
        # 2. The material.
        material = LinearElastic(args.young * 1e6, args.poisson)
    except (ValueError, FileNotFoundError) as exc:
        log(f"error: {exc}")
        return 2

    # 3. The test.
    t0 = time.perf_counter()
    log(f"drained triaxial test: {material.describe()}, p0 = {args.p0} kPa, "
        f"to {args.final_strain} % axial strain, {args.platens} platens")
    try:
        history, specimen, stepper = run_triaxial(comm, settings, material, log=log)
    except StepFailure as exc:
        log(f"error: the run collapsed: {exc}\n"
            f"the results up to the last converged step are in {settings.output}/")
        return 1

    # 4. Summary.
    timers = ", ".join(f"{k} {v:.1f} s" for k, v in specimen.timers.items())
    log(f"done in {time.perf_counter() - t0:.1f} s ({len(history['step']) - 1} steps, "
        f"{stepper.n_failures} cut-backs); {timers}")
    log(f"results in {settings.output}/: history.csv, history.png, fields.xdmf, run.json")
    return 0


if __name__ == "__main__":
    sys.exit(main())
