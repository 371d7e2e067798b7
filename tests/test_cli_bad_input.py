"""Bad input on the command lines: exit status 2, no traceback, the bad value named.

Every command line of the package -- ``python -m h3d_fenicsx.point`` (``h3d-point``, the
material-point tests), ``python -m h3d_fenicsx.fem.mesh`` (the specimen mesher) and
``demos/triaxial.py`` (the FE demo) -- must stop on a bad input with exit status 2,
a last line of output that names the bad value, and no Python traceback, before any
heavy work (material preload, mesh read, meshing). Each table below lists bad inputs
(missing, unreadable, unwritable and malformed files; out-of-range, NaN and negative
values; combinations the axisymmetric orientation sets cannot do) with the text the
last line must contain. The old module names (``python -m h3d_fenicsx.drivers``,
``h3d_fenicsx.point.drivers``, ``h3d_fenicsx.mesh``) must refuse the same way.

The commands run in subprocesses (never under ``mpirun``: the module is skipped
there), with this interpreter and its environment (so ``NUMBA_CACHE_DIR``, when set,
is the same for every run) plus the repository on ``PYTHONPATH``. The cases of a
table run concurrently (a thread pool, each case its own process) to keep the module
fast; each case is its own test item.

* The drivers and mesher cases need neither DOLFINx nor gmsh (their checks come
  first), so they run everywhere.
* The demo cases (``test_demo_*``) need DOLFINx and gmsh: they are skipped without
  them, except where ``H3D_REQUIRE_FEM=1`` (the image) makes that a failure
  (:func:`conftest.require`).

The module also checks that the drivers' command line switches the axisymmetric
path on for ``axisym:`` orientation sets (:func:`test_cli_axisym_set_runs_the_axisymmetric_path`).
"""

from __future__ import annotations

import os
import random
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest
from conftest import MESHES, REPO, require

#: Under mpirun every rank would start the same subprocesses (and the children would
#: inherit the MPI environment): these tests run serially only.
_UNDER_MPI = any(int(os.environ.get(v, "1")) > 1 for v in ("OMPI_COMM_WORLD_SIZE", "PMI_SIZE"))
pytestmark = pytest.mark.skipif(_UNDER_MPI, reason="mpi: runs commands in subprocesses")

#: root reads and writes files whatever their mode: no chmod cases then (no skips either).
_ROOT = hasattr(os, "geteuid") and os.geteuid() == 0
_PROC = Path("/proc/self").is_dir()  # /proc/forbidden can be neither created nor written

DRIVERS = [sys.executable, "-m", "h3d_fenicsx.point"]
MESHER = [sys.executable, "-m", "h3d_fenicsx.fem.mesh"]
#: The deprecated module names of the two command lines (they still work for one release).
OLD_DRIVERS = ("h3d_fenicsx.drivers", "h3d_fenicsx.point.drivers")
OLD_MESHER = "h3d_fenicsx.mesh"
DEMO = [sys.executable, str(REPO / "demos" / "triaxial.py"), "--quick"]
#: Seconds per command: a bad input is refused in a few seconds (imports included).
TIMEOUT = 120


def _environment() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(REPO), env.get("PYTHONPATH")) if p)
    env.setdefault("MPLBACKEND", "Agg")
    env["PYTHONUNBUFFERED"] = "1"  # stdout and stderr in the order written
    return env


def _run(command: list[str]) -> subprocess.CompletedProcess:
    """Run ``command``; its stdout and stderr, interleaved, are ``.stdout``."""
    return subprocess.run(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                          timeout=TIMEOUT, env=_environment(), cwd=REPO)


def _run_table(table: dict[str, list[str]]) -> dict[str, subprocess.CompletedProcess]:
    """Run every command of ``{case: command}`` concurrently; ``{case: result}``."""
    workers = min(8, 2 * (os.cpu_count() or 1))
    with ThreadPoolExecutor(max_workers=workers) as pool:
        futures = {case: pool.submit(_run, command) for case, command in table.items()}
        return {case: future.result() for case, future in futures.items()}


def _last_line(result: subprocess.CompletedProcess) -> str:
    lines = [line for line in result.stdout.splitlines() if line.strip()]
    return lines[-1] if lines else ""


def _check_refused(result: subprocess.CompletedProcess, named: str) -> None:
    out = result.stdout  # stdout and stderr
    assert "Traceback" not in out, out[-3000:]
    assert result.returncode == 2, f"status {result.returncode}:\n{out[-3000:]}"
    assert named in _last_line(result), f"{named!r} not in the last line:\n{out[-3000:]}"


# --------------------------------------------------------------------------------------
# Bad files
# --------------------------------------------------------------------------------------

#: The shipped parameter set, for the malformed variants.
_GOOD_TOML = "kn = 1.5e5\nkt_over_kn = 0.5\nphi_g = 26.0\ne0 = 0.53\nr_g = 3.0e-4\n"


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> dict[str, Path]:
    """Bad input files and folders, by name (``{tmp}`` is the folder holding them)."""
    tmp = tmp_path_factory.mktemp("bad-input")
    noise = random.Random(20240601).randbytes(4096)  # not UTF-8, not a mesh
    with pytest.raises(UnicodeDecodeError):
        noise.decode()
    f = {"tmp": tmp}

    def write(name, data):
        path = tmp / name
        (path.write_bytes if isinstance(data, bytes) else path.write_text)(data)
        f[name] = path

    write("random.bin", noise)
    write("random.msh", noise)
    write("random.toml", noise)
    write("empty.msh", "")
    write("truncated.msh", "$MeshFormat\n4.1 0 8\n$EndMeshFormat\n$Nodes\ngarbage\n")
    head = "$MeshFormat\n2.2 0 8\n$EndMeshFormat\n$Nodes\n"
    # A triangle (no volume) and a tetrahedron without physical groups: gmsh reads them.
    write("triangle.msh", head + "3\n1 0 0 0\n2 1 0 0\n3 0 1 0\n$EndNodes\n"
          "$Elements\n1\n1 2 2 0 1 1 2 3\n$EndElements\n")
    write("tetrahedron.msh", head + "4\n1 0 0 0\n2 1 0 0\n3 0 1 0\n4 0 0 1\n$EndNodes\n"
          "$Elements\n1\n1 4 2 0 1 1 2 3 4\n$EndElements\n")
    write("good.toml", _GOOD_TOML)
    write("syntax.toml", _GOOD_TOML + "[[[\n")
    write("unknown_key.toml", _GOOD_TOML + "colour = 'red'\n")
    write("bad_value.toml", _GOOD_TOML.replace("e0 = 0.53", "e0 = 1.5"))
    write("afile", "a regular file where a folder is needed\n")
    for name in ("folder", "folder.msh", "clash.csv"):
        (tmp / name).mkdir()
        f[name] = tmp / name
    if not _ROOT:
        write("unreadable.toml", _GOOD_TOML)
        write("unreadable.msh", (MESHES / "cylinder_n2.msh").read_text())
        for name in ("unreadable.toml", "unreadable.msh"):
            f[name].chmod(0)
        (tmp / "readonly").mkdir()
        (tmp / "readonly").chmod(0o555)
        f["readonly"] = tmp / "readonly"
    yield f
    for name in ("unreadable.toml", "unreadable.msh", "readonly"):
        if name in f:
            f[name].chmod(0o755)


def _table(cases, files, base):
    """``{id: (command, named)}`` from ``(id, args, named)`` with ``{file}`` placeholders."""

    def fill(s):
        return s.format(**{k.replace(".", "_"): v for k, v in files.items()})

    return {case: ([*base, *(fill(a) for a in args)], fill(named)) for case, args, named in cases}


def _results(table):
    return _run_table({case: command for case, (command, _) in table.items()})


# --------------------------------------------------------------------------------------
# The material-point drivers
# --------------------------------------------------------------------------------------

#: (case, arguments, text of the last line), run as commands; "--out {tmp}/run-CASE
#: --no-png" is added unless the case sets --out.
DRIVER_CASES = [
    ("p0-nan", ["drained", "--p0", "nan"], "p0 = nan Pa"),
    ("p0-negative", ["drained", "--p0", "-5"], "p0 = -5.0 Pa"),
    ("d-eps-zero", ["drained", "--d-eps", "0"], "d_eps = 0.0"),
    ("eps-max-nan", ["drained", "--eps-max", "nan"], "eps_max = nan"),
    ("n-iso-zero", ["drained", "--n-iso", "0"], "n_iso = 0"),
    ("n-iso-not-int", ["drained", "--n-iso", "1.5"], "'1.5'"),  # argparse's own
    ("tol-nan", ["drained", "--tol", "nan"], "tol = nan"),
    ("kn-negative", ["drained", "--kn", "-1"], "kn = -1.0"),
    ("phi-g", ["drained", "--phi-g", "70"], "phi_g = 70.0"),
    ("e0", ["drained", "--e0", "2"], "e0 = 2.0"),
    ("renewal", ["drained", "--renewal", "grow"], "renewal = 'grow'"),
    ("renewal-strain", ["drained", "--renewal", "turnover", "--renewal-strain", "-0.1"],
     "renewal_strain = -0.1"),
    ("volumetric", ["drained", "--renewal", "turnover", "--volumetric", "hertz"],
     "volumetric = 'hertz'"),
    ("volumetric-without-renewal", ["drained", "--volumetric", "rearrangement"],
     "volumetric = 'rearrangement' needs renewal = 'turnover'"),
    ("rearrangement-strain", ["drained", "--params", "karlsruhe-fine-sand",
                              "--rearrangement-strain", "0"], "rearrangement_strain = 0.0"),
    ("critical-state-slope", ["drained", "--params", "karlsruhe-fine-sand",
                              "--critical-state-slope", "nan"], "critical_state_slope = nan"),
    ("orientations", ["drained", "--orientations", "nope"], "'nope'"),
    ("params-missing", ["drained", "--params", "{tmp}/missing.toml"], "missing.toml"),
    ("params-folder", ["drained", "--params", "{folder}"], "{folder}"),
    ("params-random-bytes", ["drained", "--params", "{random_toml}"], "{random_toml}"),
    ("params-syntax", ["drained", "--params", "{syntax_toml}"], "{syntax_toml}"),
    ("out-under-a-file", ["drained", "--out", "{afile}/sub/run"], "{afile}/sub/run"),
    # axisym: orientation sets only do loading axisymmetric about x1
    ("axisym-axis", ["drained", "--orientations", "axisym:16x16", "--axis", "x3"],
     "axis = 'x3'"),
    ("axisym-shear", ["mixed", "--orientations", "axisym:16x16", "--set", "yz=e:1e-4"],
     "yz=e:0.0001"),
    ("axisym-lateral-unequal", ["mixed", "--orientations", "axisym:16x16", "--set",
                                "yy=e:1e-4"], "yy=e:0.0001"),
    ("axisym-lateral-stress", ["mixed", "--orientations", "axisym:16x16", "--set",
                               "yy=s:1e5", "--set", "zz=s:1e5"], "yy=s:100000.0"),
]
if _PROC:
    DRIVER_CASES.append(("out-proc", ["drained", "--out", "/proc/forbidden/run"],
                         "/proc/forbidden/run"))
if not _ROOT:
    DRIVER_CASES += [
        ("params-unreadable", ["drained", "--params", "{unreadable_toml}"],
         "{unreadable_toml}"),
        ("out-read-only", ["drained", "--out", "{readonly}/run"], "{readonly}/run"),
    ]

#: More bad inputs, through ``main(argv)`` in this process (the same code as the
#: command, without a start-up of Python and Numba per case); as DRIVER_CASES.
DRIVER_MAIN_CASES = [
    ("d-eps-negative", ["undrained", "--d-eps=-1e-4"], "d_eps = -0.0001"),
    ("eps-max-not-whole", ["drained", "--eps-max", "0.25", "--d-eps", "0.3"],
     "d_eps = 0.3"),
    ("max-iter-zero", ["drained", "--max-iter", "0"], "max_iter = 0"),
    ("progress-zero", ["drained", "--progress", "0"], "progress = 0"),
    ("steps-zero", ["mixed", "--steps", "0"], "steps = 0"),
    ("set-nan", ["mixed", "--set", "xx=s:nan"], "xx=s:nan"),
    ("set-malformed", ["mixed", "--set", "xx=q:1"], "xx=q:1"),
    ("shear", ["drained", "--shear", "both"], "'both'"),  # argparse's own
    ("axis", ["drained", "--axis", "x4"], "axis = 'x4'"),
    ("r-g-nan", ["drained", "--r-g", "nan"], "r_g = nan"),
    ("substeps-zero", ["drained", "--substeps", "0"], "substeps = 0"),
    ("localisation", ["drained", "--localisation", "sideways"], "'sideways'"),
    ("young-nan", ["drained", "--material", "elastic", "--young", "nan"], "E = nan"),
    ("poisson", ["drained", "--material", "elastic", "--poisson", "0.5"], "nu = 0.5"),
    ("elastic-kn-negative", ["drained", "--material", "elastic", "--kn", "-1"], "kn = -1.0"),
    ("params-unknown-key", ["drained", "--params", "{unknown_key_toml}"], "colour"),
    ("params-bad-value", ["drained", "--params", "{bad_value_toml}"], "e0 = 1.5"),
    ("params-good-override-nan", ["drained", "--params", "{good_toml}", "--phi-g", "nan"],
     "phi_g = nan"),
    ("out-csv-is-a-folder", ["drained", "--out", "{tmp}/clash"], "{tmp}/clash"),
    ("out-no-name", ["drained", "--out", "/"], "out = '/'"),
    ("axisym-shear-stress", ["mixed", "--orientations", "axisym:16x16", "--set", "xy=s:0"],
     "xy=s:0.0"),
    ("axisym-lateral-unequal-stress", ["mixed", "--orientations", "axisym:16x16", "--set",
                                       "yy=s:1e5", "--set", "zz=s:2e5"], "yy=s:100000.0"),
]


def _with_out(case, args):
    extra = [] if "--out" in args else ["--out", "{tmp}/run-" + case]
    return [*args, *extra, "--no-png"]


@pytest.fixture(scope="module")
def driver_results(files):
    table = _table([(c, _with_out(c, a), n) for c, a, n in DRIVER_CASES], files, DRIVERS)
    for old in OLD_DRIVERS:  # the deprecated names too
        table[old] = ([sys.executable, "-m", old, "drained", "--p0", "-5", "--out",
                       str(files["tmp"] / f"run-{old}"), "--no-png"], "p0 = -5.0 Pa")
    return table, _results(table)


@pytest.mark.parametrize("case", [c[0] for c in DRIVER_CASES] + list(OLD_DRIVERS))
def test_drivers_bad_input(case, driver_results, files):
    table, results = driver_results
    _check_refused(results[case], table[case][1])
    assert not (files["tmp"] / f"run-{case}.csv").exists()  # refused before the run


@pytest.mark.parametrize("case, args, named", DRIVER_MAIN_CASES,
                         ids=[c[0] for c in DRIVER_MAIN_CASES])
def test_drivers_main_bad_input(case, args, named, files, capsys):
    from h3d_fenicsx.point import cli

    ((argv, named),) = _table([(case, _with_out(case, args), named)], files, []).values()
    try:
        status = cli.main(argv)
    except SystemExit as exc:  # argparse
        status = exc.code
    captured = capsys.readouterr()
    lines = [line for line in (captured.out + captured.err).splitlines() if line.strip()]
    assert status == 2, captured.out + captured.err
    assert named in lines[-1]
    assert not (files["tmp"] / f"run-{case}.csv").exists()


# --------------------------------------------------------------------------------------
# The specimen mesher
# --------------------------------------------------------------------------------------

MESH_CASES = [
    ("cells-across-zero", ["{tmp}/m.msh", "--cells-across", "0"], "cells_across = 0"),
    ("cells-across-negative", ["{tmp}/m.msh", "--cells-across", "-3"], "cells_across = -3"),
    ("cells-across-not-int", ["{tmp}/m.msh", "--cells-across", "two"], "'two'"),
    ("diameter-negative", ["{tmp}/m.msh", "--diameter", "-1"], "diameter = -1.0"),
    ("diameter-nan", ["{tmp}/m.msh", "--diameter", "nan"], "diameter = nan"),
    ("slenderness-inf", ["{tmp}/m.msh", "--slenderness", "inf"], "slenderness = inf"),
    ("slenderness-zero", ["{tmp}/m.msh", "--slenderness", "0"], "slenderness = 0.0"),
    ("output-missing", [], "output"),  # argparse's own
    ("output-not-msh", ["{tmp}/m.txt"], "{tmp}/m.txt"),
    ("output-is-a-folder", ["{folder_msh}"], "{folder_msh}"),
    ("output-under-a-file", ["{afile}/m.msh"], "{afile}/m.msh"),
]
if _PROC:
    MESH_CASES.append(("output-proc", ["/proc/forbidden/m.msh"], "/proc/forbidden/m.msh"))
if not _ROOT:
    MESH_CASES.append(("output-read-only", ["{readonly}/m.msh"], "{readonly}/m.msh"))


@pytest.fixture(scope="module")
def mesh_results(files):
    table = _table(MESH_CASES, files, MESHER)
    table[OLD_MESHER] = ([sys.executable, "-m", OLD_MESHER, str(files["tmp"] / "m.msh"),
                          "--diameter", "-1"], "diameter = -1.0")  # the deprecated name too
    return table, _results(table)


@pytest.mark.parametrize("case", [c[0] for c in MESH_CASES] + [OLD_MESHER])
def test_mesh_bad_input(case, mesh_results, files):
    table, results = mesh_results
    _check_refused(results[case], table[case][1])
    assert not (files["tmp"] / "m.msh").exists()


# --------------------------------------------------------------------------------------
# The FE demo (needs DOLFINx and gmsh: must run in the image)
# --------------------------------------------------------------------------------------

#: "--output {tmp}/demo-CASE" is added unless the case sets --output.
DEMO_CASES = [
    ("output-under-a-file", ["--output", "{afile}/results"], "{afile}/results"),
    ("mesh-missing", ["--mesh", "{tmp}/missing.msh"], "missing.msh"),
    ("mesh-folder", ["--mesh", "{folder}"], "{folder}"),
    ("mesh-random-bytes", ["--mesh", "{random_msh}"], "{random_msh}"),
    ("mesh-empty", ["--mesh", "{empty_msh}"], "{empty_msh}"),
    ("mesh-truncated", ["--mesh", "{truncated_msh}"], "{truncated_msh}"),
    ("mesh-no-volume", ["--mesh", "{triangle_msh}"], "{triangle_msh}"),
    ("mesh-no-groups", ["--mesh", "{tetrahedron_msh}"], "{tetrahedron_msh}"),
    ("p0-nan", ["--p0", "nan"], "p0 = nan kPa"),
    ("p0-negative", ["--p0", "-5"], "p0 = -5.0 kPa"),
    ("final-strain-zero", ["--final-strain", "0"], "final_strain = 0.0"),
    ("step-nan", ["--step", "nan"], "step = nan"),
    ("min-step-nan", ["--min-step", "nan"], "min_step = nan"),
    ("max-step-small", ["--max-step", "0.01"], "max_step = 0.01"),
    ("degree", ["--degree", "7"], "degree = 7"),
    ("write-every", ["--write-every", "-1"], "write_every = -1"),
    ("young-negative", ["--material", "elastic", "--young", "-3"], "young = -3.0 MPa"),
    ("poisson-nan", ["--material", "elastic", "--poisson", "nan"], "poisson = nan"),
    ("phi-g", ["--phi-g", "70"], "phi_g = 70.0"),
    ("e0", ["--e0", "2"], "e0 = 2.0"),
    ("renewal-load", ["--renewal", "turnover", "--renewal-load", "2"], "renewal_load = 2.0"),
    ("kn-negative", ["--kn", "-1"], "kn = -1.0"),
    ("orientations", ["--orientations", "nope"], "'nope'"),
    ("orientations-axisym", ["--orientations", "axisym:16x16"], "'axisym:16x16'"),
    ("params-missing", ["--params", "{tmp}/missing.toml"], "missing.toml"),
    ("params-random-bytes", ["--params", "{random_toml}"], "{random_toml}"),
    ("params-syntax", ["--params", "{syntax_toml}"], "{syntax_toml}"),
    ("params-bad-value", ["--params", "{bad_value_toml}"], "e0 = 1.5"),
]
if _PROC:
    DEMO_CASES.append(("output-proc", ["--output", "/proc/forbidden"], "/proc/forbidden"))
if not _ROOT:
    DEMO_CASES += [
        ("output-read-only", ["--output", "{readonly}/results"], "{readonly}/results"),
        ("mesh-unreadable", ["--mesh", "{unreadable_msh}"], "{unreadable_msh}"),
        ("params-unreadable", ["--params", "{unreadable_toml}"], "{unreadable_toml}"),
    ]


@pytest.fixture(scope="module")
def demo_results(files):
    require("dolfinx")
    require("gmsh")
    cases = [(c, a if "--output" in a else [*a, "--output", "{tmp}/demo-" + c], n)
             for c, a, n in DEMO_CASES]
    table = _table(cases, files, DEMO)
    return table, _results(table)


@pytest.mark.slow
@pytest.mark.parametrize("case", [c[0] for c in DEMO_CASES])
def test_demo_bad_input(case, demo_results):
    table, results = demo_results
    result = results[case]
    _check_refused(result, table[case][1])
    # Refused before the material-point preload and before the mesh is read.
    assert "isotropic compression at the material point" not in result.stdout
    assert "cells" not in result.stdout


# --------------------------------------------------------------------------------------
# axisym: orientation sets on the drivers' command line
# --------------------------------------------------------------------------------------

P0, EPS_MAX, D_EPS = 200e3, 0.005, 1e-4


def test_cli_axisym_set_runs_the_axisymmetric_path(tmp_path):
    """``--orientations axisym:16x16`` runs ``DriverOptions(axisymmetric=True)``.

    The CLI numbers are those of the Python run with the axisymmetric path, exactly.
    Physics check against the full set turned:16x16x16+sym, same increments: the
    isotropic stage is exact for both (isotropic loading is axisymmetric), and the
    drained response is close, within a loose tolerance, because the axisym: grid is a
    product grid aligned with x1: each (phi, psi) node stands for a whole ring of
    meso-structures, so they buckle a ring at a time (32 events by 0.1 % axial strain
    against ~700 for the full set) and q is a staircase around the full set's smooth
    curve. Measured up to 0.5 %: |dq| <= 2.5 % of q, |d eps_v| <= 0.03 %; the jumps of q
    grow with the buckled fraction (about 7 % at 1 %), hence the short run.
    """
    from h3d_fenicsx.law.parameters import default_parameters
    from h3d_fenicsx.point import driver, laboratory

    out = tmp_path / "axisym"
    result = _run([*DRIVERS, "drained", "--orientations", "axisym:16x16", "--p0", str(P0),
                   "--eps-max", str(EPS_MAX), "--d-eps", str(D_EPS), "--out", str(out),
                   "--no-png"])
    assert result.returncode == 0, result.stdout + result.stderr
    from_cli = driver.read_csv(out.with_suffix(".csv"))

    params = default_parameters()
    axi = laboratory.make_h3d_material(params.with_overrides(orientations="axisym:16x16"))
    py = laboratory.isotropic_then_drained(axi, P0, EPS_MAX, D_EPS, axis="x1", n_iso=20,
                                           options=driver.DriverOptions(axisymmetric=True))
    py.to_csv(tmp_path / "py.csv")
    ref = driver.read_csv(tmp_path / "py.csv")
    assert list(from_cli) == list(ref)
    for col in ref:
        np.testing.assert_array_equal(from_cli[col], ref[col], err_msg=col)
    # the axisymmetric path: equal lateral strains, no shear strain
    np.testing.assert_array_equal(py.strain[:, 1], py.strain[:, 2])
    assert not np.any(py.strain[:, 3:])

    full = laboratory.make_h3d_material(
        params.with_overrides(orientations="turned:16x16x16+sym"))
    fr = laboratory.isotropic_then_drained(full, P0, EPS_MAX, D_EPS, axis="x1", n_iso=20)
    assert py.preload.e[-1] == pytest.approx(fr.preload.e[-1], rel=1e-12)
    np.testing.assert_allclose(py.preload.end_strain[:3], fr.preload.end_strain[:3],
                               rtol=1e-10)
    assert np.max(np.abs(py.q - fr.q)) <= 0.04 * fr.q.max()
    assert np.max(np.abs(py.eps_v - fr.eps_v)) <= 5e-4
    assert np.max(np.abs(py.quantities["buckled_fraction"]
                         - fr.quantities["buckled_fraction"])) <= 0.06
