"""The step controls of the triaxial tests (material convention: tension positive, Mandel).

Each function gives the :class:`~h3d_fenicsx.point.driver.StepControl` of one step of a
triaxial test along the axis ``a`` (index 0, 1 or 2 of the axial normal component):
drained (lateral stresses held), undrained (constant volume, equal lateral stresses),
a step that lands on a deviator exactly, and the oedometric step that lands on a
vertical stress (lateral strains zero, :mod:`h3d_fenicsx.point.oedometer`). Shared by
the laboratory tests (:mod:`h3d_fenicsx.point.laboratory`) and the staged programmes
(:mod:`h3d_fenicsx.point.paths`).
"""

from __future__ import annotations

import numpy as np

from h3d_fenicsx.point.driver import DriverOptions, StepControl

__all__ = ["deviator_control", "drained_control", "oedometric_control", "undrained_control"]


def _lateral(a: int) -> tuple[int, int]:
    """The two lateral axes of the axis ``a``."""
    r = [i for i in range(3) if i != a]
    return r[0], r[1]


def _shear_control(opt: DriverOptions):
    """Unknown columns / rows for the shear components (zero stress), or none."""
    if opt.shear == "strain" or opt.axisymmetric:
        return [], []
    return [3, 4, 5], [3, 4, 5]


def drained_control(a: int, d_eps: float, confining: float, opt: DriverOptions,
                    key: str = "drained") -> StepControl:
    """A drained triaxial step: axial compression ``d_eps`` (< 0: extension) along axis
    ``a``, the lateral stresses held at ``confining`` (Pa, compression positive), the
    shear stresses at zero (unless ``opt.shear == "strain"``)."""
    r1, r2 = _lateral(a)
    cols, rows = _shear_control(opt)
    eye = np.eye(6)
    fixed = np.zeros(6)
    fixed[a] = -d_eps
    if opt.axisymmetric:  # one lateral unknown, the mean lateral stress controlled
        return StepControl(fixed, (eye[r1] + eye[r2]).reshape(6, 1),
                           0.5 * (eye[r1] + eye[r2]).reshape(1, 6), [-confining], key=key)
    target = np.array([-confining, -confining] + [0.0] * len(cols))
    return StepControl(fixed, eye[:, [r1, r2] + cols], eye[[r1, r2] + rows, :], target, key=key)


def undrained_control(a: int, d_eps: float, opt: DriverOptions,
                      key: str = "undrained") -> StepControl:
    """An undrained (constant volume) triaxial step: axial compression ``d_eps`` (< 0:
    extension), the lateral increments summing to ``d_eps`` with equal lateral stresses."""
    r1, r2 = _lateral(a)
    fixed = np.zeros(6)
    fixed[a] = -d_eps
    fixed[r1] = fixed[r2] = 0.5 * d_eps
    diff = np.zeros(6)
    diff[r1], diff[r2] = 1.0, -1.0
    cols, rows = _shear_control(opt)
    eye = np.eye(6)
    lead = [] if opt.axisymmetric else [diff]  # axisymmetric: lateral increments equal
    free = np.column_stack(lead + [eye[:, c] for c in cols]) if lead or cols else np.zeros((6, 0))
    rws = np.vstack(lead + [eye[c] for c in rows]) if lead or rows else np.zeros((0, 6))
    return StepControl(fixed, free, rws, np.zeros(len(lead) + len(cols)), key=key)


def deviator_control(a: int, q: float, opt: DriverOptions, confining: float | None = None,
                     key: str = "deviator") -> StepControl:
    """A step that reaches the deviator ``q = sigma_a - sigma_r`` (Pa) exactly.

    Drained (``confining`` given): every stress controlled, the lateral ones at
    ``confining``. Undrained (``confining`` None): at constant volume, the axial strain
    increment (lateral ones -1/2 of it) is the unknown that makes q the target.
    """
    r1, r2 = _lateral(a)
    eye = np.eye(6)
    q_row = -(eye[a] - 0.5 * (eye[r1] + eye[r2]))  # soil q of a Mandel stress
    cols, rows = _shear_control(opt)
    if confining is not None:
        if opt.axisymmetric:
            free = np.column_stack([eye[a], eye[r1] + eye[r2]])
            rws = np.vstack([q_row, 0.5 * (eye[r1] + eye[r2])])
            return StepControl(np.zeros(6), free, rws, [q, -confining], key=key)
        free = eye[:, [a, r1, r2] + cols]
        rws = np.vstack([q_row, eye[r1], eye[r2]] + [eye[c] for c in rows])
        return StepControl(np.zeros(6), free, rws, [q, -confining, -confining] + [0.0] * len(cols),
                           key=key)
    along = -eye[a] + 0.5 * (eye[r1] + eye[r2])  # axial compression at constant volume
    diff = eye[r1] - eye[r2]
    lead = [along] if opt.axisymmetric else [along, diff]
    free = np.column_stack(lead + [eye[:, c] for c in cols])
    rws = np.vstack([q_row] + ([] if opt.axisymmetric else [diff]) + [eye[c] for c in rows])
    return StepControl(np.zeros(6), free, rws, [q] + [0.0] * (len(lead) - 1 + len(cols)), key=key)



def oedometric_control(a: int, sigma_v: float, opt: DriverOptions,
                       key: str = "oedometric") -> StepControl:
    """An oedometric step that reaches the vertical stress ``sigma_v`` (Pa, compression
    positive) along axis ``a`` exactly: the lateral strains held at zero (a rigid ring),
    the axial strain increment the unknown (and the shear strains, their stresses zero,
    unless ``opt.shear == "strain"`` or the path is axisymmetric)."""
    cols, rows = _shear_control(opt)
    eye = np.eye(6)
    free = eye[:, [a] + cols]
    rws = eye[[a] + rows, :]
    return StepControl(np.zeros(6), free, rws, [-sigma_v] + [0.0] * len(cols), key=key)
