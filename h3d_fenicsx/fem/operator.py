"""A batched material as a quadrature-space external operator of DOLFINx.

:class:`MaterialOperator` wraps any :class:`h3d_fenicsx.law.material.Material`
into a :class:`dolfinx_external_operator.FEMExternalOperator` ``sigma(deps)``
whose operand is the Mandel strain increment of the step, ``deps =
eps(Du)``, and whose derivative is the consistent tangent. Both come from one
call of ``material.update`` per Newton iterate.

The material state lives in two arrays over all local quadrature points
(owned and ghost cells, in the layout of the quadrature space):
``state0`` is the committed state at the start of the step, ``state1`` the
trial state of the last evaluation. :meth:`advance` commits the trial state
after a converged step (by swapping the two arrays: the state of a 3D-H point is
large, 96k doubles with the default set), :meth:`revert` discards it after a
failed one; both also reset the stress coefficient, so the residual never sees a
stress that belongs to another state. After :meth:`advance` and
:meth:`commit_events` ``state1`` is scratch until the next evaluation, which
writes all of it.

An atomic load step (increment, event commits, re-equilibrations) must be able to go
back to the state it started from. Copying that state at every step would move the
whole material state through memory once per step; instead :meth:`protect_committed`
marks the committed buffer as the step's snapshot and nothing writes into it until
:meth:`release_committed` (the step is done) or :meth:`restore_committed` (it
failed). The kernel never writes ``state0``, so the only writes that could reach
the protected buffer are an evaluation into ``state1`` after :meth:`advance` has
swapped it there, which is redirected to a third buffer (allocated once, at the
first step with a re-equilibration, and kept), and an event commit into a
``state0`` that is still the protected buffer, which copies it first. A step
without events moves no state; a failed step restores by swapping back.
"""

from __future__ import annotations

import math

import basix.ufl
import numpy as np
import ufl
from dolfinx import fem
from dolfinx_external_operator import (
    FEMExternalOperator,
    evaluate_external_operators,
    evaluate_operands,
    replace_external_operators,
)
from mpi4py import MPI

from h3d_fenicsx.law.material import Material
from h3d_fenicsx.stepping import Counters

_SQRT2 = math.sqrt(2.0)


def mandel_strain(u) -> ufl.core.expr.Expr:
    """Small strain of ``u`` as a UFL Mandel vector (xx, yy, zz, √2yz, √2xz, √2xy).

    ``u`` is a displacement (a function or any UFL vector expression, such as a
    component of ``ufl.split`` of a mixed function). In 2D (plane strain) the
    strain is embedded in 3D as ``(exx, eyy, 0, 0, 0, √2 exy)``: ``ezz = eyz = exz
    = 0``, so the 3D law sees the plane-strain kinematics and its ``szz``, ``syz``,
    ``sxz`` simply do no work in the 2D equilibrium.
    """
    e = ufl.sym(ufl.grad(u))
    if e.ufl_shape == (2, 2):
        return ufl.as_vector([e[0, 0], e[1, 1], 0.0, 0.0, 0.0, _SQRT2 * e[0, 1]])
    return ufl.as_vector(
        [e[0, 0], e[1, 1], e[2, 2], _SQRT2 * e[1, 2], _SQRT2 * e[0, 2], _SQRT2 * e[0, 1]]
    )


class MaterialOperator:
    """The stress of a batched material at the quadrature points of a mesh.

    Args:
        mesh: The mesh (3D, or 2D for plane strain: see :func:`mandel_strain`).
        material: The constitutive law.
        du: The displacement increment of the step (the Newton unknown), or the
            displacement part of a mixed unknown (``ufl.split(dw)[0]``): only its
            symmetric gradient is used, as the operand.
        quadrature_degree: Degree of the quadrature rule of the stress.
        counters: Where the work is counted (constitutive updates, points updated, state
            bytes copied); default a new :class:`~h3d_fenicsx.stepping.Counters`.

    Attributes:
        sigma: The external operator ``sigma(deps)`` to put into forms.
        dx: The matching integration measure.
        state0: Committed state ``[n_points, m]`` (owned and ghost points).
        state1: Trial state of the last evaluation (scratch after :meth:`advance`).
        n_owned_points: Points in owned cells (the first ones of the arrays).
    """

    def __init__(self, mesh, material: Material, du: fem.Function, quadrature_degree: int = 2,
                 counters: Counters | None = None):
        self.mesh = mesh
        self.material = material
        self.counters = counters if counters is not None else Counters()
        cell = mesh.topology.cell_name()
        self.stress_space = fem.functionspace(
            mesh, basix.ufl.quadrature_element(cell, degree=quadrature_degree, value_shape=(6,))
        )
        self.scalar_space = fem.functionspace(
            mesh, basix.ufl.quadrature_element(cell, degree=quadrature_degree)
        )
        self.dx = ufl.Measure(
            "dx",
            domain=mesh,
            metadata={"quadrature_degree": quadrature_degree, "quadrature_scheme": "default"},
        )
        self.sigma = FEMExternalOperator(
            mandel_strain(du),
            function_space=self.stress_space,
            external_function=self._external_function,
            name="stress",
        )
        cmap = mesh.topology.index_map(mesh.topology.dim)
        n_cells = cmap.size_local + cmap.num_ghosts
        n_qp = self.stress_space.element.interpolation_points.shape[0]
        self.points_per_cell = n_qp
        self.n_points = n_cells * n_qp
        self.n_owned_points = cmap.size_local * n_qp
        self.state0 = np.ascontiguousarray(material.initial_state(self.n_points))
        self.state1 = self.state0.copy()
        #: The committed state of the current step, never written (or None).
        self._protected: np.ndarray | None = None
        #: A third state buffer, free for the trial state (or None until needed).
        self._spare: np.ndarray | None = None
        self.stress = np.zeros((self.n_points, 6))
        self.tangent = np.zeros((self.n_points, 6, 6))
        self._stress_coefficients: list[fem.Function] = []
        #: True while ``stress`` is that of ``state1`` (set by every evaluation).
        self._stress_is_trial = False

    # -- forms -----------------------------------------------------------------
    def replace_in(self, residual, jacobian):
        """Replace the operator in a residual and its Jacobian (UFL forms).

        Returns:
            ``(residual, jacobian, operators)``: the two forms to compile and
            the handle to pass to :meth:`evaluate` for them.
        """
        f_replaced, f_operators = replace_external_operators(residual)
        j_replaced, j_operators = replace_external_operators(jacobian)
        for op in f_operators:
            if all(op.ref_coefficient is not c for c in self._stress_coefficients):
                self._stress_coefficients.append(op.ref_coefficient)
        return f_replaced, j_replaced, (f_operators, j_operators)

    @property
    def stress_function(self) -> fem.Function:
        """The quadrature-space stress coefficient (Mandel) used in the forms."""
        return self.sigma.ref_coefficient

    def _external_function(self, derivatives):
        if derivatives == (0,):
            return self._stress_impl
        if derivatives == (1,):
            return self._tangent_impl
        raise NotImplementedError(f"no external function for derivatives {derivatives}")

    def _run_update(self, deps_eval: np.ndarray, with_tangent: bool) -> None:
        deps = np.ascontiguousarray(deps_eval.reshape(self.n_points, 6))
        if self.state1 is self._protected:
            self.state1 = self._take_spare()
        self.material.update(
            deps, self.state0, self.stress, self.tangent if with_tangent else None, self.state1
        )
        self._stress_is_trial = True
        self.counters.add("constitutive updates")
        self.counters.add("points updated", self.n_points)
        if not with_tangent:
            self.counters.add("stress-only updates")

    def _stress_impl(self, deps_eval):
        self._run_update(deps_eval, with_tangent=False)
        return self.stress.reshape(-1)

    def _tangent_impl(self, deps_eval):
        self._run_update(deps_eval, with_tangent=True)
        return self.tangent.reshape(-1)

    # -- evaluation and state ----------------------------------------------------
    def evaluate(self, operators, with_tangent: bool = True) -> None:
        """Update stress and tangent at the current ``du`` (the SNES callback).

        One material update gives both: the tangent operators of the Jacobian
        are evaluated through the external-operator machinery, the stress
        coefficient is set from the same update.

        Args:
            operators: The handle returned by :meth:`replace_in`.
            with_tangent: False: the stress only (the tangent coefficient keeps the
                values of an earlier evaluation), for an iterate expected to be the
                last one of a Newton solve.
        """
        f_operators, j_operators = operators
        operands = evaluate_operands(f_operators)
        if j_operators and with_tangent:
            evaluate_external_operators(j_operators, operands)
            self._publish_stress()
        else:
            evaluate_external_operators(f_operators, operands)

    def _publish_stress(self) -> None:
        for coefficient in self._stress_coefficients:
            coefficient.x.array[:] = self.stress.reshape(-1)
            coefficient.x.scatter_forward()

    def _set_stress_from(self, state: np.ndarray) -> None:
        self.stress[:] = self.material.stress_of(state)
        self._stress_is_trial = False
        self._publish_stress()

    def advance(self) -> None:
        """Commit the trial state of the last evaluation (after a converged step)."""
        self.state0, self.state1 = self.state1, self.state0  # no copy of the big arrays
        if self._stress_is_trial:  # the last evaluation's stress is that of the new state0
            self._stress_is_trial = False
            self._publish_stress()
        else:
            self._set_stress_from(self.state0)

    def revert(self) -> None:
        """Discard the trial state (after a failed step)."""
        self.state1[:] = self.state0
        self.counters.add("state bytes copied", self.state0.nbytes)
        self._set_stress_from(self.state0)

    def discard_trial(self) -> None:
        """Publish the committed stress again after a failed solve (no state is copied).

        ``state1`` stays scratch; the stress coefficient is that of ``state0``, as a
        residual assembled from the coefficient (:meth:`StepSolver.committed_residual
        <h3d_fenicsx.fem.solver.StepSolver.committed_residual>`) needs.
        """
        if self._stress_is_trial:
            self._set_stress_from(self.state0)

    def set_state(self, state: np.ndarray) -> None:
        """Replace the committed state, e.g. by a preloaded or saved one.

        Args:
            state: ``[n_points, m]``, or ``[1, m]`` to copy one state to every point.
        """
        self._protected = None
        self.state0[:] = state
        self.state1[:] = self.state0
        self.counters.add("state bytes copied", 2 * self.state0.nbytes)
        self._set_stress_from(self.state0)

    # -- the committed state of a step ---------------------------------------------
    def protect_committed(self) -> None:
        """Keep the committed state unwritten until the step is released or restored."""
        self._protected = self.state0

    def release_committed(self) -> None:
        """The step is committed: its starting state becomes a free buffer."""
        old, self._protected = self._protected, None
        if old is not None and old is not self.state0 and old is not self.state1:
            self._spare = old if self._spare is None else self._spare

    def restore_committed(self) -> None:
        """Go back to the state protected at the start of the step (after a failure).

        The protected buffer becomes ``state0`` again (a swap of references); ``state1``
        is set equal to it, as after :meth:`revert`, which copies only on this (rare)
        path.
        """
        old, self._protected = self._protected, None
        if old is None:
            raise RuntimeError("restore_committed without protect_committed")
        buffers = [b for b in (self.state0, self.state1, self._spare) if b is not None]
        free = [b for b in buffers if b is not old]
        self.state0, self.state1 = old, free[0]
        self._spare = free[1] if len(free) > 1 else None
        self.revert()

    def _take_spare(self) -> np.ndarray:
        """A buffer for the trial state that is neither ``state0`` nor protected."""
        if self._spare is None:
            self._spare = np.empty_like(self.state0)
            self.counters.add("state buffers allocated")
        spare, self._spare = self._spare, None
        return spare

    # -- events ----------------------------------------------------------------
    def pending_events(self) -> int:
        """Flagged events in the committed state, summed over owned points of all ranks."""
        local = int(self.material.pending_events(self.state0)[: self.n_owned_points].sum())
        return self.mesh.comm.allreduce(local, op=MPI.SUM)

    def commit_events(self) -> int:
        """Commit flagged events on every local point; return the global count (owned)."""
        return self._commit_in_place(self.material.commit_events)

    def _commit_in_place(self, commit) -> int:
        """``commit(states)`` on the committed state of the owned points (counted) and of
        the ghosts; then the stress follows; return the global count."""
        if self.state0 is self._protected:
            # Copy on first write: a commit into the step's starting state (the
            # controller commits only after a converged solve, so this is rare).
            target = self.state1  # scratch, and never the protected buffer here
            target[:] = self.state0
            self.counters.add("state bytes copied", self.state0.nbytes)
            self.state0, self.state1 = target, self._take_spare()
        n = self.n_owned_points  # owned points first: count them, commit the ghosts too
        owned = commit(self.state0[:n])
        commit(self.state0[n:])
        self._set_stress_from(self.state0)
        return self.mesh.comm.allreduce(int(owned), op=MPI.SUM)

    def commit_renewal(self) -> int:
        """The law's renewal on every local point (once per step, after the events);
        return the global count of owned points renewed (0 without renewal)."""
        if not self.material.renews:
            return 0  # the published law: no copy, no stress update
        return self._commit_in_place(self.material.commit_renewal)

    # -- output ----------------------------------------------------------------
    def quantities(self) -> dict[str, np.ndarray]:
        """Per-point quantities of the committed state, ``name -> [n_points]``."""
        return self.material.quantities(self.state0)

    def point_coordinates(self) -> np.ndarray:
        """Physical coordinates ``[n_points, 3]`` of the local points (owned, then ghost),
        in the order of the state arrays (cell by cell); z = 0 on 2D meshes."""
        msh = self.mesh
        cmap = msh.topology.index_map(msh.topology.dim)
        cells = np.arange(cmap.size_local + cmap.num_ghosts, dtype=np.int32)
        points = self.stress_space.element.interpolation_points
        expr = fem.Expression(ufl.SpatialCoordinate(msh), points)
        gdim = msh.geometry.dim
        x = expr.eval(msh, cells).reshape(len(cells) * points.shape[0], gdim)
        out = np.zeros((x.shape[0], 3))
        out[:, :gdim] = x
        return out
