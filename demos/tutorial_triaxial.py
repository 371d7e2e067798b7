# ---
# jupyter:
#   jupytext:
#     formats: py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # A drained triaxial test, built step by step
#
# This script builds by hand what `demos/triaxial.py` gets from
# `h3d_fenicsx.fem.triaxial`: a cylindrical specimen, the 3D-H law at its
# quadrature points as an external operator, a Newton solver of each load step,
# the boundary conditions and the load, the adaptive load stepper with the
# buckling event loop, and a loop that records the deviator stress `q` and the
# volumetric strain `eps_v`. It is a literate script in the jupytext "percent"
# format: run it as a script, or open it as a notebook with jupytext.
#
# ```bash
# python demos/tutorial_triaxial.py                        # 3D-H, 84 cells, to 5 %
# mpirun -n 2 python demos/tutorial_triaxial.py --final-strain 2
# python demos/tutorial_triaxial.py --material elastic     # the exact reference
# ```
#
# Signs: the FE side is tension positive; the recorded `q`, `p`, `eps_v` follow soil
# mechanics (compression positive).

# %%
import argparse
import sys
from pathlib import Path

import numpy as np
import ufl
from dolfinx import fem
from dolfinx import mesh as dmesh
from mpi4py import MPI

from h3d_fenicsx.fem.mesh import BOTTOM, LATERAL, TOP, read_specimen
from h3d_fenicsx.fem.operator import MaterialOperator, mandel_strain
from h3d_fenicsx.fem.solver import LoadStepper, StepSolver
from h3d_fenicsx.law.elastic import LinearElastic
from h3d_fenicsx.law.h3d import H3DMaterial
from h3d_fenicsx.law.parameters import default_parameters
from h3d_fenicsx.point.laboratory import isotropic_compression

# %% [markdown]
# ## Options
#
# The defaults are short (the coarse mesh, a coarse orientation set, 5 % axial
# strain: seconds); in a notebook the defaults are used.

# %%
# The project's meshes/ folder (a notebook runs in demos/, where __file__ is not set).
HERE = Path(__file__).resolve().parent if "__file__" in globals() else Path.cwd()
MESHES = HERE.parent / "meshes"
parser = argparse.ArgumentParser(description="A drained triaxial test, built step by step.")
parser.add_argument("--material", choices=["h3d", "elastic"], default="h3d")
parser.add_argument("--orientations", default="turned:12x12x12+sym",
                    help="orientation set of the 3D-H law")
parser.add_argument("--young", type=float, default=40e6, help="elastic law: E (Pa)")
parser.add_argument("--poisson", type=float, default=0.25, help="elastic law: nu")
parser.add_argument("--mesh", type=Path, default=MESHES / "cylinder_n2.msh")
parser.add_argument("--p0", type=float, default=200e3, help="confining pressure (Pa)")
parser.add_argument("--step", type=float, default=1e-3, help="axial strain increment")
parser.add_argument("--final-strain", type=float, default=0.05, help="final axial strain")
parser.add_argument("--output", type=Path, default=None, help="write the history as CSV")
in_notebook = "ipykernel" in sys.modules
args = parser.parse_args([] if in_notebook else None)
# A bad value stops here (exit status 2, one line naming it), before any work.
if not args.p0 > 0:
    parser.error(f"--p0 {args.p0} Pa is not allowed: it must be > 0")
if not 0 < args.step <= args.final_strain <= 0.5:
    parser.error(f"--step {args.step} and --final-strain {args.final_strain} are not allowed: "
                 "0 < step <= final strain <= 0.5")
if not args.mesh.is_file():
    parser.error(f"--mesh {str(args.mesh)!r} does not exist (see meshes/*.msh)")
comm = MPI.COMM_WORLD
p0 = args.p0

# %% [markdown]
# ## The mesh and the function space
#
# `meshes/cylinder_nK.msh` is a cylinder (diameter 50 mm, height 100 mm) of layers of
# tetrahedra with the facet tags bottom, top and lateral. The unknown of each load
# step is the displacement increment `du`; `u` is the committed displacement.

# %%
msh, facet_tags, height, radius = read_specimen(args.mesh, comm)
V = fem.functionspace(msh, ("Lagrange", 1, (3,)))
u = fem.Function(V, name="displacement")
du = fem.Function(V, name="displacement_increment")

# %% [markdown]
# ## The law as an external operator
#
# Any `h3d_fenicsx.law.material.Material` (batched over points, Mandel vectors) goes
# in. The 3D-H point starts stress-free at the opening angle of its void ratio e0
# (eq. 20) and is compressed isotropically to p0 *at the material point* (paper
# section 4.2), by the same driver that runs laboratory tests; that state is copied
# to every quadrature point. `MaterialOperator` is a `FEMExternalOperator`
# `sigma(deps)` in a quadrature space (one point per cell for P1): its operand is
# the Mandel strain of `du`, its derivative the consistent tangent, both from one
# call of `material.update` per Newton iterate.

# %%
try:
    if args.material == "h3d":
        params = default_parameters().with_overrides(orientations=args.orientations, substeps=1)
        material = H3DMaterial(params)
    else:
        material = LinearElastic(args.young, args.poisson)
except ValueError as exc:  # a parameter out of range, an unknown orientation set
    parser.error(str(exc))
preload = isotropic_compression(material, p0, n_steps=20)
op = MaterialOperator(msh, material, du, quadrature_degree=1)
op.set_state(np.broadcast_to(preload.state, op.state0.shape))
n_points = comm.allreduce(op.n_owned_points)

# %% [markdown]
# ## The residual and the Jacobian
#
# The residual of a step is `F(du; v) = int sigma(eps(du)) : eps(v) dx - external(v)`,
# with the confining pressure as a traction `-p0 n` on the top and lateral faces.
# `StepSolver` takes the two works, forms the Jacobian by `ufl.derivative`, replaces
# the external operator by its quadrature functions (`op.replace_in`) and sets up a
# SNES Newton solve with a direct LU (MUMPS) and checked convergence reasons.

# %%
pressure = fem.Constant(msh, p0)
top_increment = fem.Constant(msh, 0.0)
ds = ufl.Measure("ds", domain=msh, subdomain_data=facet_tags)
n = ufl.FacetNormal(msh)


def internal(v):
    return ufl.inner(op.sigma, mandel_strain(v)) * op.dx


def external(v):
    return -pressure * ufl.inner(n, v) * (ds(TOP) + ds(LATERAL))


# %% [markdown]
# ## Boundary conditions
#
# Smooth platens: the bottom is held in z, the top is displaced in z by the step's
# increment. Three point constraints remove the remaining rigid-body modes
# (`u_x = u_y = 0` at the centre of the bottom, `u_y = 0` at `(R, 0, 0)`); every
# homogeneous deformation satisfies them, so the specimen deforms homogeneously and
# must reproduce the material point.

# %%
fdim = msh.topology.dim - 1
msh.topology.create_connectivity(fdim, msh.topology.dim)
msh.topology.create_connectivity(0, msh.topology.dim)
zero = fem.Constant(msh, 0.0)


def face_dofs(tag, component):
    return fem.locate_dofs_topological(V.sub(component), fdim, facet_tags.find(tag))


def vertex_dofs(x0, component):
    at_x0 = dmesh.locate_entities(
        msh, 0, lambda x: np.linalg.norm(x - np.reshape(x0, (3, 1)), axis=0) < 1e-6 * height)
    return fem.locate_dofs_topological(V.sub(component), 0, at_x0)


top_z = face_dofs(TOP, 2)
bcs = [
    fem.dirichletbc(zero, face_dofs(BOTTOM, 2), V.sub(2)),
    fem.dirichletbc(top_increment, top_z, V.sub(2)),
    fem.dirichletbc(zero, vertex_dofs((0, 0, 0), 0), V.sub(0)),
    fem.dirichletbc(zero, vertex_dofs((0, 0, 0), 1), V.sub(1)),
    fem.dirichletbc(zero, vertex_dofs((radius, 0, 0), 1), V.sub(1)),
]
force_scale = p0 * 2 * np.pi * radius * height  # forces of order p0 on the faces
solver = StepSolver(op, du, external, bcs, force_scale=force_scale, internal=internal)

# %% [markdown]
# The preloaded state must be in equilibrium with p0 before the axial stage: one
# solve at zero top displacement, which Newton finds at once, then committed.

# %%
check = solver.solve()
assert check.converged, check.describe()
u.x.array[:] += du.x.array
op.advance()
du.x.array[:] = 0.0

# %% [markdown]
# ## What is measured
#
# The axial stress is the platen reaction over the reference area: the internal
# work of the committed stress on a field equal to 1 on the top's z-dofs. `eps_v`
# is the volume average of `div u`; the void ratio the volume average of the law's
# per-point quantity. All are measured from the end of the isotropic stage.

# %%
sig = op.stress_function
v_top = fem.Function(V)
v_top.x.array[top_z] = 1.0
reaction_form = fem.form(ufl.inner(sig, mandel_strain(v_top)) * op.dx)
trace_form = fem.form(ufl.div(u) * op.dx)
void_ratio = fem.Function(op.scalar_space)
void_form = fem.form(void_ratio * op.dx)


def integral(form):
    return comm.allreduce(fem.assemble_scalar(form), op=MPI.SUM)


volume = integral(fem.form(1.0 * op.dx))
area = volume / height
trace0 = integral(trace_form)


def measure():
    """q, p (Pa), eps_v and the mean void ratio of the committed state (soil signs)."""
    sigma_a = -integral(reaction_form) / area
    void_ratio.x.array[:] = op.quantities().get("void_ratio", 0.0)  # the elastic law has none
    return {"q": sigma_a - p0, "p": (sigma_a + 2 * p0) / 3,
            "eps_v": -(integral(trace_form) - trace0) / volume,
            "avg_void_ratio": integral(void_form) / volume}


# %% [markdown]
# ## The load and the load stepper
#
# The load parameter `t` is the axial strain. `set_load(t_a, t_b)` sets the step's
# top displacement increment and the loads at its end (the pressure stays p0: a
# drained test). `LoadStepper` solves each step from the previous increment
# (scaled), cuts the increment back when Newton fails, commits the buckling events
# flagged in a converged step and re-equilibrates at the same load (the event loop).
# `grow=1`: fixed increments, as the comparison with the material point needs.

# %%
def set_load(t_a, t_b):
    top_increment.value = -(t_b - t_a) * height
    pressure.value = p0


stepper = LoadStepper(solver, u, set_load, dt=args.step, dt_min=args.step / 64,
                      dt_max=args.step, grow=1.0)

# %% [markdown]
# ## The loop
#
# One load step per pass (cut back inside `run` if needed), then a row of the history.

# %%
history = {"eps_a": [0.0], **{k: [v] for k, v in measure().items()},
           "newton_iterations": [0], "events": [0]}
n_steps = int(round(args.final_strain / args.step))
t = 0.0
for k in range(1, n_steps + 1):
    steps = stepper.run(t, k * args.step, first_index=k)
    t = k * args.step
    row = {"eps_a": t, **measure(), "newton_iterations": sum(s.iterations for s in steps),
           "events": sum(s.events for s in steps)}
    for key, value in row.items():
        history[key].append(value)
    if comm.rank == 0:
        print(f"step {k:3d}  eps_a {100 * t:6.2f} %  q {row['q'] / 1e3:9.3f} kPa  "
              f"eps_v {100 * row['eps_v']:7.3f} %  newton {row['newton_iterations']}  "
              f"events {row['events']}", flush=True)
history = {key: np.array(values) for key, values in history.items()}

# %% [markdown]
# ## Output
#
# With `--output FILE`, the history as CSV (rank 0 writes it).

# %%
if args.output is not None and comm.rank == 0:
    args.output.parent.mkdir(parents=True, exist_ok=True)
    np.savetxt(args.output, np.column_stack(list(history.values())), delimiter=",",
               header=",".join(history), comments="")
