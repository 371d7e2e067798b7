"""The drained plane-strain biaxial test on a rectangular specimen, by finite elements.

The specimen is the rectangle ``[0, W] x [0, H]`` (x1 lateral, x2 axial, unit
thickness along x3) meshed with triangles (or quadrilaterals). The 3D law sees the plane-strain
kinematics ``eps_33 = eps_13 = eps_23 = 0`` (:func:`~h3d_fenicsx.fem.operator.mandel_strain`);
the in-plane stresses are in the equilibrium, ``sigma_33`` is reported.

Boundary conditions (smooth rigid platens, axial displacement control):

* bottom ``x2 = 0``: ``u_2 = 0``; top ``x2 = H``: ``u_2`` prescribed (the platen);
  both free to slide (no shear traction);
* sides: the confining pressure as a traction ``-p0 n`` on both (``lateral =
  "traction"``, default), or on the right side only with a roller ``u_1 = 0`` on the
  left (``lateral = "roller"``);
* with two traction sides, ``u_1 = 0`` at the corner ``(0, 0)`` removes the
  translation; the rotation is removed by ``u_2 = 0`` on the bottom. Every
  homogeneous strain with ``sigma_12 = 0`` is then admissible, including the in-plane
  shear strain that an orientation set with no symmetry aligned with the axes
  produces under axial load: the specimen stays homogeneous, and equals the material
  point under the same control (:mod:`h3d_fenicsx.point.plane_strain`). A roller
  forbids ``u_1`` to vary along the left side, i.e. it imposes ``eps_12 = 0`` there.

Formulations (:attr:`BiaxialSettings.D`): ``D = 0``: the plain displacement
formulation (P2 displacement); ``D > 0``: the local second-gradient mixed
formulation of :mod:`h3d_fenicsx.fem.second_gradient` (u P2, v P1, λ DG0; Q2 / Q1 /
DG0 on quadrilaterals).

Reported (compression positive): ``eps_a`` from the start of axial loading,
``q = sigma_a - sigma_r`` with ``sigma_a`` from the platen reaction over the width
and ``sigma_r = p0``, ``p = (sigma_a + sigma_r + sigma_33) / 3`` with ``sigma_33``
the specimen average, ``eps_v = eps_11 + eps_22`` (volume average), and the
averages of the stress and of the law's quantities.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import json
import math
import time
from pathlib import Path

import numpy as np
import ufl
from dolfinx import fem
from dolfinx import mesh as dmesh
from mpi4py import MPI

from h3d_fenicsx.fem import second_gradient as sg
from h3d_fenicsx.fem.mesh import gmsh_model
from h3d_fenicsx.fem.operator import MaterialOperator, mandel_strain
from h3d_fenicsx.fem.solver import (
    LoadStepper,
    StepFailure,
    StepSolver,
    Timers,
    load_step_checks,
)
from h3d_fenicsx.law.material import Material

#: Facet markers of the rectangle.
LEFT, RIGHT, BOTTOM, TOP = 1, 2, 3, 4


@dataclasses.dataclass
class BiaxialSettings:
    """Options of the FE plane-strain biaxial test (SI units; strains as fractions).

    Attributes:
        width, height: Specimen size (m).
        nx, ny: Cells across and along (squares of the grid).
        cell: ``"triangle"`` (each square cut into triangles) or ``"quadrilateral"``.
        diagonal: ``"right"``, ``"left"``, ``"crossed"`` (dolfinx's diagonal types; for
            triangles).
        confining_pressure: p0 (Pa), > 0.
        final_axial_strain: Axial strain at the end, in (0, 0.5].
        axial_step, min_axial_step, max_axial_step, step_growth: Load stepping (as
            :class:`~h3d_fenicsx.fem.triaxial.TriaxialSettings`).
        degree: Displacement degree (2 for the mixed formulation).
        quadrature_degree: Quadrature of the stress (on quadrilaterals at least
            ``2 * degree``: full integration).
        lateral: ``"traction"`` (both sides) or ``"roller"`` (left side ``u_1 = 0``).
        D: Second-gradient modulus (N); 0: the plain displacement formulation.
        penalty: Penalty r (Pa) on ``grad u - v`` (mixed formulation only).
        rtol, atol: Newton tolerances (``atol`` relative to p0 times the height).
    """

    width: float = 0.05
    height: float = 0.10
    nx: int = 2
    ny: int = 4
    cell: str = "triangle"
    diagonal: str = "right"
    confining_pressure: float = 200e3
    final_axial_strain: float = 0.05
    axial_step: float = 1e-3
    min_axial_step: float = 1e-6
    max_axial_step: float | None = None
    step_growth: float = 1.0
    degree: int = 2
    quadrature_degree: int = 2
    lateral: str = "traction"
    D: float = 0.0
    penalty: float = 0.0
    rtol: float = 1e-9
    atol: float = 1e-10

    def validate(self) -> None:
        """Raise ValueError naming any value out of range (before any work)."""
        def finite_positive(x):
            return isinstance(x, int | float) and math.isfinite(x) and x > 0

        checks = [
            (finite_positive(self.width) and finite_positive(self.height),
             f"specimen size {self.width!r} x {self.height!r} m must be > 0"),
            (isinstance(self.nx, int) and isinstance(self.ny, int) and self.nx >= 1
             and self.ny >= 1, f"cells nx = {self.nx!r}, ny = {self.ny!r} must be >= 1"),
            (self.cell in ("triangle", "quadrilateral"),
             f"cell = {self.cell!r} must be 'triangle' or 'quadrilateral'"),
            # Q2 under 2 x 2 Gauss points has hourglass modes, which a softening law
            # triggers (seen: Newton diverges in a homogeneous test at 1.75 %).
            (self.cell != "quadrilateral" or self.quadrature_degree >= 2 * self.degree,
             f"quadrature degree = {self.quadrature_degree} on quadrilaterals of degree "
             f"{self.degree}: use at least {2 * self.degree} (full integration)"),
            (self.diagonal in ("right", "left", "crossed"),
             f"diagonal = {self.diagonal!r} must be 'right', 'left' or 'crossed'"),
            *load_step_checks(self),
            (self.lateral in ("traction", "roller"),
             f"lateral = {self.lateral!r} must be 'traction' or 'roller'"),
            (math.isfinite(self.D) and self.D >= 0,
             f"second-gradient modulus D = {self.D!r} N must be >= 0"),
            (math.isfinite(self.penalty) and self.penalty >= 0,
             f"penalty r = {self.penalty!r} Pa must be >= 0"),
            (self.D == 0 or self.degree >= 2,
             f"degree = {self.degree}: the second-gradient formulation needs degree >= 2"),
        ]
        for ok, message in checks:
            if not ok:
                raise ValueError(message)

    @property
    def regularised(self) -> bool:
        """The mixed second-gradient formulation (``D > 0``)."""
        return self.D > 0


def rectangle(comm, settings: BiaxialSettings):
    """The mesh of the specimen and its facet tags (LEFT, RIGHT, BOTTOM, TOP)."""
    s = settings
    corners, n = [[0.0, 0.0], [s.width, s.height]], [s.nx, s.ny]
    if s.cell == "quadrilateral":
        msh = dmesh.create_rectangle(comm, corners, n, dmesh.CellType.quadrilateral)
    else:
        msh = dmesh.create_rectangle(comm, corners, n, dmesh.CellType.triangle,
                                     diagonal=getattr(dmesh.DiagonalType, s.diagonal))
    return msh, _tag_sides(msh, s.width, s.height)


def msh_dimension(path) -> int:
    """The highest dimension of the entities of a gmsh ``.msh`` file (serial, no MPI).

    Raises:
        ValueError: The file is missing, not a ``.msh`` file, or unreadable by gmsh.
    """
    with gmsh_model(path) as gmsh:
        return max((dim for dim, _ in gmsh.model.getEntities()), default=-1)


def read_rectangle(path, comm, with_cell_tags: bool = False):
    """Read a 2D gmsh mesh of a rectangle ``[0, W] x [0, H]`` (its surfaces physical
    groups); returns ``(mesh, width, height)``, and the cell tags (the physical surface
    of each cell, e.g. material zones) if ``with_cell_tags``. Check it first with
    :func:`msh_dimension`.
    """
    import gmsh
    from dolfinx.io import gmsh as gmshio

    if comm.rank == 0:
        gmsh.initialize()
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.merge(str(path))
    data = gmshio.model_to_mesh(gmsh.model, comm, 0, gdim=2)
    if comm.rank == 0:
        gmsh.finalize()
    msh = data.mesh
    x = msh.geometry.x
    lo = [comm.allreduce(float(x[:, i].min()) if len(x) else np.inf, op=MPI.MIN)
          for i in (0, 1)]
    hi = [comm.allreduce(float(x[:, i].max()) if len(x) else -np.inf, op=MPI.MAX)
          for i in (0, 1)]
    if max(abs(v) for v in lo) > 1e-9 * max(hi):
        raise ValueError(f"mesh file {str(path)!r}: the rectangle must start at (0, 0), "
                         f"its lower left corner is {tuple(lo)}")
    if with_cell_tags:
        return msh, hi[0], hi[1], data.cell_tags
    return msh, hi[0], hi[1]


def _tag_sides(msh, width, height):
    fdim = msh.topology.dim - 1
    tol = 1e-9 * max(width, height)
    sides = [(LEFT, lambda x: np.isclose(x[0], 0.0, atol=tol)),
             (RIGHT, lambda x: np.isclose(x[0], width, atol=tol)),
             (BOTTOM, lambda x: np.isclose(x[1], 0.0, atol=tol)),
             (TOP, lambda x: np.isclose(x[1], height, atol=tol))]
    facets, values = [], []
    for tag, where in sides:
        f = dmesh.locate_entities_boundary(msh, fdim, where)
        facets.append(f)
        values.append(np.full(len(f), tag, dtype=np.int32))
    facets, values = np.concatenate(facets), np.concatenate(values)
    order = np.argsort(facets, kind="stable")
    return dmesh.meshtags(msh, fdim, facets[order], values[order])


class BiaxialSpecimen:
    """The FE model of the plane-strain specimen: spaces, operator, solver, measures.

    Attributes:
        W: The function space of the unknowns (vector P2, or the mixed space).
        w, dw: Committed totals and the Newton increment (in ``W``).
        operator: The 3D-H (or any) material operator; its operand is the Mandel
            strain of the displacement part of ``dw``.
        solver: The axial-stage :class:`~h3d_fenicsx.fem.solver.StepSolver`.
        counts: Global unknowns per field (``u``; and ``v``, ``lambda`` if mixed).
    """

    def __init__(self, comm, settings: BiaxialSettings, material: Material, mesh=None):
        settings.validate()
        self.comm = comm
        self.settings = s = settings
        self.material = material
        if mesh is None:
            self.mesh, self.facet_tags = rectangle(comm, settings)
        else:
            if mesh.topology.dim != 2:
                raise ValueError(f"the biaxial specimen needs a 2D mesh, got "
                                 f"dimension {mesh.topology.dim}")
            self.mesh, self.facet_tags = mesh, _tag_sides(mesh, s.width, s.height)
        msh = self.mesh
        self._formulation(material)
        self.pressure = fem.Constant(msh, 0.0)
        self.top_increment = fem.Constant(msh, 0.0)
        ds = ufl.Measure("ds", domain=msh, subdomain_data=self.facet_tags)
        n = ufl.FacetNormal(msh)
        confined = ds(RIGHT) if s.lateral == "roller" else ds(LEFT) + ds(RIGHT)

        def external(test):
            return -self.pressure * ufl.inner(n, self.disp(test)) * confined

        bcs, self.top_dofs = self._boundary_conditions()
        self._make_solver(external, bcs, s.confining_pressure * s.height, "h3d_biaxial_")

        # Measures of the committed state.
        dxq = self.operator.dx
        sig = self.operator.stress_function
        self.w_reaction = fem.Function(self.W)
        self.w_reaction.x.array[self.top_dofs] = 1.0
        self._reaction_form = fem.form(self._committed_work(self.w_reaction))
        self._stress_forms = [fem.form(sig[i] * dxq) for i in (0, 1, 2, 5)]
        self._trace_form = fem.form(ufl.div(self.disp(self.w)) * dxq)
        self.area = self._assemble(fem.form(1.0 * dxq))

    # -- formulation ----------------------------------------------------------------
    def _formulation(self, material: Material) -> None:
        """Spaces (plain P2 or mixed), unknowns and the material operator on ``self.mesh``
        for ``self.settings`` (shared with the footing model)."""
        msh, s = self.mesh, self.settings
        self.mixed = s.regularised
        if self.mixed:
            self.W = sg.mixed_space(msh, s.degree)
            self.law = sg.SecondGradientLaw(s.D, s.penalty)
            self.U = self.W.sub(0)
        else:
            self.W = fem.functionspace(msh, ("Lagrange", s.degree, (2,)))
            self.U = self.W
        self.w = fem.Function(self.W, name="state")
        self.dw = fem.Function(self.W, name="increment")
        self.operator = MaterialOperator(msh, material, self.disp(self.dw), s.quadrature_degree)
        self.timers = Timers()

    def _make_solver(self, external, bcs, force_scale: float, prefix: str) -> None:
        """The step solver of the formulation (the mixed one with its linear blocks and
        MUMPS options) and the unknown counts."""
        s = self.settings
        internal = (sg.internal_work(self.law, self.operator, self.w, self.dw)
                    if self.mixed else None)
        self.solver = StepSolver(self.operator, self.dw, external, bcs,
                                 force_scale=force_scale, rtol=s.rtol, atol=s.atol,
                                 timers=self.timers, prefix=prefix, internal=internal,
                                 options_extra=sg.SOLVER_OPTIONS if self.mixed else None)
        self.counts = self._counts()

    def disp(self, f):
        """The displacement part of a function (or test function) of ``W``."""
        return ufl.split(f)[0] if self.mixed else f

    def _committed_work(self, test):
        """Internal virtual work of the committed state (for the platen reaction)."""
        sig, dxq = self.operator.stress_function, self.operator.dx
        if not self.mixed:
            return ufl.inner(sig, mandel_strain(test)) * dxq
        return self.law.work(sig, dxq, ufl.split(self.w), ufl.split(test),
                             ufl.dx(domain=self.mesh))

    def _counts(self) -> dict[str, int]:
        if self.mixed:
            return sg.unknown_counts(self.W)
        n = self.W.dofmap.index_map.size_global * self.W.dofmap.index_map_bs
        return {"u": n, "total": n}

    def _boundary_conditions(self):
        msh, tags, U = self.mesh, self.facet_tags, self.U
        fdim = msh.topology.dim - 1
        msh.topology.create_connectivity(fdim, msh.topology.dim)
        msh.topology.create_connectivity(0, msh.topology.dim)
        zero = fem.Constant(msh, 0.0)

        def side(tag, c):
            return fem.locate_dofs_topological(U.sub(c), fdim, tags.find(tag))

        top = side(TOP, 1)
        bcs = [fem.dirichletbc(zero, side(BOTTOM, 1), U.sub(1)),
               fem.dirichletbc(self.top_increment, top, U.sub(1))]
        if self.settings.lateral == "roller":
            bcs.append(fem.dirichletbc(zero, side(LEFT, 0), U.sub(0)))
        else:
            tol = 1e-9 * self.settings.height
            corner = dmesh.locate_entities(msh, 0, lambda x: (np.abs(x[0]) < tol)
                                           & (np.abs(x[1]) < tol))
            dofs = fem.locate_dofs_topological(U.sub(0), 0, corner)
            bcs.append(fem.dirichletbc(zero, dofs, U.sub(0)))
        return bcs, top

    # -- measures ---------------------------------------------------------------------
    def _assemble(self, form) -> float:
        return self.comm.allreduce(fem.assemble_scalar(form), op=MPI.SUM)

    def response(self) -> dict[str, float]:
        """Platen reaction (N per m of thickness), average stresses, trace of the strain,
        top displacement of the committed state (tension positive)."""
        avg = [self._assemble(f) / self.area for f in self._stress_forms]
        local = self.w.x.array[self.top_dofs]
        top = self.comm.allreduce(float(local[0]) if len(local) else -np.inf, op=MPI.MAX)
        return {"reaction_y": self._assemble(self._reaction_form), "s_xx": avg[0],
                "s_yy": avg[1], "s_zz": avg[2], "s_xy": avg[3] / math.sqrt(2.0),
                "trace_eps": self._assemble(self._trace_form) / self.area, "top_uy": top}

    @functools.cached_property
    def point_areas(self) -> np.ndarray:
        """Quadrature weight times Jacobian of each owned point."""
        v = ufl.TestFunction(self.operator.scalar_space)
        vec = fem.assemble_vector(fem.form(v * self.operator.dx))
        return vec.array[: self.operator.n_owned_points].copy()

    def quantity_averages(self) -> dict[str, float]:
        """Specimen averages (area-weighted) of the law's per-point quantities."""
        op, wts = self.operator, self.point_areas
        total = self.comm.allreduce(wts.sum(), op=MPI.SUM)
        n = op.n_owned_points
        return {k: self.comm.allreduce(float((v[:n] * wts).sum()), op=MPI.SUM) / total
                for k, v in op.quantities().items()}

    def points_in_disc(self, centre, radius: float) -> np.ndarray:
        """Boolean mask of the local quadrature points (owned and ghost) whose cell has
        its midpoint within ``radius`` of ``centre`` (a zone of whole cells)."""
        msh, op = self.mesh, self.operator
        cmap = msh.topology.index_map(msh.topology.dim)
        cells = np.arange(cmap.size_local + cmap.num_ghosts, dtype=np.int32)
        mid = dmesh.compute_midpoints(msh, msh.topology.dim, cells)[:, :2]
        inside = np.linalg.norm(mid - np.asarray(centre, float)[:2], axis=1) <= radius
        # The points of the quadrature space come cell by cell, in the local cell order.
        return np.repeat(inside, op.points_per_cell)

    def displacement(self) -> fem.Function:
        """The committed displacement as a function of its own (collapsed) space."""
        return self.w.sub(0).collapse() if self.mixed else self.w

    # -- stages -----------------------------------------------------------------------
    def start_from(self, state: np.ndarray) -> None:
        """Start from a material state in equilibrium with ``p0`` on every side (e.g. an
        isotropic compression at the material point), after checking that equilibrium.

        Args:
            state: ``[1, m]`` (copied to every point) or ``[n_points, m]`` (one state per
                local point, e.g. a weaker zone: each must be at the isotropic ``p0``).

        Raises:
            StepFailure: The state is not in equilibrium with the confining pressure.
        """
        op = self.operator
        self.pressure.value = self.settings.confining_pressure
        self.top_increment.value = 0.0
        op.set_state(np.broadcast_to(state, op.state0.shape))
        result = self.solver.solve()
        if not result.converged:
            raise StepFailure(f"the preloaded state is not in equilibrium: {result.describe()}")
        self.w.x.array[:] += self.dw.x.array
        self.w.x.scatter_forward()
        op.advance()
        self.dw.x.array[:] = 0.0


HISTORY_COLUMNS = [
    "step", "eps_a", "top_displacement", "force", "q", "p", "eps_v", "sigma_a_avg",
    "sigma_r_avg", "sigma_zz_avg", "tau_xy_avg", "newton_iterations", "d_eps_a", "attempts",
    "event_rounds", "events", "reequilibration_cuts", "wall_s",
]


#: Settings a continued run must share with its checkpoint (the final strain may change).
_RESTART_SETTINGS = tuple(f.name for f in dataclasses.fields(BiaxialSettings)
                          if f.name != "final_axial_strain")


class _Checkpoints:
    """Checkpoints of a biaxial run (:mod:`h3d_fenicsx.fem.checkpoint`): the unknowns
    (the parts ``u``, ``v``, ``λ`` of a mixed one), the step controller's predictor,
    the committed material state and, in the JSON part, the history so far."""

    def __init__(self, spec: BiaxialSpecimen, stepper, key: dict):
        from h3d_fenicsx.fem import checkpoint as ckpt

        self.ckpt, self.spec, self.stepper = ckpt, spec, stepper
        self.key = dict(key, partition=ckpt.partition_fingerprint(spec.mesh))
        if spec.mixed:
            self.unknowns = sg.Parts(spec.W)
            self.predictor = self.unknowns.renamed("predictor_")
        else:
            self._pred = fem.Function(spec.W, name="predictor")

    def _unknowns(self, fill: bool) -> dict:
        """The functions of the unknowns by name (``fill``: with the values of ``w``)."""
        spec = self.spec
        if not spec.mixed:
            return {"displacement": spec.w}
        return self.unknowns.take(spec.w.x.array) if fill else self.unknowns.functions

    def _predictor(self, values=None) -> dict:
        """The functions of the predictor by name (filled from ``values`` if given)."""
        if self.spec.mixed:
            return self.predictor.take(values) if values is not None else self.predictor.functions
        if values is not None:
            self._pred.x.array[:] = values
        return {"predictor": self._pred}

    def write(self, folder: Path, t: float, step: int, rows: list, ref: dict) -> Path:
        prev = self.stepper.problem.previous
        data = dict(self.key, t=t, step=step, next_dt=self.stepper.next_dt,
                    n_failures=self.stepper.n_failures,
                    predictor_dt=prev[1] if prev is not None else None, ref=ref, history=rows)
        functions = self._unknowns(True) | (self._predictor(prev[0]) if prev else {})
        path, _ = self.ckpt.write_checkpoint(folder, self.spec.comm, self.spec.mesh, functions,
                                             self.spec.operator, data)
        return path

    def read(self, folder: Path, meta: dict) -> None:
        spec = self.spec
        self.ckpt.check_compatible(meta, {"partition": self.key["partition"]})
        has_pred = bool(meta.get("predictor_dt"))
        functions = self._unknowns(False) | (self._predictor() if has_pred else {})
        self.ckpt.read_checkpoint(folder, spec.comm, spec.mesh, functions, spec.operator)
        if spec.mixed:
            self.unknowns.put(spec.w.x.array)
            spec.w.x.scatter_forward()
        spec.dw.x.array[:] = 0.0
        if has_pred:
            values = np.zeros_like(spec.w.x.array)
            if spec.mixed:
                self.predictor.put(values)
            else:
                values[:] = self._pred.x.array
            self.stepper.problem.previous = (values, meta["predictor_dt"])
        self.stepper.dt, self.stepper.n_failures = meta["next_dt"], meta["n_failures"]


def restart_key(settings: BiaxialSettings, material: Material, comm, **extra) -> dict:
    """What a continued run must share with its checkpoint: the settings (but the final
    strain), the material, its state layout, the number of ranks and ``extra`` (e.g. the
    description of the initial state and the checksum of a mesh file)."""
    return {"settings": {k: getattr(settings, k) for k in _RESTART_SETTINGS},
            "material": json.loads(json.dumps(material.describe(), default=str)),
            "state_layout": material.state_layout, "n_ranks": comm.size,
            "initial": json.loads(json.dumps(extra, default=str))}


def run_biaxial(comm, settings: BiaxialSettings, material: Material,
                initial_state, log=None, mesh=None, on_row=None, *,
                checkpoints: Path | None = None, restart: Path | None = None,
                checkpoint_every: int | None = None, checkpoint_wall_s: float = 600.0,
                key_extra: dict | None = None, interrupt_at_step: int | None = None):
    """Run the drained plane-strain biaxial compression from a preloaded state.

    Args:
        comm: MPI communicator.
        settings: The test settings (validated first).
        material: The law.
        initial_state: A state ``[1, m]`` in equilibrium with an isotropic ``p0`` (e.g.
            from :func:`h3d_fenicsx.point.drivers.isotropic_compression`), copied to
            every point; or ``initial_state(specimen)`` returning ``[n_points, m]``
            (one state per local point, e.g. with a weaker zone). Not used when the
            run continues from ``restart``.
        log: Progress printer (rank 0), default silent.
        mesh: A 2D mesh of the rectangle instead of the structured one.
        on_row: Called as ``on_row(row, specimen)`` after every committed step (and
            at the start; not for the rows of a checkpoint), e.g. to write the row and
            the fields.
        checkpoints: A results folder to write checkpoints into (``checkpoints /
            "checkpoint"``, :mod:`h3d_fenicsx.fem.checkpoint`); None: none.
        restart: A results folder whose newest checkpoint the run continues from: the
            same settings (but the final strain), material, initial state
            (``key_extra``), mesh and number of ranks, or
            :class:`~h3d_fenicsx.fem.checkpoint.CheckpointError`. The continued run
            equals the uninterrupted one bit for bit on one rank and with the plain
            formulation (the mixed one on several ranks repeats itself only to about
            1e-14, restart or not).
        checkpoint_every: A checkpoint every N committed steps; None: every
            ``checkpoint_wall_s`` seconds. One is always written at the end (also after
            a collapse or an interruption) when ``checkpoints`` is given.
        checkpoint_wall_s: See ``checkpoint_every``.
        key_extra: Data of the run that a continuation must share (see ``restart``).
        interrupt_at_step: Test hook: behave as if SIGTERM arrived during this step.

    Returns:
        ``(history, specimen, stepper)``, ``history`` mapping column names to arrays
        (row 0: the start of axial loading).

    Raises:
        StepFailure: The run collapsed (``history`` and ``specimen`` attached).
        RunInterrupted: SIGINT/SIGTERM/SIGUSR1 (or the hook): stopped at a committed
            step, after a checkpoint of it (``history`` and ``specimen`` attached).
        CheckpointError: ``restart`` holds no usable checkpoint for this run.
    """
    from h3d_fenicsx.fem.run_control import (
        RunInterrupted,
        StopNow,
        StopRequest,
        checkpoint_or_stop,
        stop_hint,
    )

    log = log or (lambda *a, **k: None)
    settings.validate()
    key = restart_key(settings, material, comm, **(key_extra or {}))
    meta = None
    if restart is not None:  # checked before any work
        from h3d_fenicsx.fem.checkpoint import open_checkpoint

        folder, meta = open_checkpoint(restart, comm, key)
    t_start = time.perf_counter()
    spec = BiaxialSpecimen(comm, settings, material, mesh=mesh)
    s = settings
    p0 = s.confining_pressure
    columns = HISTORY_COLUMNS + [f"avg_{k}" for k in material.quantity_names]

    def set_axial(t_a, t_b):
        spec.top_increment.value = -(t_b - t_a) * s.height
        spec.pressure.value = p0

    stepper = LoadStepper(spec.solver, spec.w, set_axial, dt=s.axial_step,
                          dt_min=s.min_axial_step, dt_max=s.max_axial_step or s.axial_step,
                          grow=s.step_growth, log=log)
    saver = _Checkpoints(spec, stepper, key) if checkpoints or meta else None
    if meta is None:
        spec.start_from(initial_state(spec) if callable(initial_state) else initial_state)
        ref, rows, t0, first, wall0 = spec.response(), [], 0.0, 1, 0.0
    else:
        saver.read(folder, meta)
        ref, rows, t0 = meta["ref"], list(meta["history"]), meta["t"]
        first, wall0 = meta["step"] + 1, meta["history"][-1]["wall_s"]
        log(f"continuing from the checkpoint of step {meta['step']} in {folder} "
            f"(axial strain {100 * rows[-1]['eps_a']:.4g} %)")

    def record(step):
        r = spec.response()
        sigma_a = -r["reaction_y"] / s.width
        row = {
            "step": step.index if step else 0,
            "eps_a": (ref["top_uy"] - r["top_uy"]) / s.height,
            "top_displacement": ref["top_uy"] - r["top_uy"], "force": -r["reaction_y"],
            "q": sigma_a - p0, "p": (sigma_a + p0 - r["s_zz"]) / 3,
            "eps_v": -(r["trace_eps"] - ref["trace_eps"]), "sigma_a_avg": -r["s_yy"],
            "sigma_r_avg": -r["s_xx"], "sigma_zz_avg": -r["s_zz"], "tau_xy_avg": -r["s_xy"],
            "newton_iterations": step.iterations if step else 0,
            "d_eps_a": step.dt if step else 0.0, "attempts": step.attempts if step else 0,
            "event_rounds": step.event_rounds if step else 0,
            "events": step.events if step else 0,
            "reequilibration_cuts": step.reequilibration_cuts if step else 0,
            "wall_s": wall0 + time.perf_counter() - t_start,
        }
        row.update({f"avg_{k}": v for k, v in spec.quantity_averages().items()})
        rows.append(row)
        if on_row is not None:
            on_row(row, spec)
        return row

    if meta is None:
        record(None)
    last = {"t": t0, "step": first - 1, "saved_step": None if meta is None else first - 1,
            "saved_wall": time.perf_counter()}

    def save() -> Path:
        t_ck = time.perf_counter()
        path = saver.write(checkpoints, last["t"], last["step"], rows, ref)
        last["saved_step"], last["saved_wall"] = last["step"], time.perf_counter()
        spec.timers.add("checkpoint", time.perf_counter() - t_ck)
        log(f"checkpoint of step {last['step']} written to {path} "
            f"({time.perf_counter() - t_ck:.1f} s)")
        return path

    def on_step(step):
        row = record(step)
        last["t"], last["step"] = step.t, step.index
        log(f"step {step.index:4d}  eps_a {100 * row['eps_a']:7.3f} %  q {row['q'] / 1e3:9.3f} "
            f"kPa  eps_v {100 * row['eps_v']:7.3f} %  newton {step.iterations:2d}  "
            f"events {step.events:4d}  wall {row['wall_s']:7.1f} s")
        if checkpoints is None:
            return
        checkpoint_or_stop(comm, stop, step.index, save, every=checkpoint_every,
                           wall_s=checkpoint_wall_s,
                           since_saved_s=time.perf_counter() - last["saved_wall"],
                           interrupt_at_step=interrupt_at_step)

    failure = None
    # Signals stop the run at a committed step only when there is a checkpoint to write;
    # without one they keep their usual meaning (Ctrl-C stops at once).
    with StopRequest(comm) if checkpoints is not None else contextlib.nullcontext() as stop:
        if stop is not None:  # act at once: the step in progress is abandoned
            stepper.set_poll(stop.poll)
            log(stop_hint())
        try:
            stepper.run(t0, s.final_axial_strain, on_step=on_step, first_index=first)
        except (StepFailure, RunInterrupted, StopNow) as exc:
            failure = exc
        if (checkpoints is not None and not isinstance(failure, RunInterrupted)
                and last["saved_step"] != last["step"]):
            save()  # the end of the run, or its last committed step
        if isinstance(failure, StopNow):
            failure = RunInterrupted(f"stopped after step {last['step']} on {failure.why} "
                                     f"(step {last['step'] + 1} abandoned)",
                                     Path(checkpoints) / "checkpoint", last["step"])
    history = {c: np.array([row[c] for row in rows], dtype=float) for c in columns}
    if failure is not None:
        failure.history, failure.specimen = history, spec
        raise failure
    return history, spec, stepper


def write_csv(path: Path, history: dict[str, np.ndarray], comm) -> None:
    """Write a history (columns) as CSV on rank 0."""
    if comm.rank != 0:
        return
    names = list(history)
    data = np.column_stack([history[k] for k in names])
    np.savetxt(path, data, delimiter=",", header=",".join(names), comments="", fmt="%.17g")
