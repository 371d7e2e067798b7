"""Plane-strain biaxial compression at a material point (the reference of the 2D FE).

A biaxial test in plane strain (x1, x2 in the plane, x3 out of it) prescribes the
axial strain increment along ``x2``, holds the lateral stress ``sigma_11`` at the
confining pressure and the in-plane shear stress ``sigma_12`` at zero (smooth rigid
platens), and keeps the out-of-plane strains ``eps_33 = eps_23 = eps_13 = 0``. The
out-of-plane stresses ``sigma_33`` (and ``sigma_13``, ``sigma_23`` for an
anisotropic orientation set) are whatever the law gives: they are reported, and do
no work in the 2D equilibrium.

This is the per-component mixed control of the drivers
(:func:`h3d_fenicsx.point.laboratory.mixed_path` with the control ``"seeees"``): two
unknown strain components (``eps_11``, ``eps_12``), two stress targets, so a step
is solved, cut back and run through the event loop exactly as the FE step is.

The deviator reported is the in-plane one, ``q = sigma_a - sigma_r`` with
``sigma_a = sigma_22`` and ``sigma_r = sigma_11`` (compression positive), and the
volumetric strain is ``eps_v = eps_11 + eps_22`` (plane strain).
"""

from __future__ import annotations

import numpy as np

from h3d_fenicsx.law.material import Material
from h3d_fenicsx.point.driver import (
    DriverError,
    DriverOptions,
    PointResults,
    _check_positive,
    _n_increments,
)
from h3d_fenicsx.point.laboratory import (
    PathSegment,
    drained_triaxial,
    isotropic_compression,
    mixed_path,
)

#: Per-component control (order xx, yy, zz, yz, xz, xy): lateral stress, axial strain,
#: the three out-of-plane strains, in-plane shear stress.
PLANE_STRAIN_CONTROL = "seeees"


def plane_strain_biaxial(material: Material, state, eps_a_max: float, d_eps: float,
                         confining: float, options: DriverOptions | None = None,
                         strain=None) -> PointResults:
    """Drained plane-strain biaxial compression along x2, lateral stress on x1.

    Args:
        material: Any :class:`Material`.
        state: Committed starting state (e.g. an isotropic compression to ``confining``).
        eps_a_max: Final axial strain from the start (fraction), > 0.
        d_eps: Axial strain increment per step (compression), > 0; a whole number of
            increments must make ``eps_a_max``.
        confining: Lateral stress ``sigma_11`` (Pa, compression positive), > 0.
        options: :class:`DriverOptions` (``shear`` is not used: the control says).
        strain: Total strain of ``state`` (material convention).

    Returns:
        The :class:`PointResults` of :func:`mixed_path` (``axis = "x2"``), with the
        in-plane deviator in ``meta["q_biaxial"]`` and ``meta["eps_v_plane"]`` (arrays,
        one entry per step, entry 0 the start).
    """
    eps_a_max = _check_positive("eps_a_max", eps_a_max)
    d_eps = _check_positive("d_eps", d_eps)
    confining = _check_positive("confining", confining, " Pa")
    n = _n_increments(eps_a_max, d_eps)
    segment = PathSegment(PLANE_STRAIN_CONTROL, [confining, d_eps, 0.0, 0.0, 0.0, 0.0], n)
    res = mixed_path(material, state, [segment], axis="x2", options=options, strain=strain)
    res.test = "plane_strain"
    res.meta.update(confining=confining, d_eps=d_eps, eps_a_max=eps_a_max)
    res.meta["q_biaxial"] = biaxial_deviator(res)
    res.meta["eps_v_plane"] = res.eps_v  # eps_33 = 0: the 3D trace is the in-plane one
    return res


def biaxial_deviator(res: PointResults) -> np.ndarray:
    """In-plane deviator ``sigma_22 - sigma_11`` (Pa, compression positive) per step."""
    return res.stress[:, 1] - res.stress[:, 0]


def presheared_state(material: Material, state, confining: float, prestrain: float,
                     axis: str = "x3", strain=None) -> np.ndarray:
    """A weakened state at the same isotropic stress: shear, then back to ``confining``.

    From ``state`` (isotropic at ``confining``), a drained triaxial compression of
    ``prestrain`` along ``axis``, then the stresses are brought back to the isotropic
    ``confining`` (stress control). The meso-structures that buckled on the way stay
    buckled (paper: irreversible), so the state carries the same stress with fewer
    load-carrying meso-structures: a weaker material with almost the same void ratio.
    It stands in for a looser zone (a per-point initial void ratio, which the kernel
    does not take yet) as the imperfection of a boundary value problem.

    Args:
        material: The law.
        state: Isotropic state at ``confining`` ``[1, m]``.
        confining: Isotropic stress (Pa, compression positive), > 0.
        prestrain: Axial strain of the pre-shear (fraction), > 0, e.g. 1e-3.
        axis: Axis of the pre-shear (``"x3"``: out of the plane of a 2D specimen).
        strain: Total strain of ``state``.

    Returns:
        The state ``[1, m]``.

    Raises:
        DriverError: The pre-shear or the return to ``confining`` failed.
    """
    prestrain = _check_positive("prestrain", prestrain)
    sheared = drained_triaxial(material, state, prestrain, prestrain / 5, axis=axis,
                               confining=confining, strain=strain)
    back = isotropic_compression(material, confining, 10, state=sheared.state,
                                 strain=sheared.end_strain)
    if "failed" in back.meta:
        raise DriverError(f"presheared state: {back.meta['failed']}")
    return back.state
