"""A rigid, rough strip footing pushed into a 3D-H layer (plane strain, half domain).

The layer is weightless and carries a surcharge ``q0`` on its surface, so that the
initial state is uniform: every point at the isotropic state ``p = q0`` of a
material-point isotropic compression. By symmetry only the half ``x >= 0`` is
meshed: the rectangle ``[0, L] x [-H, 0]`` (x1 horizontal, x2 vertical, the surface
at ``x2 = 0``; unit thickness along x3), the footing of width ``B`` on
``0 <= x1 <= B/2`` of the surface.

Boundary conditions (settlement control):

* symmetry ``x1 = 0``: ``u_1 = 0``; far side ``x1 = L``: ``u_1 = 0`` (rollers);
* bottom ``x2 = -H``: ``u_1 = u_2 = 0`` (``bottom = "fixed"``, default) or ``u_2 = 0``
  (``"roller"``);
* the footing (rigid and rough): ``u_1 = 0``, ``u_2 = -s`` (the settlement);
* the surface outside the footing: the surcharge, a traction ``-q0 n``.

At ``s = 0`` the uniform isotropic stress ``-q0 I`` is in equilibrium with these
conditions (the rollers and the footing carry ``q0``), which :meth:`FootingModel.start_from`
checks; the footing pressure then is ``q0``.

The footing pressure is ``p = -2 F_2 / B`` with ``F_2`` the vertical force (per m)
that the half footing exerts on the soil, the reaction of its displacement
condition: the committed internal virtual work of a virtual field equal to 1 on the
footing's vertical displacement unknowns, minus its external work (the surcharge
acts on the facets next to the footing's edge, where the field is not zero).

The mesh (:func:`graded_rectangle`) is a structured grid of squares of side ``h``
over ``[0, B] x [-B, 0]`` (``h = B / (2 n)``, ``n`` cells across the half footing),
then cells growing geometrically by ``growth`` towards the far side and the bottom;
each grid cell is cut into triangles (``diagonal``). The edge of the footing is a
vertex.

Formulations as in :mod:`h3d_fenicsx.fem.biaxial` (whose formulation helpers the
model shares): ``D = 0`` the plain displacement formulation (P2), ``D > 0`` the local
second-gradient mixed formulation (:mod:`h3d_fenicsx.fem.second_gradient`).

Prandtl's bearing capacity of a weightless soil under a surcharge,
``q_ult = q0 N_q`` with ``N_q = exp(pi tan phi) tan^2(45 deg + phi / 2)``
(:func:`prandtl_nq`), for the friction angles of the law in plane strain
(:func:`plane_strain_friction_angles`).
"""

from __future__ import annotations

import dataclasses
import math
import time
from pathlib import Path

import numpy as np
import ufl
from dolfinx import fem
from dolfinx import mesh as dmesh
from mpi4py import MPI

from h3d_fenicsx.fem.biaxial import BiaxialSpecimen
from h3d_fenicsx.fem.loading import Checkpoints, LoadSteps, Observer, restart_key, run_loading
from h3d_fenicsx.fem.solver import StepFailure
from h3d_fenicsx.law.material import Material

#: Facet markers of the half domain.
SYMMETRY, FAR, BOTTOM, FOOTING, SURFACE = 1, 2, 3, 4, 5


@dataclasses.dataclass
class FootingSettings:
    """Options of the strip footing (SI units; settlements as fractions of ``B``).

    Attributes:
        footing_width: B (m), > 0.
        length, depth: L and H of the half domain (m), ``L >= B / 2``, ``H > 0``.
        cells_under: n, cells across the half footing (``h = B / (2 n)``), >= 1.
        growth: Size ratio of neighbouring cells outside ``[0, B] x [-B, 0]``, >= 1.
        diagonal: ``"right"``, ``"left"`` or ``"crossed"`` (how the squares are cut).
        surcharge: q0 (Pa), > 0; the initial isotropic stress.
        final_settlement: s / B at the end, in (0, 0.5].
        settlement_step, min_settlement_step, max_settlement_step, step_growth: Load
            stepping (in s / B).
        degree, quadrature_degree: Displacement degree and stress quadrature.
        bottom: ``"fixed"`` or ``"roller"``.
        D: Second-gradient modulus (N); 0: the plain displacement formulation.
        penalty: Penalty r (Pa) on ``grad u - v`` (mixed formulation only).
        rtol, atol: Newton tolerances (``atol`` relative to q0 B).
    """

    footing_width: float = 0.1
    length: float = 1.0
    depth: float = 0.5
    cells_under: int = 4
    growth: float = 1.3
    diagonal: str = "crossed"
    surcharge: float = 100e3
    final_settlement: float = 0.1
    settlement_step: float = 0.005
    min_settlement_step: float = 1e-5
    max_settlement_step: float | None = None
    step_growth: float = 1.0
    degree: int = 2
    quadrature_degree: int = 2
    bottom: str = "fixed"
    D: float = 0.0
    penalty: float = 0.0
    rtol: float = 1e-9
    atol: float = 1e-10

    def validate(self) -> None:
        """Raise ValueError naming any value out of range (before any work)."""
        def finite(x):
            return isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)

        b = self.footing_width
        checks = [
            (finite(b) and b > 0, f"footing width B = {b!r} m must be > 0"),
            (finite(self.length) and finite(b) and self.length >= b / 2,
             f"length L = {self.length!r} m must be >= B / 2"),
            (finite(self.depth) and self.depth > 0, f"depth H = {self.depth!r} m must be > 0"),
            (isinstance(self.cells_under, int) and self.cells_under >= 1,
             f"cells under the half footing = {self.cells_under!r} must be an integer >= 1"),
            (finite(self.growth) and 1.0 <= self.growth <= 3.0,
             f"growth = {self.growth!r} must be in [1, 3]"),
            (self.diagonal in ("right", "left", "crossed"),
             f"diagonal = {self.diagonal!r} must be 'right', 'left' or 'crossed'"),
            (finite(self.surcharge) and self.surcharge > 0,
             f"surcharge q0 = {self.surcharge!r} Pa must be > 0"),
            (self.degree in (1, 2, 3), f"degree = {self.degree!r} must be 1, 2 or 3"),
            (isinstance(self.quadrature_degree, int) and self.quadrature_degree >= 1,
             f"quadrature degree = {self.quadrature_degree!r} must be >= 1"),
            (self.bottom in ("fixed", "roller"),
             f"bottom = {self.bottom!r} must be 'fixed' or 'roller'"),
            (finite(self.D) and self.D >= 0,
             f"second-gradient modulus D = {self.D!r} N must be >= 0"),
            (finite(self.penalty) and self.penalty >= 0,
             f"penalty r = {self.penalty!r} Pa must be >= 0"),
            (self.D == 0 or self.degree >= 2,
             f"degree = {self.degree}: the second-gradient formulation needs degree >= 2"),
        ]
        for ok, message in checks:
            if not ok:
                raise ValueError(message)
        self.load_steps()

    def load_steps(self) -> LoadSteps:
        """The stepping of the settlement over B (validated)."""
        return LoadSteps(final=self.final_settlement, first=self.settlement_step,
                         minimum=self.min_settlement_step, maximum=self.max_settlement_step,
                         growth=self.step_growth, what="settlement s/B", parameter="s_over_B")

    @property
    def regularised(self) -> bool:
        """The mixed second-gradient formulation (``D > 0``)."""
        return self.D > 0

    @property
    def h(self) -> float:
        """The side of the squares under the footing (m)."""
        return self.footing_width / (2 * self.cells_under)


# -- mesh ------------------------------------------------------------------------------
def graded_nodes(extent: float, fine: float, h: float, growth: float) -> np.ndarray:
    """Node coordinates from 0 to ``extent``: cells of size ``h`` up to ``fine`` (rounded
    to whole cells), then cells growing by ``growth``, the last ones scaled to end at
    ``extent`` exactly. Increasing, starting at 0.
    """
    fine = min(fine, extent)
    n_fine = max(1, round(fine / h))
    nodes = list(np.linspace(0.0, n_fine * h, n_fine + 1))
    if nodes[-1] > extent * (1 - 1e-12):
        return np.linspace(0.0, extent, n_fine + 1)
    rest = extent - nodes[-1]
    sizes, size = [], h
    while sum(sizes) < rest * (1 - 1e-9):
        size *= growth
        sizes.append(size)
    sizes = np.array(sizes)
    if len(sizes) > 1 and sizes.sum() - rest > 0.5 * sizes[-1]:
        sizes = sizes[:-1]  # the last cell overshoots by more than its half: stretch
    sizes *= rest / sizes.sum()
    return np.concatenate([nodes, nodes[-1] + np.cumsum(sizes)])


def graded_rectangle(comm, settings: FootingSettings):
    """The graded mesh of the half domain and its facet tags (see the module docstring)."""
    s = settings
    b, h = s.footing_width, s.h
    xs = graded_nodes(s.length, b, h, s.growth)
    ys = graded_nodes(s.depth, b, h, s.growth)
    # ensure the footing's edge B/2 is a node (it is: B/2 = n h)
    nx, ny = len(xs) - 1, len(ys) - 1
    msh = dmesh.create_rectangle(comm, [[0.0, 0.0], [float(nx), float(ny)]], [nx, ny],
                                 dmesh.CellType.triangle,
                                 diagonal=getattr(dmesh.DiagonalType, s.diagonal))
    x = msh.geometry.x
    x[:, 0] = np.interp(x[:, 0], np.arange(nx + 1), xs)
    x[:, 1] = -np.interp(ny - x[:, 1], np.arange(ny + 1), ys)
    return msh, tag_facets(msh, s)


def tag_facets(msh, settings: FootingSettings):
    """Facet tags SYMMETRY, FAR, BOTTOM, FOOTING, SURFACE of a mesh of the half domain."""
    s = settings
    tol = 1e-9 * max(s.length, s.depth)
    half = s.footing_width / 2
    fdim = msh.topology.dim - 1
    sides = [(SYMMETRY, lambda x: np.isclose(x[0], 0.0, atol=tol)),
             (FAR, lambda x: np.isclose(x[0], s.length, atol=tol)),
             (BOTTOM, lambda x: np.isclose(x[1], -s.depth, atol=tol)),
             (FOOTING, lambda x: np.isclose(x[1], 0.0, atol=tol) & (x[0] <= half + tol)),
             (SURFACE, lambda x: np.isclose(x[1], 0.0, atol=tol) & (x[0] >= half - tol))]
    facets, values = [], []
    for tag, where in sides:
        f = dmesh.locate_entities_boundary(msh, fdim, where)
        facets.append(f)
        values.append(np.full(len(f), tag, dtype=np.int32))
    facets, values = np.concatenate(facets), np.concatenate(values)
    # a facet on two sides (none but in a degenerate mesh): keep its first tag
    facets, first = np.unique(facets, return_index=True)
    return dmesh.meshtags(msh, fdim, facets, values[first])


def read_half_domain(path, comm):
    """Read a 2D gmsh mesh of the half domain ``[0, L] x [-H, 0]``; returns
    ``(mesh, L, H)``. Check its dimension first (:func:`h3d_fenicsx.fem.biaxial.msh_dimension`).

    Raises:
        ValueError: The mesh does not span ``[0, L] x [-H, 0]``.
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
    size = max(hi[0] - lo[0], hi[1] - lo[1])
    if abs(lo[0]) > 1e-9 * size or abs(hi[1]) > 1e-9 * size:
        raise ValueError(f"mesh = {str(path)!r} is not allowed: it must span [0, L] x [-H, 0] "
                         f"(x from 0, the surface at y = 0); it spans [{lo[0]:g}, {hi[0]:g}] "
                         f"x [{lo[1]:g}, {hi[1]:g}]")
    return msh, hi[0], -lo[1]


# -- the model -----------------------------------------------------------------------------
class FootingModel(BiaxialSpecimen):
    """The FE model of the half layer: spaces, operator, solver, measures.

    Shares the formulation helpers of :class:`~h3d_fenicsx.fem.biaxial.BiaxialSpecimen`
    (``disp``, the committed work, the unknown counts, the averages of the law's
    quantities, ``displacement``); its own mesh, conditions and measures.

    Attributes:
        W, w, dw, operator, solver, counts: As the biaxial specimen's.
        footing_increment: The settlement increment of the step (m, downwards
            positive) as a constant of the footing's displacement condition.
    """

    def __init__(self, comm, settings: FootingSettings, material: Material, mesh=None):
        settings.validate()
        self.comm = comm
        self.settings = s = settings
        self.material = material
        if mesh is None:
            self.mesh, self.facet_tags = graded_rectangle(comm, settings)
        else:
            if mesh.topology.dim != 2:
                raise ValueError(f"the footing needs a 2D mesh, got dimension "
                                 f"{mesh.topology.dim}")
            if mesh.topology.cell_name() != "triangle":
                raise ValueError(f"the footing needs a mesh of triangles, got "
                                 f"{mesh.topology.cell_name()}s")
            self.mesh, self.facet_tags = mesh, tag_facets(mesh, s)
        msh = self.mesh
        self._check_edge_vertex()
        self._formulation(material)
        self.pressure = fem.Constant(msh, 0.0)  # the surcharge
        self.footing_increment = fem.Constant(msh, 0.0)
        ds = ufl.Measure("ds", domain=msh, subdomain_data=self.facet_tags)
        n = ufl.FacetNormal(msh)

        def external(test):
            return -self.pressure * ufl.inner(n, self.disp(test)) * ds(SURFACE)

        self._external = external
        bcs, self.footing_dofs = self._boundary_conditions()
        self._make_solver(external, bcs, s.surcharge * s.footing_width, "h3d_footing_")
        dxq = self.operator.dx
        sig = self.operator.stress_function
        self.w_reaction = fem.Function(self.W)
        self.w_reaction.x.array[self.footing_dofs] = 1.0
        self._reaction_form = fem.form(self._committed_work(self.w_reaction)
                                       - external(self.w_reaction))
        self._stress_forms = [fem.form(sig[i] * dxq) for i in (0, 1, 2, 5)]
        self._trace_form = fem.form(ufl.div(self.disp(self.w)) * dxq)
        self.area = self._assemble(fem.form(1.0 * dxq))
        tdim = msh.topology.dim
        self.n_cells = msh.topology.index_map(tdim).size_global
        #: The largest displacement of the start check over B (:meth:`start_from`).
        self.initial_motion = None

    def _check_edge_vertex(self) -> None:
        """The footing's edge ``(B/2, 0)`` must be a vertex (else the footing is not B)."""
        s, msh = self.settings, self.mesh
        x = msh.geometry.x
        tol = 1e-6 * s.footing_width
        near = bool(np.any((np.abs(x[:, 0] - s.footing_width / 2) < tol)
                           & (np.abs(x[:, 1]) < tol)))
        if not self.comm.allreduce(near, op=MPI.LOR):
            raise ValueError(f"footing width B = {s.footing_width!r} m is not allowed with "
                             "this mesh: it must have a vertex at the footing's edge "
                             f"(B/2, 0) = ({s.footing_width / 2:g}, 0)")

    def _boundary_conditions(self):
        msh, tags, U = self.mesh, self.facet_tags, self.U
        fdim = msh.topology.dim - 1
        msh.topology.create_connectivity(fdim, msh.topology.dim)
        zero = fem.Constant(msh, 0.0)

        def side(tag, c):
            return fem.locate_dofs_topological(U.sub(c), fdim, tags.find(tag))

        footing_y = side(FOOTING, 1)
        bcs = [fem.dirichletbc(zero, side(SYMMETRY, 0), U.sub(0)),
               fem.dirichletbc(zero, side(FAR, 0), U.sub(0)),
               fem.dirichletbc(zero, side(BOTTOM, 1), U.sub(1)),
               fem.dirichletbc(zero, side(FOOTING, 0), U.sub(0)),
               fem.dirichletbc(self.footing_increment, footing_y, U.sub(1))]
        if self.settings.bottom == "fixed":
            bcs.append(fem.dirichletbc(zero, side(BOTTOM, 0), U.sub(0)))
        return bcs, footing_y

    # -- measures ---------------------------------------------------------------------
    def response(self) -> dict[str, float]:
        """Footing force and pressure, average stresses, settlement (committed state)."""
        s = self.settings
        avg = [self._assemble(f) / self.area for f in self._stress_forms]
        local = self.w.x.array[self.footing_dofs]
        top = self.comm.allreduce(float(local[0]) if len(local) else -np.inf, op=MPI.MAX)
        force_half = self._assemble(self._reaction_form)
        return {"force_y_half": force_half, "pressure": -2.0 * force_half / s.footing_width,
                "s_xx": avg[0], "s_yy": avg[1], "s_zz": avg[2],
                "s_xy": avg[3] / math.sqrt(2.0),
                "trace_eps": self._assemble(self._trace_form) / self.area,
                "footing_uy": top}

    def cell_values(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """Vertex coordinates ``[n, 3, 2]`` of every cell and the cell mean of the law's
        per-point quantity ``name`` ``[n]``, gathered on every rank (triangles)."""
        msh, op = self.mesh, self.operator
        n_owned = msh.topology.index_map(2).size_local
        q = op.quantities()[name][: n_owned * op.points_per_cell]
        values = q.reshape(n_owned, op.points_per_cell).mean(axis=1)
        return self.cell_vertices(), np.concatenate(self.comm.allgather(values))

    def cell_vertices(self) -> np.ndarray:
        """Vertex coordinates ``[n, 3, 2]`` of every (owned) cell, gathered on every rank."""
        msh = self.mesh
        n_owned = msh.topology.index_map(2).size_local
        dofs = msh.geometry.dofmap[:n_owned, :3]
        xy = msh.geometry.x[dofs][:, :, :2]
        return np.concatenate(self.comm.allgather(xy))

    # -- stages -----------------------------------------------------------------------
    def start_from(self, state: np.ndarray) -> float:
        """Start from the isotropic state at ``q0`` (``[1, m]``, copied to every point),
        after checking its equilibrium with the surcharge at zero settlement.

        Returns:
            The largest displacement of the check's solve over B (zero up to round-off).

        Raises:
            StepFailure: The state is not in equilibrium with the surcharge.
        """
        op = self.operator
        self.pressure.value = self.settings.surcharge
        self.footing_increment.value = 0.0
        op.set_state(np.broadcast_to(state, op.state0.shape))
        result = self.solver.solve()
        if not result.converged:
            raise StepFailure(f"the initial state is not in equilibrium: {result.describe()}")
        u = self.disp_values(self.dw)
        moved = self.comm.allreduce(float(np.abs(u).max()) if len(u) else 0.0, op=MPI.MAX)
        self.w.x.array[:] += self.dw.x.array
        self.w.x.scatter_forward()
        op.advance()
        self.dw.x.array[:] = 0.0
        return moved / self.settings.footing_width

    def disp_values(self, f: fem.Function) -> np.ndarray:
        """The local displacement values of a function of ``W``."""
        if not self.mixed:
            return f.x.array
        _, dofs = self.W.sub(0).collapse()
        return f.x.array[dofs]

    # -- the run (:class:`~h3d_fenicsx.fem.loading.Specimen`) ---------------------------
    columns = ("settlement", "s_over_B", "pressure", "force")

    def row(self, ref: dict) -> dict[str, float]:
        """The settlement (from ``ref``), its ratio to B, the footing pressure and the
        force per m of the whole footing."""
        r = self.response()
        b = self.settings.footing_width
        settlement = ref["footing_uy"] - r["footing_uy"]
        return {"settlement": settlement, "s_over_B": settlement / b,
                "pressure": r["pressure"], "force": r["pressure"] * b}

    def progress(self, row: dict) -> str:
        return (f"s/B {100 * row['s_over_B']:6.2f} %  pressure "
                f"{row['pressure'] / 1e3:9.1f} kPa")


#: Settings a continued run must share with its checkpoint (the final settlement may change).
_RESTART_SETTINGS = tuple(f.name for f in dataclasses.fields(FootingSettings)
                          if f.name != "final_settlement")


class _InitialMotion(Observer):
    """The start check's motion on the model, also for a run continued from a checkpoint
    (it is kept in the reference response)."""

    def start(self, run) -> None:
        run.specimen.initial_motion = run.ref["initial_motion"]


def run_footing(comm, settings: FootingSettings, material: Material, initial_state,
                log=None, mesh=None, observers: tuple[Observer, ...] = (), on_start=None, *,
                checkpoints: Path | None = None, restart: Path | None = None,
                checkpoint_every: int | None = None, checkpoint_wall_s: float = 600.0,
                key_extra: dict | None = None, interrupt_at_step: int | None = None):
    """Push the footing down from the uniform initial state to ``final_settlement``.

    Args:
        comm: MPI communicator.
        settings: The settings (validated first).
        material: The law.
        initial_state: The isotropic state ``[1, m]`` at ``q0`` (e.g. from
            :func:`h3d_fenicsx.point.laboratory.isotropic_compression`); not used when the
            run continues from ``restart``.
        log: Progress printer (rank 0), default silent.
        mesh: A 2D mesh of the half domain instead of the graded one.
        observers: What to write as the run goes (:mod:`h3d_fenicsx.fem.loading`).
        on_start: ``on_start(model)`` once the model is built, before the start check.
        checkpoints: A results folder to write checkpoints into; None: none.
        restart: A results folder whose newest checkpoint the run continues from: the
            same settings (but the final settlement), material, ``key_extra``, mesh and
            number of ranks, or :class:`~h3d_fenicsx.fem.checkpoint.CheckpointError`.
        checkpoint_every, checkpoint_wall_s, interrupt_at_step: See
            :class:`~h3d_fenicsx.fem.loading.Checkpoints` (``every``, ``wall_s``).
        key_extra: Data of the run that a continuation must share (e.g. a mesh checksum).

    Returns:
        ``(history, model, stepper)``; ``history`` maps the columns (``step``,
        :attr:`FootingModel.columns`, the step's bookkeeping, ``avg_<quantity>``) to
        arrays, row 0 the start.

    Raises:
        StepFailure: The start check failed or the stepping gave up; from the stepping
            it carries ``history`` and ``specimen`` (the model) of the committed steps.
        RunInterrupted: SIGINT/SIGTERM/SIGUSR1 (or the hook): stopped at a committed
            step, after a checkpoint of it (``history`` and ``specimen`` attached).
        CheckpointError: ``restart`` holds no usable checkpoint for this run.
    """
    settings.validate()
    key = restart_key(settings, _RESTART_SETTINGS, material, comm, initial=key_extra or {})
    saver = Checkpoints(checkpoints, restart, checkpoint_every, checkpoint_wall_s, key,
                        interrupt_at_step)
    saver.open(comm)  # checked before any work
    t_start = time.perf_counter()
    model = FootingModel(comm, settings, material, mesh=mesh)
    s = settings
    if on_start is not None:
        on_start(model)

    def set_load(t_a, t_b):
        model.footing_increment.value = -(t_b - t_a) * s.footing_width
        model.pressure.value = s.surcharge

    def start() -> dict:
        moved = model.start_from(initial_state)
        return dict(model.response(), initial_motion=moved)

    run = run_loading(model, set_load, s.load_steps(), saver, (_InitialMotion(), *observers),
                      start=start, log=log, started=t_start)
    return run.history, model, run.stepper


def limit_load(history: dict[str, np.ndarray], up_to: float = 0.1) -> dict[str, float]:
    """The limit load: the largest footing pressure for ``s / B <= up_to``.

    Returns ``pressure`` (Pa), ``s_over_B`` where it is reached, and ``peak``: whether
    the pressure falls after it (a maximum inside the range, not at its end).
    """
    sb, p = history["s_over_B"], history["pressure"]
    inside = sb <= up_to * (1 + 1e-9)
    k = int(np.argmax(np.where(inside, p, -np.inf)))
    last = int(np.flatnonzero(inside)[-1])
    return {"pressure": float(p[k]), "s_over_B": float(sb[k]), "peak": bool(k < last)}


# -- Prandtl ---------------------------------------------------------------------------
def prandtl_nq(phi_deg: float) -> float:
    """Prandtl's ``N_q = exp(pi tan phi) tan^2(45 deg + phi / 2)``."""
    phi = math.radians(phi_deg)
    return math.exp(math.pi * math.tan(phi)) * math.tan(math.pi / 4 + phi / 2) ** 2


def plane_strain_friction_angles(material: Material, state, confining: float,
                                 strain=None, eps_a_max: float = 0.2,
                                 d_eps: float = 1e-3) -> dict:
    """The law's peak and large-strain friction angles in plane strain at ``confining``.

    A drained plane-strain biaxial test at the material point
    (:func:`h3d_fenicsx.point.plane_strain.plane_strain_biaxial`) from ``state`` to
    ``eps_a_max``; ``sin phi = (sigma_1 - sigma_3) / (sigma_1 + sigma_3)`` with
    ``sigma_1`` the axial and ``sigma_3`` the lateral stress. The peak angle is the
    largest; the large-strain angle the mean of ``sin phi`` over the last quarter of
    the test (the response of a coarse orientation set comes in bursts).

    Returns:
        ``phi_peak_deg``, ``eps_a_peak``, ``phi_large_deg``, ``phi_end_deg``,
        ``eps_a_max``.
    """
    from h3d_fenicsx.point.plane_strain import plane_strain_biaxial

    r = plane_strain_biaxial(material, state, eps_a_max, d_eps, confining, strain=strain)
    s1, s3 = r.stress[:, 1], r.stress[:, 0]
    sin_phi = (s1 - s3) / (s1 + s3)
    k = int(np.argmax(sin_phi))
    n = len(sin_phi)
    tail = sin_phi[n - max(1, n // 4):]
    return {"phi_peak_deg": math.degrees(math.asin(sin_phi[k])), "eps_a_peak": k * d_eps,
            "phi_large_deg": math.degrees(math.asin(float(tail.mean()))),
            "phi_end_deg": math.degrees(math.asin(sin_phi[-1])), "eps_a_max": eps_a_max}
