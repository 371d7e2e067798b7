"""The drained triaxial test on a cylindrical specimen, by finite elements.

Stages:

1. isotropic compression: the confining pressure ``p0`` acts on the top and
   lateral faces (traction ``-p0 n``), the bottom is held in z; or, for a law
   preloaded at the material point, the specimen starts from that state;
2. drained axial compression: the top face is displaced down (prescribed
   ``u_z``) while the lateral pressure stays ``p0``.

Platens are smooth by default: only ``u_z`` is prescribed on the ends, and the
remaining rigid-body modes are removed by constraints that every homogeneous
deformation satisfies (``u_x = u_y = 0`` at the centre of the bottom face,
``u_y = 0`` at the point ``(R, 0, 0)``, with the rotation about the axis free
to absorb ``eps_xy``), so the response is homogeneous even for an anisotropic
orientation set, whose shear strains under axial load are not zero. Rough
platens fix ``u_x = u_y = 0`` on both ends.

Kinematics: small strain on the reference mesh; the strain is the sum of the
step increments. Results are reported in the soil-mechanics convention
(compression positive): ``eps_a`` from the start of axial loading,
``q = sigma_a - sigma_r`` with ``sigma_a`` from the platen reaction over the
reference area, ``p = (sigma_a + 2 sigma_r) / 3``, ``eps_v`` from the start of
axial loading; ``q_avg`` from the volume average of the stress is reported as
a check.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import shutil
import time
from pathlib import Path

import numpy as np
import ufl
from dolfinx import fem
from dolfinx import mesh as dmesh
from mpi4py import MPI

from h3d_fenicsx.fem.loading import (
    SOLVE_TIMERS,
    Checkpoints,
    Fields,
    HistoryCSV,
    HistoryPlot,
    LoadSteps,
    WholeFunction,
    restart_key,
    run_loading,
)
from h3d_fenicsx.fem.mesh import BOTTOM, LATERAL, TOP, read_specimen
from h3d_fenicsx.fem.operator import MaterialOperator, mandel_strain
from h3d_fenicsx.fem.run_control import RunInterrupted
from h3d_fenicsx.fem.solver import LoadStepper, StepFailure, StepSolver, Timers
from h3d_fenicsx.law.material import Material

__all__ = ["SOLVE_TIMERS", "RunInterrupted", "TriaxialSettings", "TriaxialSpecimen",
           "run_triaxial"]


@dataclasses.dataclass
class TriaxialSettings:
    """Options of the FE triaxial test (SI units; strains as fractions).

    Attributes:
        mesh: The specimen mesh (``.msh``, see :mod:`h3d_fenicsx.fem.mesh`).
        confining_pressure: p0 (Pa), > 0.
        final_axial_strain: Axial strain at the end (fraction), in (0, 0.5].
        axial_step: First axial strain increment.
        min_axial_step: Smallest increment before the run is declared failed.
        max_axial_step: Largest increment.
        isotropic_steps: Load steps of the FE isotropic stage.
        degree: Polynomial degree of the displacement.
        quadrature_degree: Degree of the quadrature of the stress.
        platens: ``"smooth"`` or ``"rough"``.
        write_every: Write fields every N axial steps (0: only at the end).
        output: Results folder.
        step_growth: Factor on the increment after an easy step (1: fixed
            increments, as the material-point comparison needs), at most
            ``max_axial_step``.
        rtol: Relative residual tolerance of Newton.
        atol: Absolute residual tolerance, relative to p0 times the lateral area.
    """

    mesh: Path
    confining_pressure: float = 200e3
    final_axial_strain: float = 0.25
    axial_step: float = 1e-3
    min_axial_step: float = 1e-6
    max_axial_step: float | None = None
    isotropic_steps: int = 1
    degree: int = 2
    quadrature_degree: int = 2
    platens: str = "smooth"
    write_every: int = 10
    output: Path = Path("results")
    step_growth: float = 1.5
    rtol: float = 1e-9
    atol: float = 1e-10

    def validate(self) -> None:
        """Raise ValueError naming any value out of range (before any work)."""
        self.load_steps()
        checks = [
            (self.confining_pressure > 0 and math.isfinite(self.confining_pressure),
             f"confining pressure p0 = {self.confining_pressure!r} Pa must be > 0"),
            (self.degree in (1, 2, 3), f"degree = {self.degree} must be 1, 2 or 3"),
            (self.quadrature_degree >= 1,
             f"quadrature degree = {self.quadrature_degree} must be >= 1"),
            (self.isotropic_steps >= 1, f"isotropic steps = {self.isotropic_steps} must be >= 1"),
            (self.platens in ("smooth", "rough"),
             f"platens = {self.platens!r} must be 'smooth' or 'rough'"),
            (self.write_every >= 0, f"write_every = {self.write_every} must be >= 0"),
        ]
        for ok, message in checks:
            if not ok:
                raise ValueError(message)
        if not Path(self.mesh).is_file():
            raise FileNotFoundError(
                f"mesh file {str(self.mesh)!r} does not exist; generate one with "
                f"'python -m h3d_fenicsx.fem.mesh {self.mesh}' or use one of meshes/*.msh"
            )

    def load_steps(self) -> LoadSteps:
        """The stepping of the axial strain (validated)."""
        return LoadSteps(final=self.final_axial_strain, first=self.axial_step,
                         minimum=self.min_axial_step, maximum=self.max_axial_step,
                         growth=self.step_growth, what="axial strain", parameter="eps_a")


#: The specimen's history columns (:func:`~h3d_fenicsx.fem.loading.run_loading` adds the
#: step's bookkeeping and the averages of the law's quantities).
COLUMNS = ("eps_a", "q", "p", "eps_v", "q_avg", "p_avg", "sigma_r_avg")


class TriaxialSpecimen:
    """The FE model of the specimen: mesh, spaces, operator, solvers, measures.

    Args:
        comm: MPI communicator.
        settings: Validated settings.
        material: The constitutive law at every quadrature point.
    """

    def __init__(self, comm, settings: TriaxialSettings, material: Material):
        settings.validate()
        self.comm = comm
        self.settings = settings
        self.material = material
        self.mesh, self.facet_tags, self.height, self.radius = read_specimen(settings.mesh, comm)
        msh = self.mesh
        self.V = fem.functionspace(msh, ("Lagrange", settings.degree, (3,)))
        self.u = fem.Function(self.V, name="displacement")
        self.du = fem.Function(self.V, name="displacement_increment")
        self.operator = MaterialOperator(msh, material, self.du, settings.quadrature_degree)
        self.timers = Timers()
        #: Counts of the work done (constitutive updates, linear solves, state copies).
        self.counters = self.operator.counters

        self.pressure = fem.Constant(msh, 0.0)
        self.top_increment = fem.Constant(msh, 0.0)
        ds = ufl.Measure("ds", domain=msh, subdomain_data=self.facet_tags)
        n = ufl.FacetNormal(msh)

        def external(v):
            return -self.pressure * ufl.inner(n, v) * (ds(TOP) + ds(LATERAL))

        bcs_iso, bcs_axial, top_z = self._boundary_conditions()
        self.top_z_dofs = top_z
        # Forces of order p0 on the faces: the tolerance follows the load.
        force_scale = settings.confining_pressure * 2 * math.pi * self.radius * self.height
        common = dict(force_scale=force_scale, rtol=settings.rtol, atol=settings.atol,
                      timers=self.timers)
        self.iso_solver = StepSolver(self.operator, self.du, external, bcs_iso,
                                     prefix="h3d_iso_", **common)
        self.axial_solver = StepSolver(self.operator, self.du, external, bcs_axial,
                                       prefix="h3d_axial_", **common)

        # Measures of the response (assembled from the committed stress).
        dx = self.operator.dx
        sig = self.operator.stress_function
        self.v_reaction = fem.Function(self.V)
        self.v_reaction.x.array[top_z] = 1.0
        self._reaction_form = fem.form(ufl.inner(sig, mandel_strain(self.v_reaction)) * dx)
        self._stress_forms = [fem.form(sig[i] * dx) for i in range(3)]
        self._trace_form = fem.form(ufl.div(self.u) * dx)
        self.volume = self._assemble(fem.form(1.0 * dx))
        # Reference area of the discrete specimen (a prism): small strain.
        self.area = self.volume / self.height

    # -- set-up -------------------------------------------------------------------
    def _boundary_conditions(self):
        msh, tags, V = self.mesh, self.facet_tags, self.V
        fdim = msh.topology.dim - 1
        zero = fem.Constant(msh, 0.0)
        msh.topology.create_connectivity(fdim, msh.topology.dim)
        msh.topology.create_connectivity(0, msh.topology.dim)

        def face_dofs(tag, component):
            return fem.locate_dofs_topological(V.sub(component), fdim, tags.find(tag))

        def point_dofs(x0, component):
            tol = 1e-6 * self.height
            verts = dmesh.locate_entities(
                msh, 0, lambda x: np.linalg.norm(x - np.reshape(x0, (3, 1)), axis=0) < tol
            )
            found = self.comm.allreduce(len(verts), op=MPI.SUM)
            if found == 0:
                raise ValueError(f"the mesh has no vertex at {x0} (needed for the constraints)")
            return fem.locate_dofs_topological(V.sub(component), 0, verts)

        bottom_z = fem.dirichletbc(zero, face_dofs(BOTTOM, 2), V.sub(2))
        top_z_dofs = face_dofs(TOP, 2)
        top_z = fem.dirichletbc(self.top_increment, top_z_dofs, V.sub(2))
        R = self.radius
        # u_z on the end faces already removes the z translation and the
        # rotations about x and y; these three remove the x, y translations and
        # the rotation about z. Any homogeneous strain (shears included, which
        # an anisotropic orientation set produces) stays admissible: a point
        # constraint at the top centre would forbid the simple shear u_x ~ z.
        rigid = [
            fem.dirichletbc(zero, point_dofs((0, 0, 0), 0), V.sub(0)),
            fem.dirichletbc(zero, point_dofs((0, 0, 0), 1), V.sub(1)),
            fem.dirichletbc(zero, point_dofs((R, 0, 0), 1), V.sub(1)),
        ]
        iso = [bottom_z, *rigid]
        if self.settings.platens == "smooth":
            axial = [bottom_z, top_z, *rigid]
        else:
            grip = [fem.dirichletbc(zero, face_dofs(face, c), V.sub(c))
                    for face in (BOTTOM, TOP) for c in (0, 1)]
            axial = [bottom_z, top_z, *grip]
        return iso, axial, top_z_dofs

    def _assemble(self, form) -> float:
        return self.comm.allreduce(fem.assemble_scalar(form), op=MPI.SUM)

    # -- measures -------------------------------------------------------------------
    def response(self) -> dict[str, float]:
        """Axial force, average stresses and volumetric strain of the committed state.

        Signs: tension positive here (the FE convention); the caller converts.
        """
        reaction = self._assemble(self._reaction_form)
        avg = [self._assemble(f) / self.volume for f in self._stress_forms]
        trace = self._assemble(self._trace_form) / self.volume
        top_uz = self._top_uz()
        return {"reaction_z": reaction, "s_xx": avg[0], "s_yy": avg[1], "s_zz": avg[2],
                "trace_eps": trace, "top_uz": top_uz}

    def _top_uz(self) -> float:
        local = self.u.x.array[self.top_z_dofs]
        value = float(local[0]) if len(local) else -np.inf
        return self.comm.allreduce(value, op=MPI.MAX)

    def quantity_averages(self) -> dict[str, float]:
        """Specimen averages (quadrature-weighted) of the material's per-point quantities."""
        op = self.operator
        q = op.quantities()
        n_owned = op.n_owned_points
        out = {}
        weights = self.point_volumes
        total = self.comm.allreduce(weights.sum(), op=MPI.SUM)
        for name, values in q.items():
            local = float((values[:n_owned] * weights).sum())
            out[name] = self.comm.allreduce(local, op=MPI.SUM) / total
        return out

    @functools.cached_property
    def point_volumes(self) -> np.ndarray:
        """Quadrature weight times Jacobian of each owned point: its share of the volume."""
        v = ufl.TestFunction(self.operator.scalar_space)
        vec = fem.assemble_vector(fem.form(v * self.operator.dx))
        return vec.array[: self.operator.n_owned_points].copy()

    # -- the run (:class:`~h3d_fenicsx.fem.loading.Specimen`) ---------------------------
    columns = COLUMNS

    @property
    def solver(self) -> StepSolver:
        """The solver of the axial stage."""
        return self.axial_solver

    @property
    def unknowns(self) -> fem.Function:
        return self.u

    def displacement(self) -> fem.Function:
        return self.u

    def checkpoint_parts(self, predictor: bool) -> WholeFunction:
        return WholeFunction(self.V, "predictor" if predictor else "displacement")

    def row(self, ref: dict) -> dict[str, float]:
        """The history columns (compression positive) relative to the start of axial
        loading ``ref``: ``q`` from the platen reaction, ``q_avg`` from the volume average."""
        r = self.response()
        p0 = self.settings.confining_pressure
        sigma_a = -r["reaction_z"] / self.area
        sigma_r_avg = -(r["s_xx"] + r["s_yy"]) / 2
        sigma_a_avg = -r["s_zz"]
        return {"eps_a": -(r["top_uz"] - ref["top_uz"]) / self.height, "q": sigma_a - p0,
                "p": (sigma_a + 2 * p0) / 3, "eps_v": -(r["trace_eps"] - ref["trace_eps"]),
                "q_avg": sigma_a_avg - sigma_r_avg,
                "p_avg": (sigma_a_avg + 2 * sigma_r_avg) / 3, "sigma_r_avg": sigma_r_avg}

    def progress(self, row: dict) -> str:
        return (f"eps_a {100 * row['eps_a']:7.3f} %  q {row['q'] / 1e3:9.3f} kPa  eps_v "
                f"{100 * row['eps_v']:7.3f} %")


#: Settings that a continued run must share with the checkpoint (the others, such as
#: the final strain, the output cadence and the checkpoint cadence, may change).
_RESTART_SETTINGS = ("confining_pressure", "axial_step", "min_axial_step", "max_axial_step",
                     "isotropic_steps", "degree", "quadrature_degree", "platens", "step_growth",
                     "rtol", "atol")


def run_triaxial(
    comm,
    settings: TriaxialSettings,
    material: Material,
    initial_state: np.ndarray | None = None,
    log=None,
    write_fields: bool = True,
    metadata: dict | None = None,
    restart: Path | None = None,
    checkpoint_every: int | None = None,
    checkpoint_wall_s: float = 600.0,
    interrupt_at_step: int | None = None,
):
    """Run the drained triaxial test and write its results into ``settings.output``.

    ``history.csv``, ``history.png``, ``fields.xdmf`` (if ``write_fields``), ``run.json``,
    a copy of the mesh and ``checkpoint/`` (:func:`~h3d_fenicsx.fem.loading.run_loading`).

    Args:
        comm: MPI communicator.
        settings: The test settings (validated here, before the mesh is read).
        material: The law.
        initial_state: A state ``[1, m]`` equilibrated with ``p0`` (e.g. from a
            material-point isotropic compression), copied to every point; the FE
            isotropic stage is then skipped. ``None``: the FE isotropic stage applies
            ``p0`` in ``isotropic_steps`` steps.
        log: Progress printer (rank 0), default: silent.
        write_fields: Write XDMF fields.
        metadata: Extra sections for ``run.json``.
        restart: A results folder whose newest checkpoint the run continues from
            (:mod:`h3d_fenicsx.fem.checkpoint`); ``initial_state`` is then not used.
        checkpoint_every, checkpoint_wall_s, interrupt_at_step: See
            :class:`~h3d_fenicsx.fem.loading.Checkpoints` (``every``, ``wall_s``).

    Returns:
        ``(history, specimen, stepper)``; ``history`` maps column names to arrays.

    Raises:
        StepFailure: The run collapsed; the outputs so far are written.
        RunInterrupted: SIGINT/SIGTERM/SIGUSR1 (or the hook): stopped at a committed step.
        CheckpointError: ``restart`` holds no usable checkpoint for this run.
    """
    from h3d_fenicsx.fem.output import file_sha256

    settings.validate()
    out = Path(settings.output)
    key = restart_key(settings, _RESTART_SETTINGS, material, comm,
                      mesh_sha256=file_sha256(settings.mesh))
    checkpoints = Checkpoints(out, restart, checkpoint_every, checkpoint_wall_s, key,
                              interrupt_at_step)
    meta = checkpoints.open(comm)  # checked before the mesh is read
    if comm.rank == 0:
        out.mkdir(parents=True, exist_ok=True)
    comm.barrier()
    t_start = time.perf_counter()
    spec = TriaxialSpecimen(comm, settings, material)
    _write_run_files(spec, key["mesh_sha256"], dict(metadata or {}, **(
        {"restarted_from": {"folder": str(restart), "step": meta["step"]}} if meta else {})),
        log)
    p0 = settings.confining_pressure
    spec.pressure.value = p0

    def set_axial(t_a, t_b):
        spec.top_increment.value = -(t_b - t_a) * spec.height
        spec.pressure.value = p0

    observers = [HistoryCSV(out / "history.csv"),
                 *([Fields(out, settings.write_every)] if write_fields else []),
                 HistoryPlot(out / "history.png", f"drained triaxial, p0 = {p0 / 1e3:g} kPa")]
    run = run_loading(spec, set_axial, settings.load_steps(), checkpoints, observers,
                      start=lambda: _isotropic_stage(spec, settings, initial_state, log),
                      log=log, started=t_start)
    return run.history, spec, run.stepper


def _write_run_files(spec: TriaxialSpecimen, mesh_sha256: str, extra: dict, log) -> None:
    """Log the size of the model; write ``run.json`` and a copy of the mesh used."""
    from h3d_fenicsx.fem.output import write_metadata

    comm, settings = spec.comm, spec.settings
    out = Path(settings.output)
    n_cells = spec.mesh.topology.index_map(3).size_global
    if log is not None:
        log(f"mesh {settings.mesh}: {n_cells} cells, "
            f"{spec.V.dofmap.index_map.size_global * 3} dofs, "
            f"{comm.allreduce(spec.operator.n_owned_points)} quadrature points, "
            f"{comm.size} rank(s)")
    mesh_copy = out / Path(settings.mesh).name
    if comm.rank == 0 and mesh_copy.resolve() != Path(settings.mesh).resolve():
        shutil.copyfile(settings.mesh, mesh_copy)  # the mesh used, beside the results
    write_metadata(out / "run.json", comm, settings=dataclasses.asdict(settings),
                   material=spec.material.describe(), mesh_sha256=mesh_sha256,
                   cells=n_cells, **extra)


def _isotropic_stage(spec: TriaxialSpecimen, settings: TriaxialSettings,
                     initial_state: np.ndarray | None, log) -> dict:
    """Stage 1: the confining pressure, applied or checked; returns the reference response."""
    op = spec.operator
    p0 = settings.confining_pressure
    spec.pressure.value = p0
    if initial_state is not None:
        op.set_state(np.broadcast_to(initial_state, op.state0.shape))
        iso_result = spec.iso_solver.solve()  # equilibrium check of the preloaded state
        if not iso_result.converged:
            raise StepFailure(f"the preloaded isotropic state is not in equilibrium: "
                              f"{iso_result.describe()}")
        spec.u.x.array[:] += spec.du.x.array
        op.advance()
        spec.du.x.array[:] = 0.0
    else:
        def set_iso(t_a, t_b):
            spec.pressure.value = p0 * t_b

        stepper = LoadStepper(spec.iso_solver, spec.u, set_iso, dt=1.0 / settings.isotropic_steps,
                              dt_min=1e-4, log=log)
        spec.pressure.value = 0.0
        stepper.run(0.0, 1.0)
        spec.pressure.value = p0
    ref = spec.response()
    if log is not None:
        mean = -(ref["s_xx"] + ref["s_yy"] + ref["s_zz"]) / 3
        log(f"isotropic stage done: mean stress {mean:.6g} Pa (target {p0:.6g} Pa)")
    return ref
