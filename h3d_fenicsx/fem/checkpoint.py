"""Checkpoint and restart of FE runs (adios4dolfinx and ADIOS2).

A checkpoint is a folder ``checkpoint/`` in the results folder with

* ``state.bp`` (ADIOS2, BP4): the mesh in input order and the unknowns by name (the
  displacement ``u``, or the parts ``u``, ``v``, ``λ`` of a mixed function; and the
  Newton predictor of the step controller) written by adios4dolfinx
  (:func:`adios4dolfinx.write_mesh_input_order`,
  :func:`adios4dolfinx.write_function_on_input_mesh`), and the committed material
  state of every owned quadrature point, ``material_state[n_points, m]``, written
  through ADIOS2 into the same file, keyed by the input (original) cell index
  ``material_cells``;
* ``checkpoint.json``: everything else the continuation needs: the load level, the
  step controller's state (next and largest increment, failures), the step counter,
  the history so far, the reference response of the isotropic stage, the settings,
  the material parameters, the mesh checksum and partition fingerprint, the number
  of ranks, the checkpoint format and the material's state-layout version. It is
  written last: a checkpoint without it is incomplete.

Why input order, and not ``write_mesh(..., store_partition_info=True)`` with
``read_mesh(..., read_from_partition=True)``: a continued run must give the same
numbers as an uninterrupted one, bit for bit. That needs the same cell and dof
numbering (the order of the sums in assembly and in the direct solver), which a
mesh rebuilt from the checkpoint does not keep, while the mesh file read again
with the same number of ranks does (checked: the checksum of the file and a
fingerprint of the partition must match). adios4dolfinx's input-order checkpoint
is made for reading functions back onto the mesh read from its input file.

Atomicity: a checkpoint is written into ``checkpoint.new/``, then the previous one
is renamed ``checkpoint.old/``, the new one ``checkpoint/``, and the old one removed.
A run killed at any moment leaves ``checkpoint/`` or ``checkpoint.old/`` complete;
:func:`find_checkpoint` takes the newest complete one.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import sys
import time
from pathlib import Path

import numpy as np

from h3d_fenicsx.law.layout import OLD_LAYOUTS

#: Format of the checkpoint folder (bumped when its content changes).
FORMAT_VERSION = 1
NAME = "checkpoint"


class CheckpointError(ValueError):
    """A checkpoint is missing, incomplete or does not match the run (exit status 2)."""


def partition_fingerprint(mesh) -> str:
    """A hash of the input indices of every rank's local cells, in local order (rank 0)."""
    tdim = mesh.topology.dim
    n_local = mesh.topology.index_map(tdim).size_local + mesh.topology.index_map(tdim).num_ghosts
    local = np.asarray(mesh.topology.original_cell_index[:n_local], dtype=np.int64)
    digests = mesh.comm.gather(hashlib.sha256(local.tobytes()).hexdigest(), root=0)
    fp = hashlib.sha256("".join(digests).encode()).hexdigest() if mesh.comm.rank == 0 else None
    return mesh.comm.bcast(fp, root=0)


def _adios():
    # adios4dolfinx must be imported first: it selects the MPI build of ADIOS2.
    import adios4dolfinx  # noqa: F401, I001
    import adios2  # noqa: I001

    return adios2.bindings if hasattr(adios2, "bindings") else adios2


def _write_state(path: Path, comm, mesh, state: np.ndarray, points_per_cell: int) -> None:
    """Append the owned points' state to the BP file, keyed by input cell index."""
    a2 = _adios()
    tdim = mesh.topology.dim
    imap = mesh.topology.index_map(tdim)
    start, stop = (int(i) for i in imap.local_range)
    n_owned, n_global, npc = stop - start, int(imap.size_global), int(points_per_cell)
    m = state.shape[1]
    # a writeable copy: the ADIOS2 bindings refuse read-only buffers
    cells = np.array(mesh.topology.original_cell_index[:n_owned], dtype=np.int64)
    rows = np.ascontiguousarray(state[: n_owned * npc])
    adios = a2.ADIOS(comm)
    io = adios.DeclareIO("H3DStateWriter")
    io.SetEngine("BP4")
    engine = io.Open(str(path), a2.Mode.Append)
    try:
        engine.BeginStep()
        v_cells = io.DefineVariable("material_cells", cells, shape=[n_global], start=[start],
                                    count=[n_owned])
        v_state = io.DefineVariable("material_state", rows, shape=[n_global * npc, int(m)],
                                    start=[start * npc, 0], count=[n_owned * npc, int(m)])
        engine.Put(v_cells, cells)
        engine.Put(v_state, rows)
        engine.EndStep()
    finally:
        engine.Close()
        adios.RemoveIO("H3DStateWriter")


def _read_state(path: Path, comm, mesh, state: np.ndarray, points_per_cell: int) -> None:
    """Fill ``state`` (owned and ghost points) from the BP file, by input cell index."""
    a2 = _adios()
    tdim = mesh.topology.dim
    imap = mesh.topology.index_map(tdim)
    n_local = imap.size_local + imap.num_ghosts
    wanted = np.asarray(mesh.topology.original_cell_index[:n_local], dtype=np.int64)
    m = state.shape[1]
    adios = a2.ADIOS(comm)
    io = adios.DeclareIO("H3DStateReader")
    io.SetEngine("BP4")
    engine = io.Open(str(path), a2.Mode.Read)
    try:
        # adios4dolfinx wrote the mesh and the functions in earlier steps: find ours.
        for _ in range(engine.Steps()):
            engine.BeginStep()
            if "material_state" in io.AvailableVariables():
                break
            engine.EndStep()
        else:
            raise CheckpointError(f"{str(path)!r} holds no material state")
        v_cells = io.InquireVariable("material_cells")
        v_state = io.InquireVariable("material_state")
        n_global = v_cells.Shape()[0]
        if n_global != imap.size_global or v_state.Shape()[1] != m:
            raise CheckpointError(
                f"{path}: material state of {n_global} cells x {v_state.Shape()[1]} doubles, "
                f"the run has {imap.size_global} cells x {m}")
        cells = np.empty(n_global, dtype=np.int64)
        v_cells.SetSelection([[0], [n_global]])
        engine.Get(v_cells, cells, a2.Mode.Sync)
        row_of = np.full(n_global, -1, dtype=np.int64)
        row_of[cells] = np.arange(n_global)
        rows = row_of[wanted]
        if np.any(rows < 0):
            raise CheckpointError(f"{path}: the material state misses cells of this mesh")
        # Contiguous runs of file rows are read at once (the owned block is one run).
        npc = points_per_cell
        i = 0
        while i < len(rows):
            j = i + 1
            while j < len(rows) and rows[j] == rows[j - 1] + 1:
                j += 1
            buf = np.empty(((j - i) * npc, m))
            v_state.SetSelection([[int(rows[i]) * npc, 0], [(j - i) * npc, m]])
            engine.Get(v_state, buf, a2.Mode.Sync)
            state[i * npc: j * npc] = buf
            i = j
        engine.EndStep()
    finally:
        engine.Close()
        adios.RemoveIO("H3DStateReader")


def folder_size(path: Path) -> int:
    """Bytes in a folder (recursively)."""
    return sum(f.stat().st_size for f in Path(path).rglob("*") if f.is_file())


def write_checkpoint(results: Path, comm, mesh, functions, operator, meta: dict
                     ) -> tuple[Path, int]:
    """Write a checkpoint atomically into ``results/checkpoint``.

    Args:
        results: The results folder.
        comm: The communicator.
        mesh: The mesh (the mesh of its input file, or a built-in one rebuilt the same).
        functions: ``{name: Function}`` to restore, e.g. ``{"displacement": u}`` and the
            step controller's Newton predictor; each a function on a (blocked) Lagrange
            or DG space of ``mesh`` (the parts of a mixed function are written one by
            one, :class:`h3d_fenicsx.fem.second_gradient.Parts`).
        operator: The :class:`~h3d_fenicsx.fem.operator.MaterialOperator` (committed
            state ``state0``).
        meta: JSON-serialisable run data (see the module docstring).

    Returns:
        The checkpoint folder and its size in bytes.
    """
    import adios4dolfinx

    results = Path(results)
    new, cur, old = (results / f"{NAME}.new", results / NAME, results / f"{NAME}.old")
    if comm.rank == 0:
        shutil.rmtree(new, ignore_errors=True)
        new.mkdir(parents=True)
    comm.barrier()
    bp = new / "state.bp"
    adios4dolfinx.write_mesh_input_order(bp, mesh)
    for name, function in functions.items():
        adios4dolfinx.write_function_on_input_mesh(bp, function, name=name)
    _write_state(bp, comm, mesh, operator.state0, operator.points_per_cell)
    comm.barrier()
    pause = os.environ.get("H3D_TEST_CHECKPOINT_PAUSE")  # test hook: a kill lands here
    if pause and (results / NAME).exists():
        print(f"h3d-test: checkpoint paused in {new}", file=sys.stderr, flush=True)
        time.sleep(float(pause))
    if comm.rank == 0:
        # Sizes and checksums of the BP files: a truncated or altered file is refused
        # before ADIOS2 reads it (which may block on a truncated file instead of failing).
        data = dict(meta, format=FORMAT_VERSION, n_ranks=comm.size, files=_manifest(new))
        tmp = new / "checkpoint.json.tmp"
        tmp.write_text(json.dumps(data, indent=1, default=_json_default) + "\n")
        os.replace(tmp, new / "checkpoint.json")  # complete from here on
        shutil.rmtree(old, ignore_errors=True)
        if cur.exists():
            os.replace(cur, old)
        os.replace(new, cur)
        shutil.rmtree(old, ignore_errors=True)
    comm.barrier()
    size = folder_size(cur) if comm.rank == 0 else 0
    return cur, comm.bcast(size, root=0)


def _manifest(folder: Path) -> dict[str, list]:
    """``relative path -> [size, sha256]`` of the files under ``folder/state.bp``."""
    out = {}
    for f in sorted((folder / "state.bp").rglob("*")):
        if f.is_file():
            out[str(f.relative_to(folder))] = [f.stat().st_size, _sha256(f)]
    return out


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as f:
        for block in iter(lambda: f.read(1 << 22), b""):
            h.update(block)
    return h.hexdigest()


def verify_files(folder: Path, meta: dict) -> None:
    """Check the BP files of a checkpoint against the sizes and checksums it recorded.

    Raises:
        CheckpointError: a file is missing, truncated or altered.
    """
    files = meta.get("files")
    if not isinstance(files, dict) or not files:
        raise CheckpointError(f"checkpoint {str(folder)!r} lists no files")
    for name, (size, digest) in files.items():
        path = Path(folder) / name
        if not path.is_file():
            raise CheckpointError(f"checkpoint file {str(path)!r} is missing")
        if path.stat().st_size != size:
            raise CheckpointError(f"checkpoint file {str(path)!r} has {path.stat().st_size} "
                                  f"bytes, {size} were written (truncated?)")
        if _sha256(path) != digest:
            raise CheckpointError(f"checkpoint file {str(path)!r} does not match its checksum")


def _json_default(x):
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, np.floating):
        return float(x)
    if isinstance(x, np.ndarray):
        return x.tolist()
    return str(x)


def find_checkpoint(results: Path) -> Path:
    """The newest complete checkpoint in a results folder.

    Raises:
        CheckpointError: none, or none complete.
    """
    results = Path(results)
    if not results.is_dir():
        raise CheckpointError(f"restart folder {str(results)!r} does not exist")
    for candidate in (results / NAME, results / f"{NAME}.old"):
        if (candidate / "checkpoint.json").is_file() and (candidate / "state.bp").is_dir():
            return candidate
    raise CheckpointError(
        f"restart folder {str(results)!r} holds no complete checkpoint "
        f"(expected {NAME}/checkpoint.json and {NAME}/state.bp)")


def load_meta(folder: Path) -> dict:
    """The JSON part of a checkpoint (raises :class:`CheckpointError` if unreadable)."""
    path = Path(folder) / "checkpoint.json"
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise CheckpointError(f"checkpoint {str(path)!r} is not readable: {exc}") from None
    found = data.get("format") if isinstance(data, dict) else None
    if found != FORMAT_VERSION:
        raise CheckpointError(f"checkpoint {str(path)!r} has format {found!r}, this version "
                              f"reads format {FORMAT_VERSION}")
    return data


def read_checkpoint(folder: Path, comm, mesh, functions, operator) -> None:
    """Restore the functions of :func:`write_checkpoint` and the committed material state.

    The caller has checked the JSON part against the run (:func:`check_compatible`).

    Args:
        folder: The checkpoint folder.
        comm: The communicator.
        mesh: The mesh, read or built as for the checkpointed run.
        functions: ``{name: Function}`` to read into (a subset of what was written).
        operator: The material operator (``state0`` and ``state1`` are set).

    Raises:
        CheckpointError: the BP file is truncated or does not fit the mesh.
    """
    import adios4dolfinx

    bp = Path(folder) / "state.bp"
    error = None
    try:
        for name, function in functions.items():
            adios4dolfinx.read_function(bp, function, name=name)
            function.x.scatter_forward()
        _read_state(bp, comm, mesh, operator.state0, operator.points_per_cell)
    except CheckpointError as exc:
        error = str(exc)
    except Exception as exc:  # ADIOS2 raises plain exceptions on truncated files
        error = f"checkpoint {str(bp)!r} could not be read: {type(exc).__name__}: {exc}"
    errors = comm.allgather(error)
    first = next((e for e in errors if e), None)
    if first:
        raise CheckpointError(first)
    operator.set_state(operator.state0.copy())


def open_checkpoint(restart: Path, comm, key: dict) -> tuple[Path, dict]:
    """The newest complete checkpoint of a results folder and its JSON part, its files
    verified (rank 0) and checked against the run about to continue (every rank).

    Args:
        restart: The results folder.
        comm: The communicator.
        key: What the run must share with the checkpoint (:func:`check_compatible`).

    Raises:
        CheckpointError: none, unreadable, altered, or of another run (on every rank).
    """
    folder = find_checkpoint(restart)
    meta, error = None, None
    if comm.rank == 0:
        try:
            meta = load_meta(folder)
            verify_files(folder, meta)
        except CheckpointError as exc:
            error = str(exc)
    meta, error = comm.bcast((meta, error), root=0)
    if error:
        raise CheckpointError(error)
    check_compatible(meta, key)
    return folder, meta


def check_compatible(meta: dict, expected: dict) -> None:
    """Refuse a checkpoint made with another mesh, parameters, layout or rank count.

    Args:
        meta: The checkpoint's JSON part.
        expected: The same keys for the run about to continue.

    Raises:
        CheckpointError: naming the first difference.
    """
    for key, want in expected.items():
        have = meta.get(key)
        if have == want:
            continue
        what = key.replace("_", " ")
        if key == "state_layout" and isinstance(have, str) and have.startswith(OLD_LAYOUTS):
            raise CheckpointError(
                f"the checkpoint holds the state layout {have.split(':')[0]} of an earlier "
                f"version; this version reads {str(want).split(':')[0]} only (7 doubles and a "
                "status byte per meso-structure): run again from the start")
        if isinstance(have, dict) and isinstance(want, dict):  # name the entry that differs
            sub = next(k for k in sorted(set(have) | set(want), key=str)
                       if have.get(k) != want.get(k))
            have, want, what = have.get(sub), want.get(sub), f"{what} ({sub})"
        raise CheckpointError(f"the checkpoint was made with another {what}: "
                              f"{_short(have)} in the checkpoint, {_short(want)} in this run")


def _short(value) -> str:
    text = json.dumps(value, default=_json_default, sort_keys=True)
    return text if len(text) <= 160 else text[:157] + "..."

