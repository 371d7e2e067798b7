"""Material-point work on batches of points: the isotropic preload of a void-ratio field.

A boundary value problem whose initial void ratio varies from point to point
starts every point from its own stress-free state (alpha0 of its e0, eq. 20)
and compresses it isotropically to the confining pressure, as the homogeneous specimen
does at one point (:func:`h3d_fenicsx.point.laboratory.isotropic_compression`, paper
section 4.2). Each distinct e0 is computed once. A few distinct values (material zones)
go through that driver itself, so a zone of the field equals the homogeneous specimen
bit for bit; many (a random field) through one batched Newton per load step, all points
in one kernel call (threads if the material has them), with the same stress path and
event rule (flagged buckling committed after the step, then the point re-equilibrated
at the same stress until no event is pending).
"""

from __future__ import annotations

import numpy as np

from h3d_fenicsx.law.material import Material
from h3d_fenicsx.point.driver import DriverError
from h3d_fenicsx.point.laboratory import isotropic_compression

#: Up to this many distinct void ratios, each goes through the single-point driver.
DRIVER_LIMIT = 16


def isotropic_states(material: Material, e0: np.ndarray, p0: float, n_steps: int = 20,
                     axis: str = "x1", tol: float = 1e-10, max_iter: int = 25,
                     max_event_rounds: int = 200) -> np.ndarray:
    """One state per point at the isotropic pressure ``p0``, each from its own ``e0``.

    Args:
        material: A law whose ``initial_state(n, e0=...)`` takes one e0 per point
            (:class:`~h3d_fenicsx.law.h3d.H3DMaterial`).
        e0: ``[n]`` initial void ratios (checked by the law: a value outside its domain
            is an error naming the point).
        p0: Confining pressure (Pa, compression positive), > 0.
        n_steps: Equal stress increments from zero to ``p0``.
        axis: Axis recorded by the single-point driver (no effect on the state).
        tol: Batched path: Newton stops when every stress component is within
            ``tol * p0`` of its target (the driver's own tolerance is 1e-8).
        max_iter, max_event_rounds: Batched path: Newton iterations per solve, and
            commit/re-equilibrate rounds per step, before :class:`DriverError`.

    Returns:
        ``[n, state_size]`` states (C-contiguous), equal for equal e0.

    Raises:
        ValueError: an e0 outside the law's domain.
        DriverError: a point that does not converge (naming it and its e0).
    """
    e0 = np.asarray(e0, dtype=np.float64).ravel()
    if not (np.isfinite(p0) and p0 > 0):
        raise ValueError(f"p0 = {p0!r} Pa is not allowed: it must be finite and > 0")
    material.initial_state(len(e0), e0=e0)  # the domain check, naming the point
    values, index = np.unique(e0, return_inverse=True)
    if len(values) <= DRIVER_LIMIT:
        states = np.vstack([
            isotropic_compression(material, p0, n_steps, axis=axis,
                                  state=material.initial_state(1, e0=[v])).state
            for v in values])
    else:
        states = _batched(material, values, p0, n_steps, tol, max_iter, max_event_rounds)
    return np.ascontiguousarray(states[index])


def _batched(material, values, p0, n_steps, tol, max_iter, max_rounds) -> np.ndarray:
    n = len(values)
    s0 = material.initial_state(n, e0=values)
    s1 = np.empty_like(s0)
    stress, tangent = np.zeros((n, 6)), np.zeros((n, 6, 6))
    iso = np.array([1.0, 1.0, 1.0, 0.0, 0.0, 0.0])
    deps_prev = np.zeros((n, 6))

    def solve(target, deps):
        """Newton on the six strain components of every point (stress controlled)."""
        for _ in range(max_iter):
            material.update(np.ascontiguousarray(deps), s0, stress, tangent, s1)
            r = stress - target  # tension positive on both sides
            bad = np.abs(r).max(axis=1) > tol * p0
            if not bad.any():
                return deps
            deps = deps - np.linalg.solve(tangent, r[:, :, None])[:, :, 0]
        i = int(np.flatnonzero(bad)[0])
        raise DriverError(f"isotropic preload: the point with e0 = {float(values[i])!r} did not "
                          f"converge in {max_iter} iterations (residual "
                          f"{np.abs(r[i]).max():.3g} Pa at p = {-target[0, 0]:.6g} Pa)")

    for i in range(1, n_steps + 1):
        target = np.broadcast_to(-(i / n_steps) * p0 * iso, (n, 6))
        deps = solve(target, deps_prev.copy())  # predictor: the last step's increment
        deps_prev = deps
        for _ in range(max_rounds):
            if not material.pending_events(s1).any():
                break
            material.commit_events(s1)
            s0[:] = s1
            solve(target, np.zeros((n, 6)))
        else:
            raise DriverError(f"isotropic preload: buckling events did not settle in "
                              f"{max_rounds} rounds at p = {-target[0, 0]:.6g} Pa")
        s0, s1 = s1, s0
    return s0
