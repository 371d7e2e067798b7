"""The initial state of an FE model from a void-ratio field.

Every quadrature point takes the e0 of the field at its coordinates
(:mod:`h3d_fenicsx.fem.void_ratio_field`), starts stress-free at its own alpha0
(eq. 20) and is compressed isotropically to the confining pressure at the material
point (:func:`h3d_fenicsx.point.batch.isotropic_states`). The check of the values is
collective: every rank raises the same error (the first bad point of the lowest rank),
so that no rank is left waiting in a collective call.
"""

from __future__ import annotations

import numpy as np
from dolfinx import fem

from h3d_fenicsx.fem.operator import MaterialOperator
from h3d_fenicsx.fem.void_ratio_field import check_values
from h3d_fenicsx.law.parameters import E0_MAX, E0_MIN
from h3d_fenicsx.point.batch import isotropic_states


def field_values(operator: MaterialOperator, field) -> np.ndarray:
    """The field at the local points (owned, then ghost), checked on every rank.

    Raises:
        ValueError: on every rank, naming the first point outside the e0 domain.
    """
    x = operator.point_coordinates()
    values = np.asarray(field(x), dtype=np.float64)
    error = None
    try:
        if values.shape != (x.shape[0],):
            raise ValueError(f"the e0 field returned shape {values.shape}, expected "
                             f"({x.shape[0]},): one value per point")
        check_values(values, x, E0_MIN, E0_MAX)
    except ValueError as exc:
        error = str(exc)
    errors = operator.mesh.comm.allgather(error)
    first = next((e for e in errors if e is not None), None)
    if first is not None:
        raise ValueError(first)
    return values


def preloaded_states(operator: MaterialOperator, field, p0: float, n_steps: int = 20,
                     axis: str = "x2") -> np.ndarray:
    """``[n_points, m]`` states at the isotropic ``p0``, each from the field's e0.

    Distinct values are preloaded once (a zone: the homogeneous preload bit for bit).
    """
    e0 = field_values(operator, field)
    return isotropic_states(operator.material, e0, p0, n_steps, axis=axis)


def zone_field(operator: MaterialOperator, cell_tags, values: dict[int, float], base):
    """A field of material zones: ``values[tag]`` in the cells of that tag, ``base(x)``
    elsewhere (``base`` a field of the coordinates, e.g. :class:`Uniform`).

    The tags (a dolfinx ``MeshTags`` of the cells, e.g. the physical surfaces of a gmsh
    file) are spread to ghost cells through a DG0 function, so every rank sees the
    zones of its ghost points too. Returns a field of *this operator's points* (in
    their order, as :func:`preloaded_states` evaluates it).

    Raises:
        ValueError: a tag of ``values`` that no cell of the mesh carries (on every rank).
    """
    msh = operator.mesh
    dg0 = fem.functionspace(msh, ("DG", 0))
    tag_of_cell = fem.Function(dg0)
    tag_of_cell.x.array[:] = -1.0
    dofs = dg0.dofmap.list[:, 0]
    tag_of_cell.x.array[dofs[cell_tags.indices]] = cell_tags.values
    tag_of_cell.x.scatter_forward()
    n_owned = msh.topology.index_map(msh.topology.dim).size_local
    tags = tag_of_cell.x.array[dofs].astype(np.int64)  # owned, then ghost cells
    present = set(np.concatenate(msh.comm.allgather(np.unique(tags[:n_owned]))).tolist())
    missing = sorted(set(values) - present)
    if missing:
        raise ValueError(f"zone tag(s) {missing} are not allowed: no cell carries them; the "
                         f"mesh's cell tags are {sorted(t for t in present if t >= 0)}")
    point_tags = np.repeat(tags, operator.points_per_cell)

    def field(x):
        if len(x) != len(point_tags):
            raise ValueError(f"a zone field is defined at the {len(point_tags)} points of "
                             f"its operator, not at {len(x)} points")
        out = np.asarray(base(x), dtype=np.float64).copy()
        for tag, v in values.items():
            out[point_tags == tag] = float(v)
        return out

    return field
