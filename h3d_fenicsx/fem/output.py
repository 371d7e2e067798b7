"""Results of a finite element run: CSV history, plots, XDMF fields, metadata.

Quadrature-space data cannot be written to XDMF directly, so per-point
quantities are written as DG0 cell averages (quadrature-weighted; exact
averages on affine tetrahedra).
"""

from __future__ import annotations

import csv
import hashlib
import json
import platform
from pathlib import Path

import basix
import numpy as np
from dolfinx import fem
from dolfinx.io import XDMFFile

import h3d_fenicsx
from h3d_fenicsx.cli import rank0_print  # noqa: F401  (kept importable from here)


def cell_averages(values: np.ndarray, points_per_cell: int, weights: np.ndarray) -> np.ndarray:
    """Quadrature-weighted cell averages of per-point ``values [n_points, ...]``."""
    v = values.reshape((-1, points_per_cell) + values.shape[1:])
    w = weights / weights.sum()
    return np.tensordot(w, v, axes=([0], [1]))


class HistoryWriter:
    """CSV history of a run, written by rank 0 and flushed after every row."""

    def __init__(self, path: Path, columns: list[str], comm, rows: list[dict] | None = None):
        """Start the file with its header and ``rows`` (those of a run being continued)."""
        self.path = Path(path)
        self.columns = columns
        self.comm = comm
        self.rows: list[dict] = list(rows or [])
        if comm.rank == 0:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            with self.path.open("w", newline="") as f:
                w = csv.writer(f)
                w.writerow(columns)
                for row in self.rows:
                    w.writerow([_fmt(row.get(c, "")) for c in columns])

    def append(self, row: dict) -> None:
        self.rows.append(row)
        if self.comm.rank == 0:
            with self.path.open("a", newline="") as f:
                csv.writer(f).writerow([_fmt(row.get(c, "")) for c in self.columns])

    def column(self, name: str) -> np.ndarray:
        return np.array([r[name] for r in self.rows], dtype=float)


def _fmt(x):
    return repr(float(x)) if isinstance(x, (float, np.floating)) else x


def read_history(path: str | Path) -> dict[str, np.ndarray]:
    """Read a CSV history written by :class:`HistoryWriter` as columns."""
    with Path(path).open() as f:
        rows = list(csv.DictReader(f))
    if not rows:
        return {}
    return {k: np.array([float(r[k]) for r in rows]) for k in rows[0]}


class FieldWriter:
    """XDMF fields: displacement (P1), stress and per-point quantities (DG0).

    Args:
        path: The ``.xdmf`` file (the data go into the ``.h5`` beside it).
        operator: The material operator whose committed state is written.
        u: Displacement.
    """

    def __init__(self, path: Path, operator, u: fem.Function):
        mesh = operator.mesh
        self.operator = operator
        self.u = u
        self.path = Path(path)
        self.xdmf = XDMFFile(mesh.comm, str(self.path), "w")
        self.xdmf.write_mesh(mesh)
        p1 = fem.functionspace(mesh, ("Lagrange", 1, (mesh.geometry.dim,)))
        self.u_out = fem.Function(p1, name="displacement")
        self.dg0_tensor = fem.functionspace(mesh, ("DG", 0, (3, 3)))
        self.dg0 = fem.functionspace(mesh, ("DG", 0))
        self.stress_out = fem.Function(self.dg0_tensor, name="stress")
        self.quantity_out = {
            name: fem.Function(self.dg0, name=name) for name in operator.material.quantity_names
        }
        element = operator.stress_space.element
        points = element.interpolation_points
        cell = basix.CellType[mesh.topology.cell_name()]
        degree = operator.dx.metadata()["quadrature_degree"]
        qp, qw = basix.make_quadrature(cell, degree)
        if qp.shape != points.shape or not np.allclose(qp, points):
            raise RuntimeError("quadrature points of the stress space do not match basix's rule")
        self.weights = qw
        # DG0 dof of each local cell (owned then ghost), in cell order.
        self.cell_dofs = self.dg0.dofmap.list[:, 0]
        self.last_t = None

    def _fill(self, func: fem.Function, cell_values: np.ndarray, block: int) -> None:
        arr = func.x.array.reshape(-1, block)
        arr[self.cell_dofs] = cell_values.reshape(len(self.cell_dofs), block)
        func.x.scatter_forward()

    def write_final(self, t: float) -> None:
        """Write at ``t`` unless that time was the last one written."""
        if self.last_t is None or t != self.last_t:
            self.write(t)

    def write(self, t: float) -> None:
        self.last_t = t
        op = self.operator
        self.u_out.interpolate(self.u)
        stress = op.material.stress_of(op.state0)
        avg = cell_averages(stress, op.points_per_cell, self.weights)
        s = 1.0 / np.sqrt(2.0)
        tensor = np.empty((avg.shape[0], 3, 3))
        tensor[:, 0, 0], tensor[:, 1, 1], tensor[:, 2, 2] = avg[:, 0], avg[:, 1], avg[:, 2]
        tensor[:, 1, 2] = tensor[:, 2, 1] = s * avg[:, 3]
        tensor[:, 0, 2] = tensor[:, 2, 0] = s * avg[:, 4]
        tensor[:, 0, 1] = tensor[:, 1, 0] = s * avg[:, 5]
        self._fill(self.stress_out, tensor, 9)
        self.xdmf.write_function(self.u_out, t)
        self.xdmf.write_function(self.stress_out, t)
        quantities = op.quantities()
        for name, func in self.quantity_out.items():
            self._fill(func, cell_averages(quantities[name], op.points_per_cell, self.weights), 1)
            self.xdmf.write_function(func, t)

    def close(self) -> None:
        self.xdmf.close()


def file_sha256(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def write_metadata(path: Path, comm, **sections) -> None:
    """Write the run's parameters, mesh and versions as JSON (rank 0)."""
    if comm.rank != 0:
        return
    import dolfinx

    meta = {
        "h3d_fenicsx": h3d_fenicsx.__version__,
        "dolfinx": dolfinx.__version__,
        "python": platform.python_version(),
        "mpi_ranks": comm.size,
        **sections,
    }
    Path(path).write_text(json.dumps(meta, indent=2, default=str) + "\n")


def plot_history(path: Path, history: dict[str, np.ndarray], title: str = "") -> None:
    """PNG of a run's history: q, eps_v, q/p and the mean void ratio against eps_a,
    q-p and e-log p (:func:`h3d_fenicsx.plotting.plot_triaxial`)."""
    from h3d_fenicsx.plotting import plot_triaxial

    curve = {k: history[k] for k in ("eps_a", "q", "p", "eps_v")}
    curve["e"] = history.get("avg_void_ratio")
    plot_triaxial(path, [curve], title=title)


def quadrature_weights(operator) -> np.ndarray:
    """The reference weights of the operator's quadrature rule (basix's default one)."""
    cell = basix.CellType[operator.mesh.topology.cell_name()]
    _, weights = basix.make_quadrature(cell, operator.dx.metadata()["quadrature_degree"])
    return weights


def gather_cell_fields(operator, extra: dict[str, np.ndarray] | None = None):
    """Cell polygons and cell averages of the law's quantities, gathered on rank 0.

    Args:
        operator: A 2D :class:`~h3d_fenicsx.fem.operator.MaterialOperator`.
        extra: More per-point fields ``name -> [n_points]`` (local points).

    Returns:
        On rank 0 ``(polygons [n_cells, n_vertices, 2] in m, {name: [n_cells]})`` over
        the owned cells of all ranks; ``(None, None)`` on the other ranks.
    """
    msh = operator.mesh
    n_owned = msh.topology.index_map(msh.topology.dim).size_local
    nodes = msh.geometry.dofmap[:n_owned]
    n_vertices = 4 if msh.topology.cell_name() == "quadrilateral" else 3
    poly = msh.geometry.x[nodes[:, :n_vertices], :2]
    if n_vertices == 4:  # dolfinx's quadrilateral node order is tensor-product: make a loop
        poly = poly[:, [0, 1, 3, 2]]
    fields = dict(operator.quantities())
    fields.update(extra or {})
    w = quadrature_weights(operator)
    npc = operator.points_per_cell
    local = {k: cell_averages(np.asarray(v)[: n_owned * npc], npc, w) for k, v in fields.items()}
    polys = msh.comm.gather(poly, root=0)
    values = msh.comm.gather(local, root=0)
    if msh.comm.rank != 0:
        return None, None
    return (np.concatenate(polys),
            {k: np.concatenate([v[k] for v in values]) for k in local})
