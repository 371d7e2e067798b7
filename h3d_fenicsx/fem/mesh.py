"""The cylindrical triaxial specimen: generation with gmsh and reading into DOLFINx.

The specimen is a cylinder of diameter ``D`` and height ``H = 2 D`` with its axis
along ``x3`` (z), the bottom face at ``z = 0``. Physical groups:

=========  ===  =====================================
group      tag  entity
=========  ===  =====================================
bottom     1    face z = 0
top        2    face z = H
lateral    3    the curved face
specimen   1    the volume
=========  ===  =====================================

The mesh is a triangulated disk extruded in layers of tetrahedra, so the
lateral facets are vertical and the specimen is an exact prism. The centres of
the two end faces are mesh vertices (an embedded point, extruded), and so is
the point ``(D/2, 0, 0)`` on the bottom rim: the rigid-body constraints of the
smooth-platen test use them.

Generate the stored meshes with ``python -m h3d_fenicsx.fem.mesh`` (see ``--help``).
"""

from __future__ import annotations

import argparse
import contextlib
from collections.abc import Iterator
from pathlib import Path

BOTTOM, TOP, LATERAL = 1, 2, 3
SPECIMEN = 1

#: Default specimen size (m): a 50 mm x 100 mm laboratory sample.
DEFAULT_DIAMETER = 0.05


@contextlib.contextmanager
def gmsh_model(path: str | Path, hint: str = "") -> Iterator:
    """A gmsh ``.msh`` file loaded into a gmsh model, to inspect it (serial, no MPI).

    Yields the ``gmsh`` module with the file merged into a fresh model; gmsh is
    finalised on exit.

    Args:
        path: The mesh file.
        hint: Appended to the message when the file does not exist (how to make one).

    Raises:
        ValueError: One line naming the file: missing, unreadable, not a ``.msh`` file
            (it does not start with ``$MeshFormat``), or rejected by gmsh.
    """
    path = Path(path)
    name = repr(str(path))
    if not path.is_file():
        what = "is a folder" if path.is_dir() else "does not exist"
        raise ValueError(f"mesh file {name} {what}{hint}")
    try:
        with path.open("rb") as f:
            head = f.read(64)
    except OSError as exc:
        raise ValueError(f"mesh file {name} cannot be read: {exc.strerror or exc}") from None
    if not head.lstrip().startswith(b"$MeshFormat"):
        raise ValueError(f"mesh file {name} is not a gmsh .msh file (it does not start with "
                         "$MeshFormat)")
    import gmsh

    gmsh.initialize()
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.model.add("check")
        try:
            gmsh.merge(str(path))
        except Exception as exc:  # gmsh raises plain Exceptions on bad files
            first = (str(exc).strip().splitlines() or ["unknown error"])[0]
            raise ValueError(f"mesh file {name} could not be read as a gmsh mesh: "
                             f"{first}") from None
        yield gmsh
    finally:
        gmsh.finalize()


def generate_cylinder(
    path: str | Path,
    diameter: float = DEFAULT_DIAMETER,
    slenderness: float = 2.0,
    cells_across: int = 4,
    order: int = 1,
) -> Path:
    """Mesh a cylinder with gmsh and write it as a ``.msh`` file (format 4.1).

    Args:
        path: Output file.
        diameter: Specimen diameter D (m), > 0.
        slenderness: Height over diameter H/D, > 0 (2 for the standard test).
        cells_across: Resolution: target number of element edges across the
            diameter (the mesh size is D / cells_across), >= 1.
        order: Geometric order of the tetrahedra (1 or 2).

    Returns:
        The path written.
    """
    import gmsh

    if not diameter > 0 or not slenderness > 0:
        raise ValueError(f"diameter = {diameter} and slenderness = {slenderness} must be > 0")
    if cells_across < 1:
        raise ValueError(f"cells_across = {cells_across} must be >= 1")
    path = Path(path)
    radius, height = diameter / 2, diameter * slenderness
    gmsh.initialize()
    gmsh.option.setNumber("General.Terminal", 0)
    try:
        gmsh.model.add("triaxial_specimen")
        occ = gmsh.model.occ
        size = diameter / cells_across
        # A triangulated disk extruded in layers (each prism split into
        # tetrahedra): the lateral facets are exactly vertical, so a
        # homogeneous deformation is an exact discrete solution of the
        # smooth-platen test.
        disk = occ.addDisk(0, 0, 0, radius, radius)
        centre = occ.addPoint(0, 0, 0)
        occ.synchronize()
        gmsh.model.mesh.embed(0, [centre], 2, disk)
        layers = max(1, round(height / size))
        extruded = occ.extrude([(2, disk)], 0, 0, height, numElements=[layers], recombine=False)
        occ.synchronize()
        volume = next(tag for dim, tag in extruded if dim == 3)
        top = extruded[0][1]
        lateral = [tag for dim, tag in extruded[2:] if dim == 2]
        gmsh.model.addPhysicalGroup(2, [disk], BOTTOM, name="bottom")
        gmsh.model.addPhysicalGroup(2, [top], TOP, name="top")
        gmsh.model.addPhysicalGroup(2, lateral, LATERAL, name="lateral")
        gmsh.model.addPhysicalGroup(3, [volume], SPECIMEN, name="specimen")
        gmsh.option.setNumber("Mesh.MeshSizeMin", size)
        gmsh.option.setNumber("Mesh.MeshSizeMax", size)
        gmsh.option.setNumber("Mesh.MeshSizeFromCurvature", 0)
        gmsh.option.setNumber("General.NumThreads", 1)
        gmsh.option.setNumber("Mesh.RandomSeed", 0)  # reproducible meshes
        gmsh.model.mesh.generate(3)
        gmsh.model.mesh.setOrder(order)
        gmsh.option.setNumber("Mesh.MshFileVersion", 4.1)
        path.parent.mkdir(parents=True, exist_ok=True)
        gmsh.write(str(path))
    finally:
        gmsh.finalize()
    return path


def read_specimen(path: str | Path, comm):
    """Read a specimen mesh written by :func:`generate_cylinder`.

    Args:
        path: The ``.msh`` file.
        comm: MPI communicator.

    Returns:
        ``(mesh, facet_tags, height, radius)``.

    Raises:
        FileNotFoundError: The file does not exist (checked on every rank
            before any collective work starts).
        ValueError: The file is not a readable specimen mesh.
    """
    import numpy as np
    from dolfinx.io import gmsh as gmshio
    from mpi4py import MPI

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(
            f"mesh file {str(path)!r} does not exist; generate one with "
            f"'python -m h3d_fenicsx.fem.mesh {path}' or pick one of meshes/*.msh"
        )
    import gmsh

    # Read on rank 0 and tell the others whether it worked before entering the
    # collective mesh distribution (a failure there would otherwise hang them).
    # gmsh.merge runs a file that is not a mesh as a .geo script: look at the header
    # first (every .msh format, ASCII or binary, starts with $MeshFormat).
    error = None
    if comm.rank == 0:
        try:
            with path.open("rb") as f:
                if not f.read(64).lstrip().startswith(b"$MeshFormat"):
                    error = "it does not start with $MeshFormat"
        except OSError as exc:
            error = exc.strerror or str(exc)
    if error is None and comm.rank == 0:
        gmsh.initialize()
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.model.add("specimen")
        try:
            gmsh.merge(str(path))
            if not gmsh.model.getEntities(3):
                error = "it has no volume"
        except Exception as exc:  # gmsh raises plain Exceptions on bad files
            error = (str(exc).strip().splitlines() or ["unknown error"])[0]
        if error is not None:
            gmsh.finalize()
    error = comm.bcast(error, root=0)
    if error is not None:
        raise ValueError(f"mesh file {str(path)!r} could not be read as a gmsh mesh: {error}")
    data = gmshio.model_to_mesh(gmsh.model, comm, 0, gdim=3)
    if comm.rank == 0:
        gmsh.finalize()
    mesh, facet_tags = data.mesh, data.facet_tags
    if facet_tags is None or mesh.topology.dim != 3:
        raise ValueError(f"mesh file {str(path)!r} is not a 3D specimen with tagged faces")
    found = comm.allreduce({int(t) for t in np.unique(facet_tags.values)}, op=MPI.BOR)
    missing = {BOTTOM, TOP, LATERAL} - found
    if missing:
        raise ValueError(
            f"mesh file {str(path)!r} lacks the physical groups {sorted(missing)} "
            f"(bottom={BOTTOM}, top={TOP}, lateral={LATERAL})"
        )
    x = mesh.geometry.x
    height = comm.allreduce(float(x[:, 2].max()) if len(x) else -np.inf, op=MPI.MAX)
    radius = comm.allreduce(
        float(np.hypot(x[:, 0], x[:, 1]).max()) if len(x) else -np.inf, op=MPI.MAX
    )
    return mesh, facet_tags, height, radius


def main(argv=None) -> None:
    """Command line: mesh a specimen (``python -m h3d_fenicsx.fem.mesh OUTPUT.msh``).

    Every option and the output path are checked before gmsh starts: a bad one
    (NaN included) exits with status 2 and a last line naming it, as argparse's
    own errors do.
    """
    import math
    import os
    import tempfile

    parser = argparse.ArgumentParser(
        prog="python -m h3d_fenicsx.fem.mesh", description="Mesh a cylindrical triaxial specimen.",
        epilog="A bad value (out of range, NaN) or an output that cannot be written exits "
               "with status 2 before any meshing.",
    )
    parser.add_argument("output", type=Path,
                        help="output .msh file (its folder is created and must be writable)")
    parser.add_argument("--diameter", type=float, default=DEFAULT_DIAMETER, help="D in m, > 0")
    parser.add_argument("--slenderness", type=float, default=2.0, help="H/D, > 0")
    parser.add_argument(
        "--cells-across", type=int, default=4, help="element edges across the diameter, >= 1"
    )
    args = parser.parse_args(argv)
    for name, value, unit in (("diameter", args.diameter, " m"),
                              ("slenderness", args.slenderness, "")):
        if not (math.isfinite(value) and value > 0):
            parser.error(f"{name} = {value!r}{unit} is not allowed: it must be finite and > 0")
    if args.cells_across < 1:
        parser.error(f"cells_across = {args.cells_across!r} is not allowed: it must be an "
                     "integer >= 1")
    out = args.output
    if out.suffix != ".msh":
        parser.error(f"output = {str(out)!r} is not allowed: it must end in .msh")
    if out.is_dir():
        parser.error(f"output = {str(out)!r} is not allowed: it is a folder")
    try:  # the folder exists (created) and takes a file
        out.parent.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(dir=out.parent, prefix=".h3d-write-test-")
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        why = ("a file is in the way" if isinstance(exc, FileExistsError | NotADirectoryError)
               else exc.strerror or exc)
        parser.error(f"output = {str(out)!r} is not allowed: the folder {str(out.parent)!r} "
                     f"cannot be created or written ({why})")
    out = generate_cylinder(out, args.diameter, args.slenderness, args.cells_across)
    print(f"wrote {out}")

if __name__ == "__main__":
    main()
