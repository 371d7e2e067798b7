"""Laboratory tests on one material point: the classical element tests of soil mechanics.

Isotropic compression, drained and undrained (constant volume) triaxial compression,
oedometric compression and a general mixed stress/strain path, each a sequence of
steps of the driver (:class:`~h3d_fenicsx.point.driver.PointDriver`, whose module
docstring gives the bookkeeping and the sign conventions: everything here is in the
laboratory convention, compression positive, Pa). Staged and cyclic programmes are in
:mod:`h3d_fenicsx.point.paths`, the command line in :mod:`h3d_fenicsx.point.cli`.

Usage::

    from h3d_fenicsx.point.laboratory import isotropic_then_drained
    res = isotropic_then_drained(material, p0=200e3, eps_a_max=0.25, d_eps=1e-4)
    res.q, res.eps_v, res.e       # arrays, one entry per step (entry 0 = start)

and from the command line::

    h3d-point drained --material elastic --p0 200e3 --eps-max 0.01 --d-eps 1e-4 \
        --out results/drained

(``python -m h3d_fenicsx.point`` is the same command line without the installed script.)
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from h3d_fenicsx.law import parameters as h3d_parameters
from h3d_fenicsx.law.h3d import H3DMaterial
from h3d_fenicsx.law.material import Material
from h3d_fenicsx.point.controls import (
    _lateral,
    _shear_control,
    drained_control,
    undrained_control,
)
from h3d_fenicsx.point.driver import (
    _TO_SOIL,
    AXES,
    COMPONENTS,
    DriverError,
    DriverOptions,
    PointDriver,
    PointResults,
    StepControl,
    _check_axis,
    _check_count,
    _check_positive,
    _n_increments,
    _Recorder,
    _run_steps,
    component_control,
    plot_results,
)

__all__ = [
    "PathSegment",
    "drained_triaxial",
    "isotropic_compression",
    "isotropic_then_drained",
    "make_h3d_material",
    "mixed_path",
    "oedometric_compression",
    "plot_results",
    "undrained_triaxial",
]


def make_h3d_material(params=None, event_mode: bool = True, **kwargs) -> H3DMaterial:
    """The 3D-H material (event mode on by default, for the drivers' event loop).

    Args:
        params: An ``H3DParameters`` (default: the shipped default set).
        event_mode: Freeze the buckled set within a step and report events.
        **kwargs: Passed to ``H3DMaterial``.
    """
    if params is None:
        params = h3d_parameters.default_parameters()
    return H3DMaterial(params, event_mode=event_mode, **kwargs)


def _axial_setup(material: Material, state, eps_a_max, d_eps, axis: str,
                 options: DriverOptions | None, strain):
    """The checks and the driver common to the strain-controlled axial tests.

    Returns:
        ``(a, n, opt, drv)``: the axis index, the number of increments, the options and
        the :class:`PointDriver` at the starting state.
    """
    a = _check_axis(axis)
    eps_a_max = _check_positive("eps_a_max", eps_a_max)
    d_eps = _check_positive("d_eps", d_eps)
    n = _n_increments(eps_a_max, d_eps)
    opt = options or DriverOptions()
    return a, n, opt, PointDriver(material, state, opt, strain)


# --------------------------------------------------------------------------------------
# The tests
# --------------------------------------------------------------------------------------


def isotropic_compression(material: Material, p0: float, n_steps: int = 20, state=None,
                          options: DriverOptions | None = None, axis: str = "x1",
                          strain=None) -> PointResults:
    """Isotropic compression to ``p0`` (stress controlled, all six components).

    The mean stress is raised in ``n_steps`` equal increments from the starting
    state (default: the unloaded state, paper section 4.2: meso-structures
    stress-free at alpha0, then isotropic compression to the confining
    pressure); the shear stresses are held at zero.

    Args:
        material: Any :class:`Material`.
        p0: Final isotropic pressure (Pa, compression positive), > 0.
        n_steps: Number of stress increments.
        state: Starting state (default the unloaded state).
        options: :class:`DriverOptions`.
        axis: Axis used for eps_a / q in the record.
        strain: Total strain of ``state`` (material convention), default zero.

    Returns:
        :class:`PointResults`; ``.state`` is the committed state at p0.
    """
    p0 = _check_positive("p0", p0, " Pa")
    n_steps = _check_count("n_steps", n_steps)
    _check_axis(axis)
    opt = options or DriverOptions()
    drv = PointDriver(material, state, opt, strain)
    rec = _Recorder(drv, "isotropic", axis, {"p0": p0, "n_steps": n_steps,
                                              **material.describe()})
    start = -drv.stress.copy()  # soil convention, Mandel
    a = AXES[axis]
    r1, r2 = _lateral(a)
    eye = np.eye(6)
    cols, rows = _shear_control(opt)

    def controls():
        for i in range(1, n_steps + 1):
            # Linear path from the starting stress to (p0, p0, p0, 0, 0, 0).
            s = start + (i / n_steps) * (np.array([p0, p0, p0, 0, 0, 0]) - start)
            if opt.axisymmetric:  # unknowns: axial strain, common lateral strain
                free = np.column_stack([eye[a], eye[r1] + eye[r2]])
                rws = np.vstack([eye[a], 0.5 * (eye[r1] + eye[r2])])
                tgt = -np.array([s[a], 0.5 * (s[r1] + s[r2])])
            else:  # all normal components (and the shear ones unless told) stress controlled
                free = eye[:, [0, 1, 2] + cols]
                rws = eye[[0, 1, 2] + rows]
                tgt = -s[[0, 1, 2] + rows]
            yield StepControl(np.zeros(6), free, rws, tgt, key="isotropic")

    _run_steps(drv, rec, controls())
    return rec.results()


def drained_triaxial(material: Material, state, eps_a_max: float, d_eps: float,
                     axis: str = "x1", confining: float | None = None,
                     options: DriverOptions | None = None, strain=None) -> PointResults:
    """Drained triaxial compression: constant lateral stress, axial strain control.

    Each step prescribes an axial compression increment ``d_eps`` along
    ``axis``; the two lateral normal stresses are held at ``confining`` (and
    the shear stresses at zero, see :class:`DriverOptions`) by Newton on the
    lateral (and shear) strain increments.

    Args:
        material: Any :class:`Material`.
        state: Committed starting state (usually from :func:`isotropic_compression`).
        eps_a_max: Final axial strain from the start of axial loading, > 0.
        d_eps: Axial strain increment per step, > 0; eps_a_max must be a whole
            number of increments.
        axis: Loading axis, ``"x1"``, ``"x2"`` or ``"x3"``.
        confining: Lateral stress (Pa, compression positive) > 0; default the
            mean lateral stress of ``state``.
        options: :class:`DriverOptions`.
        strain: Total strain of ``state`` (material convention).
    """
    a, n, opt, drv = _axial_setup(material, state, eps_a_max, d_eps, axis, options, strain)
    r1, r2 = _lateral(a)
    if confining is None:
        confining = -0.5 * (drv.stress[r1] + drv.stress[r2])
    confining = _check_positive("confining", confining, " Pa")
    ctrl = drained_control(a, d_eps, confining, opt)
    rec = _Recorder(drv, "drained", axis, {"eps_a_max": eps_a_max, "d_eps": d_eps,
                                           "confining": confining, **material.describe()})
    _run_steps(drv, rec, (ctrl for _ in range(n)))
    return rec.results()


def undrained_triaxial(material: Material, state, eps_a_max: float, d_eps: float,
                       axis: str = "x1", options: DriverOptions | None = None,
                       strain=None) -> PointResults:
    """Undrained (constant volume) triaxial compression, axial strain control.

    The volume is held constant (the lateral increments sum to ``d_eps``), the
    two lateral (effective) stresses stay equal to each other (the cell
    pressure and the pore pressure are both isotropic), the shear stresses
    zero. The unknown is the difference of the lateral increments; for an
    isotropic law it stays zero and each lateral increment is ``d_eps / 2``.

    Args: as :func:`drained_triaxial` (no confining pressure).
    """
    a, n, opt, drv = _axial_setup(material, state, eps_a_max, d_eps, axis, options, strain)
    ctrl = undrained_control(a, d_eps, opt)
    rec = _Recorder(drv, "undrained", axis, {"eps_a_max": eps_a_max, "d_eps": d_eps,
                                             **material.describe()})
    _run_steps(drv, rec, (ctrl for _ in range(n)))
    return rec.results()


def oedometric_compression(material: Material, state, eps_a_max: float, d_eps: float,
                           axis: str = "x1", options: DriverOptions | None = None,
                           strain=None) -> PointResults:
    """Oedometric compression: axial strain control, lateral strains zero.

    Shear stresses are held at zero (shear strains free) unless
    ``options.shear == "strain"``.

    Args: as :func:`drained_triaxial` (no confining pressure).
    """
    a, n, opt, drv = _axial_setup(material, state, eps_a_max, d_eps, axis, options, strain)
    inc = [0.0] * 6
    inc[a] = -d_eps
    cols, _ = _shear_control(opt)
    for c in cols:
        inc[c] = None
    ctrl = component_control(inc, np.zeros(6), key="oedometric")
    rec = _Recorder(drv, "oedometric", axis, {"eps_a_max": eps_a_max, "d_eps": d_eps,
                                              **material.describe()})
    _run_steps(drv, rec, (ctrl for _ in range(n)))
    return rec.results()


@dataclass
class PathSegment:
    """A segment of a general mixed path, soil convention (compression positive).

    Per component (order xx, yy, zz, yz, xz, xy; tensor shear components):
    ``control[i] == "e"``: ``values[i]`` is the strain increment per step;
    ``control[i] == "s"``: ``values[i]`` is the stress reached at the end of the
    segment (approached linearly over its steps).

    Attributes:
        control: Six characters ``"e"`` / ``"s"`` (a string such as ``"esseee"``).
        values: Six numbers.
        n_steps: Number of steps of the segment.
    """

    control: str
    values: Sequence[float]
    n_steps: int = 1

    def __post_init__(self):
        if len(self.control) != 6 or any(c not in "es" for c in self.control):
            raise DriverError(
                f"control = {self.control!r} is not allowed: six characters 'e' (strain "
                f"increment) or 's' (stress target), in the order {', '.join(COMPONENTS)}")
        if len(self.values) != 6 or not all(math.isfinite(float(v)) for v in self.values):
            raise DriverError(f"values = {list(self.values)!r}: need six finite numbers")
        _check_count("n_steps", self.n_steps)


def mixed_path(material: Material, state, segments: Sequence[PathSegment], axis: str = "x1",
               options: DriverOptions | None = None, strain=None) -> PointResults:
    """A general mixed stress/strain path, one :class:`PathSegment` after another.

    Args:
        material: Any :class:`Material`.
        state: Committed starting state (None: the unloaded state).
        segments: The path.
        axis: Axis used for eps_a / q in the record.
        options: :class:`DriverOptions` (``shear`` is ignored: the segment says).
        strain: Total strain of ``state`` (material convention).
    """
    _check_axis(axis)
    if not segments:
        raise DriverError("segments is empty: give at least one PathSegment")
    opt = options or DriverOptions()
    drv = PointDriver(material, state, opt, strain)
    rec = _Recorder(drv, "mixed", axis, {"segments": [(s.control, list(s.values), s.n_steps)
                                                      for s in segments],
                                         **material.describe()})
    soil_to_mandel = 1.0 / _TO_SOIL
    for k, seg in enumerate(segments):
        vals = np.array([float(v) for v in seg.values]) * soil_to_mandel
        start = drv.stress.copy()
        inc = [vals[c] if seg.control[c] == "e" else None for c in range(6)]
        ctrls = (component_control(inc, start + (i / seg.n_steps) * (vals - start),
                                   key=f"mixed{k}") for i in range(1, seg.n_steps + 1))
        _run_steps(drv, rec, ctrls)
        if "failed" in rec.meta:
            break
    return rec.results()


def isotropic_then_drained(material: Material, p0: float, eps_a_max: float, d_eps: float,
                           axis: str = "x1", n_iso: int = 20,
                           options: DriverOptions | None = None) -> PointResults:
    """Isotropic compression to ``p0``, then drained triaxial to ``eps_a_max``.

    The function the FE comparison calls: same increments ``d_eps`` (strain =
    sum of increments), same event loop, record entry ``i`` = the committed
    state after axial increment ``i`` (entry 0 = end of the isotropic stage).

    Args:
        material: Any :class:`Material` (3D-H in event mode for the event loop).
        p0: Confining pressure (Pa), > 0.
        eps_a_max: Final axial strain, > 0.
        d_eps: Axial strain increment, > 0.
        axis: Loading axis.
        n_iso: Stress increments of the isotropic stage.
        options: :class:`DriverOptions`.

    Returns:
        The drained :class:`PointResults`; ``.preload`` holds the isotropic stage
        and ``.initial_state`` the state at p0.
    """
    _check_axis(axis)
    p0 = _check_positive("p0", p0, " Pa")
    _check_positive("eps_a_max", eps_a_max)
    _check_positive("d_eps", d_eps)
    iso = isotropic_compression(material, p0, n_iso, options=options, axis=axis)
    if "failed" in iso.meta:
        raise DriverError(f"isotropic compression to p0 = {p0!r} Pa failed: {iso.meta['failed']}")
    res = drained_triaxial(material, iso.state, eps_a_max, d_eps, axis, confining=p0,
                           options=options, strain=iso.end_strain)
    res.preload = iso
    res.meta["p0"] = p0
    res.meta["n_iso"] = n_iso
    return res
