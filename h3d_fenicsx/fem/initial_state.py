"""The initial state of an FE model from a void-ratio field (issue 13, item 2).

Every quadrature point takes the e0 of the field at its coordinates
(:mod:`h3d_fenicsx.fem.void_ratio_field`), starts stress-free at its own alpha0
(eq. 20) and is compressed isotropically to the confining pressure at the material
point (:func:`h3d_fenicsx.point.batch.isotropic_states`). The check of the values is
collective: every rank raises the same error (the first bad point of the lowest rank),
so that no rank is left waiting in a collective call.
"""

from __future__ import annotations

import numpy as np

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
