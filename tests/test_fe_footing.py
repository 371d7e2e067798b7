"""The strip footing (h3d_fenicsx.fem.footing) and demos/footing.py."""

import json
import math
import subprocess
import sys

import numpy as np
import pytest
from conftest import MESHES, REPO, require

dolfinx = require("dolfinx")

from mpi4py import MPI  # noqa: E402

from h3d_fenicsx.fem.footing import (  # noqa: E402
    FootingModel,
    FootingSettings,
    limit_load,
    prandtl_nq,
    run_footing,
)
from h3d_fenicsx.law.elastic import LinearElastic  # noqa: E402
from h3d_fenicsx.law.h3d import H3DMaterial  # noqa: E402
from h3d_fenicsx.law.parameters import default_parameters  # noqa: E402
from h3d_fenicsx.point import laboratory  # noqa: E402

E, NU, Q0 = 50e6, 0.3, 100e3


def _elastic():
    law = LinearElastic(E, NU)
    state = law.initial_state(1)
    state[0, :3] = -Q0  # isotropic, in equilibrium with the surcharge
    return law, state


def _material():
    return H3DMaterial(default_parameters().with_overrides(orientations="turned:8x8x8+sym",
                                                           substeps=1))


@pytest.fixture(scope="module")
def iso_state():
    return laboratory.isotropic_compression(_material(), Q0, 20, axis="x2").state


@pytest.mark.parametrize("D", [0.0, 100.0], ids=["plain", "second_gradient"])
def test_elastic_footing_over_the_whole_surface_is_an_oedometer(comm, D):
    # A footing as wide as the domain (B / 2 = L), rough, on a fixed bottom, between
    # rollers: a uniform oedometric compression, pressure = q0 + E_oed s / H exactly,
    # and the reaction form (internal minus external work) gives it.
    law, state = _elastic()
    s = FootingSettings(footing_width=0.2, length=0.1, depth=0.5, cells_under=2,
                        final_settlement=0.01, settlement_step=0.005, D=D)
    history, model, _ = run_footing(comm, s, law, state)
    e_oed = E * (1 - NU) / ((1 + NU) * (1 - 2 * NU))
    expected = Q0 + e_oed * history["settlement"] / s.depth
    assert len(history["pressure"]) == 3 and np.isclose(history["s_over_B"][-1], 0.01)
    np.testing.assert_allclose(history["pressure"], expected, rtol=1e-9)
    np.testing.assert_allclose(history["force"], history["pressure"] * 0.2, rtol=1e-12)


def test_elastic_pressure_is_linear_and_converges_with_the_mesh(comm):
    # An elastic rigid footing: the pressure increase is proportional to the settlement;
    # under mesh refinement it decreases (a stiffer coarse mesh) and converges at first
    # order (the edge singularity of a rigid punch): each halving of h halves the change.
    law, state = _elastic()
    rises = []
    for n in (1, 2, 4):
        s = FootingSettings(cells_under=n, final_settlement=0.01, settlement_step=0.005)
        history, _, _ = run_footing(comm, s, law, state)
        rise = history["pressure"] - Q0
        np.testing.assert_allclose(rise[2], 2 * rise[1], rtol=1e-8)
        rises.append(rise[2])
    d1, d2 = rises[0] - rises[1], rises[1] - rises[2]
    assert d1 > d2 > 0
    assert 1.6 < d1 / d2 < 2.6, (rises, d1 / d2)
    assert abs(d2) < 0.01 * rises[2]  # n = 4 is within about 1 % of the limit


def test_initial_state_is_in_equilibrium(comm, iso_state):
    # The uniform isotropic state at q0 is in equilibrium with the surcharge at zero
    # settlement: no displacement, the footing carries q0, every stress is -q0.
    s = FootingSettings(cells_under=1, D=100.0)
    model = FootingModel(comm, s, _material())
    moved = model.start_from(iso_state)
    assert moved < 1e-12
    r = model.response()
    assert abs(r["pressure"] - Q0) <= 1e-10 * Q0
    for key in ("s_xx", "s_yy", "s_zz"):
        assert abs(r[key] + Q0) <= 1e-10 * Q0, key
    assert abs(r["s_xy"]) <= 1e-10 * Q0


@pytest.mark.skipif(MPI.COMM_WORLD.size == 1, reason="mpi: compares 1 rank with the MPI run")
def test_one_rank_equals_two_ranks(comm, iso_state):
    # The regularised --quick model, its first steps (buckling events from the first):
    # the same history on 1 and 2 ranks to 1e-8.
    s = FootingSettings(cells_under=2, D=100.0, final_settlement=0.015,
                        settlement_step=0.005)
    par, _, _ = run_footing(comm, s, _material(), iso_state)
    ser, _, _ = run_footing(MPI.COMM_SELF, s, _material(), iso_state)
    assert len(par["pressure"]) == len(ser["pressure"]) == 4
    assert ser["events"].sum() > 0
    for key in ("d_s_over_B", "newton_iterations", "events", "attempts"):
        np.testing.assert_array_equal(par[key], ser[key], err_msg=key)
    for key, floor in (("pressure", Q0), ("avg_void_ratio", 1.0)):
        np.testing.assert_allclose(par[key], ser[key], rtol=1e-8, atol=1e-8 * floor,
                                   err_msg=key)


def test_settings_and_limit_load():
    with pytest.raises(ValueError, match="D = -1.0"):
        FootingSettings(D=-1.0).validate()
    with pytest.raises(ValueError, match="surcharge q0 = nan"):
        FootingSettings(surcharge=float("nan")).validate()
    with pytest.raises(ValueError, match="length L = 0.01 m must be >= B / 2"):
        FootingSettings(length=0.01).validate()
    # N_q: 1 at phi = 0; 18.40 at 30 deg, 64.20 at 40 deg (the tables' values)
    assert math.isclose(prandtl_nq(0.0), 1.0)
    assert abs(prandtl_nq(30.0) - 18.40) < 0.01 and abs(prandtl_nq(40.0) - 64.20) < 0.01
    h = {"s_over_B": np.array([0, 0.05, 0.1, 0.12]), "pressure": np.array([1, 5, 4, 9.0])}
    assert limit_load(h) == {"pressure": 5.0, "s_over_B": 0.05, "peak": True}
    h["pressure"][2] = 6.0
    assert limit_load(h) == {"pressure": 6.0, "s_over_B": 0.1, "peak": False}


def test_a_wrong_mesh_is_refused(comm):
    cube = dolfinx.mesh.create_unit_cube(comm, 1, 1, 1)
    with pytest.raises(ValueError, match="2D mesh, got dimension 3"):
        FootingModel(comm, FootingSettings(), LinearElastic(E, NU), mesh=cube)
    # a mesh of the half domain without a vertex at the footing's edge (B/2, 0)
    square = dolfinx.mesh.create_rectangle(comm, [[0.0, -0.5], [1.0, 0.0]], [3, 2])
    with pytest.raises(ValueError, match=r"vertex at the footing's edge \(B/2, 0\)"):
        FootingModel(comm, FootingSettings(), LinearElastic(E, NU), mesh=square)


def _demo(output, *args, timeout=300):
    command = [sys.executable, str(REPO / "demos" / "footing.py"), "--output", str(output),
               *args]
    return subprocess.run(command, capture_output=True, text=True, timeout=timeout)


@pytest.mark.skipif(MPI.COMM_WORLD.size > 1, reason="mpi: runs the demo in a subprocess")
@pytest.mark.parametrize("args, message", [
    (["--D", "-1"], "error: D = -1.0 N is not allowed: it must be finite and >= 0"),
    (["--mesh", str(MESHES / "cylinder_n2.msh")], "its dimension is 3"),
    (["--q0", "nan"], "error: q0 = nan kPa is not allowed"),
    (["--cells-under", "0"], "error: cells_under = 0 is not allowed"),
    (["--step", "0"], "error: step = 0.0 % is not allowed"),
    (["--output", "FILE/sub"], "error: output = "),
])
def test_demo_rejects_bad_input(tmp_path, args, message):
    (tmp_path / "FILE").write_text("in the way")
    args = [str(tmp_path / a) if a.startswith("FILE") else a for a in args]
    output = tmp_path / "out"
    result = _demo(output, "--quick", *args)  # a later --output replaces the first
    assert result.returncode == 2, result.stdout + result.stderr
    lines = result.stdout.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], result.stdout  # one line, before any work
    assert "Traceback" not in result.stderr
    assert not (output / "history.csv").exists()


@pytest.mark.slow
@pytest.mark.skipif(MPI.COMM_WORLD.size > 1, reason="mpi: runs the demo in a subprocess")
def test_quick_demo_limit_load_is_the_maximum_of_its_curve(tmp_path):
    result = _demo(tmp_path, "--quick")
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    curve = np.genfromtxt(tmp_path / "load_settlement.csv", delimiter=",", names=True)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert np.isclose(curve["s_over_B"][-1], 0.03)
    np.testing.assert_allclose(curve["settlement_mm"], 100 * curve["s_over_B"], rtol=1e-12)
    np.testing.assert_allclose(curve["force_N_per_m"], 1e3 * curve["pressure_kPa"] * 0.1,
                               rtol=1e-12)
    assert curve["pressure_kPa"][0] == pytest.approx(100.0, rel=1e-10)  # starts at q0
    assert np.all(np.diff(curve["pressure_kPa"]) > 0)  # a stiff start: no limit yet at 3 %
    assert summary["limit_load_kPa"] == pytest.approx(curve["pressure_kPa"].max(), rel=1e-12)
    assert summary["limit_is_peak"] is False and not summary["diverged"]
    for key in ("peak", "large_strain"):
        p = summary["prandtl"][key]
        assert p["q_ult_kPa"] == pytest.approx(100.0 * prandtl_nq(p["phi_deg"]), rel=1e-12)
    assert summary["prandtl"]["peak"]["phi_deg"] > summary["prandtl"]["large_strain"]["phi_deg"]
    nq = prandtl_nq(summary["phi_equivalent_deg"])  # the angle whose N_q gives the limit
    assert nq == pytest.approx(summary["limit_load_kPa"] / 100.0, rel=1e-9)
    for name in ("history.csv", "fields.xdmf", "fields.h5", "eps_d.png", "void_ratio.png",
                 "load_settlement.png"):
        assert (tmp_path / name).is_file(), name


@pytest.mark.slow
@pytest.mark.skipif(MPI.COMM_WORLD.size > 1, reason="mpi: runs the demo in a subprocess")
def test_a_diverged_demo_exits_1_with_its_outputs(tmp_path):
    # One settlement step of 0.4 B, no cut-back allowed: the step fails.
    result = _demo(tmp_path, "--quick", "--cells-under", "1", "--final-settlement", "40",
                   "--step", "40", "--min-step", "40")
    assert result.returncode == 1, result.stdout[-3000:] + result.stderr[-3000:]
    assert "the run diverged" in result.stdout and "Traceback" not in result.stderr
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["diverged"] and summary["final_s_over_B"] < 0.4
    curve = np.genfromtxt(tmp_path / "load_settlement.csv", delimiter=",", names=True)
    assert curve["pressure_kPa"].size >= 1
    for name in ("history.csv", "fields.xdmf", "eps_d.png"):
        assert (tmp_path / name).is_file(), name


@pytest.mark.slow
@pytest.mark.skipif(MPI.COMM_WORLD.size > 1, reason="mpi: runs the demo in a subprocess")
def test_small_D_on_coarse_cells_gets_more_mumps_workspace(tmp_path):
    # D = 3.5 N on the n = 4 mesh: MUMPS' first factorisation fails for want of
    # workspace (INFOG(1) = -9 with ICNTL(14) = 200; the run used to diverge at its first
    # step). The solver grows the workspace and the step converges at once.
    result = _demo(tmp_path, "--quick", "--cells-under", "4", "--D", "3.5",
                   "--final-settlement", "0.25", "--step", "0.25")
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    assert "failed" not in result.stdout  # no cut-back: the same step, solved again
    curve = np.genfromtxt(tmp_path / "load_settlement.csv", delimiter=",", names=True)
    assert np.isclose(curve["s_over_B"][-1], 0.0025) and curve["pressure_kPa"][-1] > 100.0
