"""Local second-gradient regularisation: the mixed (u, v, λ) formulation.

The local second-gradient model of Chambon, Caillerie & Matsushima (2001) adds to
the classical medium a microkinematic gradient ``v`` (a full second-order tensor,
not symmetric), equal to the displacement gradient in the continuum, whose gradient
``∇v`` works against a double stress ``Σ`` (a third-order tensor). Written as a
mixed problem with a Lagrange multiplier ``λ`` (a full tensor) that imposes
``v = ∇u`` weakly (Matsushima, Chambon & Caillerie 2002, eqs. 17-19; code_aster
R5.04.03, §2), the internal virtual work of a virtual field ``(u*, v*, λ*)`` is

    W_int = ∫ σ : ε(u*) + ∫ Σ ⋮ ∇v* + ∫ λ : (∇u* - v*) + ∫ λ* : (∇u - v)
            + r ∫ (∇u - v) : (∇u* - v*),

with the 3D-H law for ``σ`` (through :class:`~h3d_fenicsx.fem.operator.MaterialOperator`,
whose operand is the Mandel strain increment of the *displacement part only*), the
simplest isotropic elastic second-gradient law ``Σ_ijk = D ∂v_ij/∂x_k`` (one modulus
``D``; Matsushima et al. 2002 eq. 25 with only its first parameter kept; ``D`` is in N,
i.e. a stress times a length squared) and an optional penalty ``r`` (Pa) that
augments the Lagrangian (code_aster's ``PENA_LAGR``); at the discrete solution of a
homogeneous problem both extra terms vanish.

Elements (code_aster R5.04.03 §3, Matsushima et al. 2002 §4): on triangles ``u`` P2,
``v`` P1 and ``λ`` DG0 (both full ``d x d`` tensors); on quadrilaterals and
hexahedra Q2 / Q1 / DG0. On tetrahedra the P2 / P1 / DG0 choice has more multiplier
unknowns than ``u`` and ``v`` together (cylinder_n3: 3564 against 3216): the saddle
point is singular and :func:`mixed_space` refuses it.

Boundary conditions:

* ``u``: the classical ones (displacements prescribed, or tractions in the external
  work);
* ``v``: none prescribed -- the natural condition, zero double forces
  ``Σ_ijk n_k = 0`` on the whole boundary (Chambon et al. 2001, eq. 36): no term of
  the external work acts on ``v``;
* ``λ``: none; it is a cell field (DG0) with no boundary unknowns, and is a reaction
  of the constraint (at a homogeneous solution it is zero).

Homogeneous states are exact discrete solutions: if ``u`` is affine, ``v = ∇u`` is
constant, so ``∇v = 0`` (no double stress), ``∇u - v = 0`` and ``λ = 0``, and what
is left is the classical problem with a uniform stress. The tests use that.

The increments: the Newton unknown is the step increment ``dw = (du, dv, dλ)``;
the totals are ``w0 + dw`` with ``w0`` the committed state (the linear blocks act on
the totals, the 3D-H operator on the strain increment of ``du``).
"""

from __future__ import annotations

import dataclasses
import math

import basix.ufl
import numpy as np
import ufl
from dolfinx import fem

from h3d_fenicsx.fem.operator import mandel_strain

#: Names of the three fields of the mixed space, in order.
FIELDS = ("u", "v", "lambda")


def mixed_space(mesh, degree: int = 2) -> fem.FunctionSpace:
    """The mixed space (u, v, λ): P2/P1/DG0 on triangles, Q2/Q1/DG0 on quads and hexes.

    Args:
        mesh: A 2D (triangles, quadrilaterals) or 3D (hexahedra) mesh.
        degree: Degree of ``u`` (``v`` has ``degree - 1``), at least 2.

    Raises:
        ValueError: Tetrahedra (the saddle point is singular with DG0 multipliers), or
            a degree below 2.
    """
    cell = mesh.topology.cell_name()
    if cell == "tetrahedron":
        raise ValueError(
            "second gradient on tetrahedra: P2/P1/DG0 has more multiplier unknowns than "
            "u and v together (singular saddle point); use a hexahedral mesh")
    if cell not in ("triangle", "quadrilateral", "hexahedron"):
        raise ValueError(f"second gradient: cell type {cell!r} is not supported")
    if degree < 2:
        raise ValueError(f"second gradient: displacement degree = {degree} must be >= 2")
    d = mesh.geometry.dim
    u_el = basix.ufl.element("Lagrange", cell, degree, shape=(d,))
    v_el = basix.ufl.element("Lagrange", cell, degree - 1, shape=(d, d))
    l_el = basix.ufl.element("DG", cell, 0, shape=(d, d))
    return fem.functionspace(mesh, basix.ufl.mixed_element([u_el, v_el, l_el]))


def unknown_counts(W: fem.FunctionSpace) -> dict[str, int]:
    """Global number of unknowns per field of a :func:`mixed_space` (and ``"total"``)."""
    counts = {}
    for i, name in enumerate(FIELDS):
        sub, _ = W.sub(i).collapse()
        counts[name] = sub.dofmap.index_map.size_global * sub.dofmap.index_map_bs
    counts["total"] = W.dofmap.index_map.size_global * W.dofmap.index_map_bs
    return counts


@dataclasses.dataclass(frozen=True)
class SecondGradientLaw:
    """The elastic second-gradient law and the penalty of the constraint.

    Attributes:
        D: Second-gradient modulus (N), ``Σ = D ∇v``; > 0 for a regularisation
            (``D = 0`` keeps the mixed form, which still ties ``∇u`` to a continuous
            ``v``, and then needs ``r > 0``).
        r: Penalty on ``∇u - v`` (Pa), >= 0.
    """

    D: float
    r: float = 0.0

    def __post_init__(self):
        if not (math.isfinite(self.D) and self.D >= 0.0):
            raise ValueError(f"second-gradient modulus D = {self.D!r} N must be >= 0 and finite")
        if not (math.isfinite(self.r) and self.r >= 0.0):
            raise ValueError(f"penalty r = {self.r!r} Pa must be >= 0 and finite")
        if self.D == 0.0 and self.r == 0.0:
            # Without energy on v the saddle point is singular: measured on the elastic
            # Jacobian (equilibrated SVD), 8 null vectors on a 2 x 4 rectangle, 15 on a
            # 4 x 8 crossed one; none with D > 0 or r > 0.
            raise ValueError("second gradient with D = 0 needs a penalty r > 0 (else v is "
                             "undetermined); D = 0 without it is the plain displacement "
                             "formulation")

    def work(self, sigma, dx_sigma, fields, tests, dx):
        """The internal virtual work for the totals ``fields = (u, v, λ)`` (UFL).

        Args:
            sigma: The Cauchy stress as a Mandel vector (the external operator, or the
                committed stress coefficient).
            dx_sigma: The quadrature measure of ``sigma``.
            fields: Total ``(u, v, λ)`` (UFL expressions).
            tests: Virtual ``(u*, v*, λ*)``.
            dx: Measure of the linear blocks.
        """
        u, v, lam = fields
        ut, vt, lt = tests
        form = ufl.inner(sigma, mandel_strain(ut)) * dx_sigma
        form += ufl.inner(lam, ufl.grad(ut) - vt) * dx
        form += ufl.inner(lt, ufl.grad(u) - v) * dx
        if self.D > 0.0:
            form += self.D * ufl.inner(ufl.grad(v), ufl.grad(vt)) * dx
        if self.r > 0.0:
            form += self.r * ufl.inner(ufl.grad(u) - v, ufl.grad(ut) - vt) * dx
        return form


#: PETSc options of the saddle point: MUMPS pivots off the diagonal (the λ block is
#: zero), which delays pivots beyond its default workspace estimate (the factorisation
#: then fails, KSP DIVERGED_PCSETUP_FAILED, seen with D = 20 N on a 4 x 8 crossed mesh).
SOLVER_OPTIONS = {"mat_mumps_icntl_14": 200}


def internal_work(law: SecondGradientLaw, operator, w0: fem.Function, dw: fem.Function):
    """``internal(test)``: the internal virtual work of a step, for
    :class:`~h3d_fenicsx.fem.solver.StepSolver`.

    Args:
        law: The second-gradient law.
        operator: The material operator whose operand is ``mandel_strain(split(dw)[0])``.
        w0: Committed totals.
        dw: The Newton increment.
    """
    dx = ufl.dx(domain=operator.mesh)

    def internal(test):
        return law.work(operator.sigma, operator.dx, totals(w0, dw), ufl.split(test), dx)

    return internal


def totals(w0: fem.Function, dw) -> tuple:
    """``split(w0) + split(dw)``: the total (u, v, λ) of a step."""
    return tuple(a + b for a, b in zip(ufl.split(w0), ufl.split(dw), strict=True))


class Parts:
    """The fields of a mixed function as functions of their own (collapsed) spaces.

    adios4dolfinx writes and reads functions of one (blocked) element; a checkpoint of
    a mixed ``w`` holds its parts ``u``, ``v`` and ``λ`` one by one. The copies are
    exact (a permutation of the owned and ghost values).

    Args:
        W: A :func:`mixed_space` (or any space with sub-spaces).
        prefix: Prepended to the names of the parts (e.g. ``"predictor_"``).
    """

    def __init__(self, W: fem.FunctionSpace, prefix: str = ""):
        self.functions, self._dofs = {}, []
        for i, name in enumerate(FIELDS[: W.num_sub_spaces]):
            space, dofs = W.sub(i).collapse()
            self.functions[prefix + name] = fem.Function(space, name=prefix + name)
            self._dofs.append(np.asarray(dofs).ravel())

    def renamed(self, prefix: str) -> Parts:
        """Parts of the same spaces (and dof maps, not collapsed again) under other names."""
        other = Parts.__new__(Parts)
        other._dofs = self._dofs
        other.functions = {prefix + name: fem.Function(f.function_space, name=prefix + name)
                           for name, f in self.functions.items()}
        return other

    def take(self, values) -> dict[str, fem.Function]:
        """Copy the array ``values`` of a mixed function into the parts; return them."""
        for f, dofs in zip(self.functions.values(), self._dofs, strict=True):
            f.x.array[:] = values[dofs]
        return self.functions

    def put(self, values) -> None:
        """Copy the parts back into the array ``values`` of a mixed function."""
        for f, dofs in zip(self.functions.values(), self._dofs, strict=True):
            values[dofs] = f.x.array
