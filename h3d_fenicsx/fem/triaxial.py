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
import json
import math
import shutil
import time
from pathlib import Path

import numpy as np
import ufl
from dolfinx import fem
from dolfinx import mesh as dmesh
from mpi4py import MPI

from h3d_fenicsx.fem.mesh import BOTTOM, LATERAL, TOP, read_specimen
from h3d_fenicsx.fem.operator import MaterialOperator, mandel_strain
from h3d_fenicsx.fem.run_control import (
    RunInterrupted,
    StopNow,
    StopRequest,
    checkpoint_or_stop,
    stop_hint,
)
from h3d_fenicsx.fem.solver import (
    LoadStepper,
    StepFailure,
    StepSolver,
    Timers,
    load_step_checks,
)
from h3d_fenicsx.law.material import Material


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
        checks = [
            *load_step_checks(self),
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


#: The timers of the solves (:class:`~h3d_fenicsx.fem.solver.StepSolver`): constitutive
#: updates, assembly, and the linear solves with what else SNES does.
SOLVE_TIMERS = ("constitutive", "assembly", "linear solve and other")

HISTORY_COLUMNS = [
    "step", "eps_a", "q", "p", "eps_v", "q_avg", "p_avg", "sigma_r_avg",
    "newton_iterations", "d_eps_a", "attempts", "event_rounds", "events",
    "reequilibration_cuts", "wall_s",
]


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


#: Settings that a continued run must share with the checkpoint (the others, such as
#: the final strain, the output cadence and the checkpoint cadence, may change).
_RESTART_SETTINGS = ("confining_pressure", "axial_step", "min_axial_step", "max_axial_step",
                     "isotropic_steps", "degree", "quadrature_degree", "platens", "step_growth",
                     "rtol", "atol")


def _restart_key(settings: TriaxialSettings, material: Material, comm) -> dict:
    return {
        "settings": {k: getattr(settings, k) for k in _RESTART_SETTINGS},
        "material": json.loads(json.dumps(material.describe(), default=str)),
        "state_layout": material.state_layout,
        "n_ranks": comm.size,
        "mesh_sha256": None,  # filled once the mesh file is known to exist
    }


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
    """Run the drained triaxial test and write its results.

    Args:
        comm: MPI communicator.
        settings: The test settings (validated here, before the mesh is read).
        material: The law.
        initial_state: A state ``[1, m]`` equilibrated with ``p0`` (e.g. from
            a material-point isotropic compression); it is copied to every
            point and the FE isotropic stage is skipped. ``None``: the FE
            isotropic stage applies ``p0`` in ``isotropic_steps`` steps.
        log: Progress printer (rank 0), default: silent.
        write_fields: Write XDMF fields.
        metadata: Extra sections for ``run.json``.
        restart: A results folder whose newest checkpoint the run continues from
            (:mod:`h3d_fenicsx.fem.checkpoint`); ``initial_state`` is then not used.
        checkpoint_every: Write a checkpoint every N committed steps; None: every
            ``checkpoint_wall_s`` seconds of wall time. One is always written at the end
            (also after a failure or an interruption).
        checkpoint_wall_s: See ``checkpoint_every``.
        interrupt_at_step: Test hook: behave as if SIGTERM arrived during this step.

    Returns:
        ``(history, specimen, stepper)``; ``history`` maps column names to arrays.

    Raises:
        StepFailure: The run collapsed; the outputs so far are written.
        RunInterrupted: SIGINT/SIGTERM/SIGUSR1 (or the hook): stopped with a checkpoint
            of the last committed step (:class:`~h3d_fenicsx.fem.run_control.StopRequest`).
        CheckpointError: ``restart`` holds no usable checkpoint for this run.
    """
    with StopRequest(comm) as stop:
        return _run_triaxial(comm, settings, material, initial_state, log, write_fields,
                             metadata, restart, checkpoint_every, checkpoint_wall_s,
                             interrupt_at_step, stop)


def _run_triaxial(comm, settings, material, initial_state, log, write_fields, metadata,
                  restart, checkpoint_every, checkpoint_wall_s, interrupt_at_step,
                  stop: StopRequest):
    from h3d_fenicsx.fem import checkpoint as ckpt
    from h3d_fenicsx.fem.output import (
        FieldWriter,
        HistoryWriter,
        file_sha256,
        plot_history,
        write_metadata,
    )

    log = log or (lambda *a, **k: None)
    settings.validate()
    out = Path(settings.output)
    key = _restart_key(settings, material, comm)
    key["mesh_sha256"] = file_sha256(settings.mesh)
    meta = None
    if restart is not None:  # checked before the mesh is read
        folder, meta = ckpt.open_checkpoint(restart, comm, key)
    if comm.rank == 0:
        out.mkdir(parents=True, exist_ok=True)
    comm.barrier()
    t_start = time.perf_counter()
    spec = TriaxialSpecimen(comm, settings, material)
    stop.arm()  # the mesh was read with gmsh, which resets SIGINT
    op = spec.operator
    p0 = settings.confining_pressure
    n_cells = spec.mesh.topology.index_map(3).size_global
    log(f"mesh {settings.mesh}: {n_cells} cells, {spec.V.dofmap.index_map.size_global * 3} dofs, "
        f"{comm.allreduce(op.n_owned_points)} quadrature points, {comm.size} rank(s)")
    partition = ckpt.partition_fingerprint(spec.mesh)
    mesh_copy = out / Path(settings.mesh).name
    if comm.rank == 0 and mesh_copy.resolve() != Path(settings.mesh).resolve():
        shutil.copyfile(settings.mesh, mesh_copy)  # the mesh used, beside the results
    extra = dict(metadata or {})
    if meta is not None:
        extra["restarted_from"] = {"folder": str(restart), "step": meta["step"]}
    write_metadata(out / "run.json", comm, settings=dataclasses.asdict(settings),
                   material=material.describe(), mesh_sha256=key["mesh_sha256"],
                   cells=n_cells, **extra)

    columns = HISTORY_COLUMNS + [f"avg_{k}" for k in material.quantity_names]
    spec.pressure.value = p0
    predictor = fem.Function(spec.V, name="predictor")

    def set_axial(t_a, t_b):
        spec.top_increment.value = -(t_b - t_a) * spec.height
        spec.pressure.value = p0

    stepper = LoadStepper(spec.axial_solver, spec.u, set_axial, dt=settings.axial_step,
                          dt_min=settings.min_axial_step,
                          dt_max=settings.max_axial_step or settings.axial_step,
                          grow=settings.step_growth, log=log)
    stepper.set_poll(stop.poll)
    if meta is None:
        ref = _isotropic_stage(spec, settings, initial_state, log)
        t0, first, rows, wall0 = 0.0, 1, [], 0.0
    else:
        ckpt.check_compatible(meta, {"partition": partition})
        has_pred = bool(meta.get("predictor_dt"))
        functions = {"displacement": spec.u} | ({"predictor": predictor} if has_pred else {})
        ckpt.read_checkpoint(folder, comm, spec.mesh, functions, op)
        if has_pred:
            stepper.problem.previous = (predictor.x.array.copy(), meta["predictor_dt"])
        ref, t0, first = meta["ref"], meta["t"], meta["step"] + 1
        rows, wall0 = meta["history"], meta["history"][-1]["wall_s"]
        stepper.dt, stepper.n_failures = meta["next_dt"], meta["n_failures"]
        log(f"continuing from the checkpoint of step {meta['step']} in {folder} "
            f"(axial strain {100 * rows[-1]['eps_a']:.4g} %)")
    history = HistoryWriter(out / "history.csv", columns, comm, rows=rows)
    # A continued run writes its fields into a file of its own (the file of a run that
    # was killed may be left unreadable for appending): fields_restart1.xdmf, ...
    name = "fields.xdmf"
    if meta is not None:
        n = 1
        while comm.bcast((out / f"fields_restart{n}.xdmf").exists() if comm.rank == 0
                         else None, root=0):
            n += 1
        name = f"fields_restart{n}.xdmf"
    fields = FieldWriter(out / name, op, spec.u) if write_fields else None
    if fields is not None:
        fields.write(0.0 if meta is None else rows[-1]["eps_a"])

    def record(step) -> dict:
        r = spec.response()
        eps_a = -(r["top_uz"] - ref["top_uz"]) / spec.height
        sigma_a = -r["reaction_z"] / spec.area
        q = sigma_a - p0
        sigma_r_avg = -(r["s_xx"] + r["s_yy"]) / 2
        sigma_a_avg = -r["s_zz"]
        row = {
            "step": step.index if step else 0, "eps_a": eps_a, "q": q,
            "p": (sigma_a + 2 * p0) / 3, "eps_v": -(r["trace_eps"] - ref["trace_eps"]),
            "q_avg": sigma_a_avg - sigma_r_avg, "p_avg": (sigma_a_avg + 2 * sigma_r_avg) / 3,
            "sigma_r_avg": sigma_r_avg,
            "newton_iterations": step.iterations if step else 0,
            "d_eps_a": step.dt if step else 0.0, "attempts": step.attempts if step else 0,
            "event_rounds": step.event_rounds if step else 0, "events": step.events if step else 0,
            "reequilibration_cuts": step.reequilibration_cuts if step else 0,
            "wall_s": wall0 + time.perf_counter() - t_start,
        }
        for k, v in spec.quantity_averages().items():
            row[f"avg_{k}"] = v
        return row

    if meta is None:
        history.append(record(None))
    final = settings.final_axial_strain
    # A fresh run stopped before its first step still writes a checkpoint (of step 0).
    last = {"t": t0, "step": first - 1, "saved_step": first - 1 if meta else -1,
            "saved_wall": time.perf_counter()}

    def save_checkpoint() -> Path:
        t_ck = time.perf_counter()
        counted = spec.timers.get("checkpoint", 0.0)
        prev = stepper.problem.previous
        if prev is not None:
            predictor.x.array[:] = prev[0]
        data = dict(key, partition=partition, t=last["t"], step=last["step"],
                    next_dt=stepper.next_dt,
                    n_failures=stepper.n_failures, predictor_dt=prev[1] if prev else None,
                    ref=ref, history=history.rows)
        functions = {"displacement": spec.u} | ({"predictor": predictor} if prev else {})
        path, size = ckpt.write_checkpoint(out, comm, spec.mesh, functions, op, data)
        last["saved_step"], last["saved_wall"] = last["step"], time.perf_counter()
        spec.timers["checkpoint"] = counted + time.perf_counter() - t_ck
        log(f"checkpoint of step {last['step']} written to {path} ({size / 2**20:.1f} MiB, "
            f"{time.perf_counter() - t_ck:.1f} s)")
        return path

    def on_step(step):
        t_out = time.perf_counter()
        row = record(step)
        history.append(row)
        last["t"], last["step"] = step.t, step.index
        elapsed = time.perf_counter() - t_start
        done = row["eps_a"] - rows[-1]["eps_a"] if rows else row["eps_a"]
        eta = elapsed / max(done, 1e-12) * (final - row["eps_a"])
        log(f"step {step.index:4d}  eps_a {100 * row['eps_a']:7.3f} %  q {row['q'] / 1e3:9.3f} kPa"
            f"  eps_v {100 * row['eps_v']:7.3f} %  newton {step.iterations:2d}"
            f"  d_eps_a {step.dt:.2e}  events {step.events:4d}  wall {elapsed:7.1f} s"
            f"  eta {eta:6.0f} s")
        if fields is not None and settings.write_every and step.index % settings.write_every == 0:
            fields.write(row["eps_a"])
        spec.timers.add("output", time.perf_counter() - t_out)
        checkpoint_or_stop(comm, stop, step.index, save_checkpoint, every=checkpoint_every,
                           wall_s=checkpoint_wall_s,
                           since_saved_s=time.perf_counter() - last["saved_wall"],
                           interrupt_at_step=interrupt_at_step)

    failure = None
    # Setup without the solves of the isotropic stage (counted in their own timers).
    solving = sum(spec.timers.get(k, 0.0) for k in SOLVE_TIMERS)
    spec.timers.add("setup", time.perf_counter() - t_start - solving)
    log(stop_hint())
    t_run = time.perf_counter()
    try:
        stepper.run(t0, final, on_step=on_step, first_index=first)
    except (StepFailure, RunInterrupted, StopNow) as exc:
        failure = exc
    finally:
        spec.timers.add("load stepping", time.perf_counter() - t_run)
        t_out = time.perf_counter()
        if fields is not None:
            fields.write_final(history.rows[-1]["eps_a"])
            fields.close()
        cols = {c: history.column(c) for c in ("eps_a", "q", "p", "eps_v", "avg_void_ratio")
                if c in history.columns}
        if comm.rank == 0 and len(cols["eps_a"]) > 1:
            plot_history(out / "history.png", cols,
                         title=f"drained triaxial, p0 = {p0 / 1e3:g} kPa")
        spec.timers.add("output", time.perf_counter() - t_out)
    if not isinstance(failure, RunInterrupted) and last["saved_step"] != last["step"]:
        save_checkpoint()  # the end of the run (or its last committed step)
    why, where = (failure.why, f" (step {last['step'] + 1} abandoned)") \
        if isinstance(failure, StopNow) else (None, "")
    if failure is None:  # a signal after the last step: the outputs are complete
        why, where = stop.asked(), " (the last step)"
    if why is not None:
        failure = RunInterrupted(f"stopped after step {last['step']} on {why}{where}",
                                 Path(out) / ckpt.NAME, last["step"])
    if failure is not None:
        raise failure
    return {c: history.column(c) for c in columns}, spec, stepper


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
    log(f"isotropic stage done: mean stress {-(ref['s_xx'] + ref['s_yy'] + ref['s_zz']) / 3:.6g} Pa"
        f" (target {p0:.6g} Pa)")
    return ref
