"""The biaxial specimen with a weaker zone (not homogeneous) and demos/biaxial.py."""

import json
import subprocess
import sys

import numpy as np
import pytest
from conftest import MESHES, REPO, require

dolfinx = require("dolfinx")

from mpi4py import MPI  # noqa: E402

from h3d_fenicsx.fem.biaxial import BiaxialSettings, run_biaxial  # noqa: E402
from h3d_fenicsx.law.h3d import H3DMaterial  # noqa: E402
from h3d_fenicsx.law.parameters import default_parameters  # noqa: E402
from h3d_fenicsx.point import laboratory  # noqa: E402
from h3d_fenicsx.point.plane_strain import presheared_state  # noqa: E402

P0 = 200e3


def _material():
    return H3DMaterial(default_parameters().with_overrides(orientations="turned:8x8x8+sym",
                                                           substeps=1))


@pytest.fixture(scope="module")
def states():
    m = _material()
    iso = laboratory.isotropic_compression(m, P0, 20, axis="x2")
    return iso.state, presheared_state(m, iso.state, P0, 1e-3, strain=iso.end_strain)


def _with_weak_zone(states):
    dense, weak = states

    def initial_state(spec):
        full = np.repeat(dense, spec.operator.n_points, axis=0)
        full[spec.points_in_disc((0.0, 0.05), 0.015)] = weak[0]
        return full

    return initial_state


@pytest.mark.skipif(MPI.COMM_WORLD.size == 1, reason="mpi: compares 1 rank with the MPI run")
def test_weakened_specimen_one_rank_equals_two_ranks(comm, states):
    # Not homogeneous: the weaker zone localises the buckling. The
    # same history to 1e-8 up to the peak, the force within 1e-4 after it.
    settings = BiaxialSettings(nx=2, ny=4, D=100.0, final_axial_strain=0.03,
                               axial_step=1e-3, step_growth=1.0, min_axial_step=1e-5)
    par, _, _ = run_biaxial(comm, settings, _material(), _with_weak_zone(states))
    ser, _, _ = run_biaxial(MPI.COMM_SELF, settings, _material(), _with_weak_zone(states))
    assert len(par["q"]) == len(ser["q"])
    k = int(np.argmax(ser["q"]))
    assert 0 < k < len(ser["q"]) - 1  # the run goes past the peak
    for key in ("d_eps_a", "newton_iterations", "events"):
        np.testing.assert_array_equal(par[key][: k + 1], ser[key][: k + 1], err_msg=key)
    for key in ("q", "eps_v", "sigma_zz_avg", "avg_void_ratio"):
        floor = P0 if key in ("q", "sigma_zz_avg") else 1e-4
        np.testing.assert_allclose(par[key][: k + 1], ser[key][: k + 1], rtol=1e-8,
                                   atol=1e-8 * floor, err_msg=key)
    np.testing.assert_allclose(par["force"], ser["force"], rtol=1e-4, atol=1e-4 * P0 * 0.05)


def _demo(tmp_path, *args, timeout=300):
    command = [sys.executable, str(REPO / "demos" / "biaxial.py"), "--output",
               str(tmp_path), *args]
    return subprocess.run(command, capture_output=True, text=True, timeout=timeout)


@pytest.mark.skipif(MPI.COMM_WORLD.size > 1, reason="mpi: runs the demo in a subprocess")
@pytest.mark.parametrize("args, message", [
    (["--D", "-1"], "D = -1.0 N is not allowed"),
    (["--mesh", str(MESHES / "cylinder_n2.msh")], "its dimension is 3"),
    (["--imperfection", "60,50,5,0.05"], "imperfection = '60,50,5,0.05' is not allowed"),
    (["--e0-field", "random:0.6"], "e0 field = 'random:0.6' is not allowed"),
    (["--zones", "1:0.7"], "zones = '1:0.7' is not allowed without --mesh"),
    (["--zones", "a:0.7"], "zones = 'a:0.7' is not allowed: give TAG:E0"),
    (["--imperfection", "0,50,8,0.7"], "at the point ("),
    (["--p0", "0"], "p0 = 0.0 kPa"),
])
def test_demo_rejects_bad_input(tmp_path, args, message):
    result = _demo(tmp_path, "--quick", *args)
    assert result.returncode == 2, result.stdout + result.stderr
    lines = result.stdout.strip().splitlines()
    assert message in lines[-1] and len(lines) == 1  # one line, before any work


@pytest.mark.slow
@pytest.mark.skipif(MPI.COMM_WORLD.size > 1, reason="mpi: runs the demo in a subprocess")
def test_quick_demo_runs_past_the_peak(tmp_path):
    result = _demo(tmp_path, "--quick", "--final-strain", "4")
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    fd = np.genfromtxt(tmp_path / "force_displacement.csv", delimiter=",", names=True)
    # The platen force over the width is the axial stress: F / W = q + p0.
    np.testing.assert_allclose(fd["force_N_per_m"] / 0.05, fd["q_Pa"] + P0, rtol=1e-12)
    np.testing.assert_allclose(fd["top_displacement_mm"], 100 * fd["eps_a"], rtol=1e-12)
    assert np.isclose(fd["eps_a"][-1], 0.04)
    k = int(np.argmax(fd["q_Pa"]))
    assert 0 < k < len(fd["q_Pa"]) - 1 and fd["q_Pa"][-1] < 0.95 * fd["q_Pa"][k]
    for name in ("history.csv", "fields.xdmf", "fields.h5", "band.json", "force_displacement.png",
                 "history.png", "fields_end.png"):
        assert (tmp_path / name).is_file()


@pytest.mark.skipif(MPI.COMM_WORLD.size > 1, reason="mpi: a serial computation on arrays")
def test_band_measure_finds_a_known_band():
    from h3d_fenicsx.fem.band import measure_band

    # A Gaussian band at 55 degrees through the centre: FWHM = 2 sqrt(2 ln 2) sigma.
    x, y = np.meshgrid(np.arange(0.0005, 0.05, 0.001), np.arange(0.0005, 0.1, 0.001))
    points = np.column_stack([x.ravel(), y.ravel()])
    t = np.radians(55.0)
    s = (points - [0.025, 0.05]) @ np.array([-np.sin(t), np.cos(t)])
    sigma = 0.003
    values = 0.02 + 0.3 * np.exp(-0.5 * (s / sigma) ** 2)
    band = measure_band(points, values, h=0.001)
    assert abs(band.angle_deg - 55.0) <= 1.0
    fwhm = 2 * np.sqrt(2 * np.log(2)) * sigma
    assert abs(band.width - fwhm) <= 0.1 * fwhm, (band.width, fwhm)
    assert abs(band.base - 0.02) < 0.01 and band.peak > 0.25 and band.found
    # A uniform field along the bottom (a diffuse zone, no inclined band) is not one.
    flat = measure_band(points, 0.02 + 0.3 * np.exp(-points[:, 1] / 0.01), h=0.001)
    assert not flat.found


@pytest.mark.slow
@pytest.mark.skipif(MPI.COMM_WORLD.size > 1, reason="mpi: runs mpirun itself")
def test_quick_demo_one_rank_equals_two_ranks(tmp_path):
    # The regularised biaxial --quick on 1 and 2 ranks, to 1e-8 up to
    # the peak, the force within 1e-4 after it, and the same band (the --quick mesh is
    # fine enough for the default D's band to form: this must not pass without one).
    runs = {}
    for ranks in (1, 2):
        out = tmp_path / f"r{ranks}"
        command = [sys.executable, str(REPO / "demos" / "biaxial.py"), "--quick",
                   "--write-every", "0", "--output", str(out)]
        if ranks > 1:
            command = ["mpirun", "-n", str(ranks), *command]
        result = subprocess.run(command, capture_output=True, text=True, timeout=600)
        assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
        runs[ranks] = (np.genfromtxt(out / "history.csv", delimiter=",", names=True),
                       (out / "band.json").read_text())
    (one, band1), (two, band2) = runs[1], runs[2]
    assert len(one) == len(two)
    k = int(np.argmax(one["q"]))
    assert 0 < k < len(one) - 1
    for key in ("d_eps_a", "newton_iterations", "events"):
        np.testing.assert_array_equal(one[key][: k + 1], two[key][: k + 1], err_msg=key)
    np.testing.assert_allclose(one["q"][: k + 1], two["q"][: k + 1], rtol=1e-8, atol=1e-8 * P0)
    np.testing.assert_allclose(one["force"], two["force"], rtol=1e-4, atol=1e-4 * P0 * 0.05)
    b1, b2 = json.loads(band1), json.loads(band2)
    assert b1["band_found"] and b2["band_found"], (band1, band2)
    # the same band: inclination, position (offset of its line), width and peak
    assert b1["band_angle_deg"] == b2["band_angle_deg"]
    assert abs(b1["band_offset_mm"] - b2["band_offset_mm"]) <= 0.1 * b1["h_mm"]
    assert b1["band_width_mm"] == pytest.approx(b2["band_width_mm"], rel=1e-3)
    assert b1["peak_eps_d"] == pytest.approx(b2["peak_eps_d"], rel=1e-3)
    assert b1["median_eps_d"] == pytest.approx(b2["median_eps_d"], rel=1e-3)


@pytest.mark.skipif(MPI.COMM_WORLD.size > 1, reason="mpi: a serial computation on arrays")
def test_theory_angles_from_a_known_peak():
    from h3d_fenicsx.fem.band import theory_angles

    # plane strain, p0 = 200 kPa: phi = 40 deg at the peak means q = 2 p0 sin / (1 - sin);
    # a dilatancy angle of 10 deg: d eps_v = -sin psi (d eps_1 - d eps_3), d eps_3 =
    # d eps_v - d eps_1, so d eps_v = -2 s d eps_1 / (1 - s)
    s_phi, s_psi = np.sin(np.radians(40.0)), np.sin(np.radians(10.0))
    q_peak = 2 * P0 * s_phi / (1 - s_phi)
    d1 = 1e-3
    history = {"q": np.array([0.0, 0.9 * q_peak, q_peak, 0.95 * q_peak]),
               "eps_a": np.array([0.0, 0.01, 0.011, 0.012]),
               "eps_v": np.array([0.0, 0.001, 0.001 - 2 * s_psi * d1 / (1 - s_psi), 0.0])}
    history["eps_v"][3] = history["eps_v"][2] + (history["eps_v"][2] - history["eps_v"][1])
    a = theory_angles(history, P0)
    assert a["phi_peak_deg"] == pytest.approx(40.0, abs=1e-9)
    assert a["psi_peak_deg"] == pytest.approx(10.0, abs=1e-9)
    assert a["coulomb_deg"] == pytest.approx(65.0) and a["roscoe_deg"] == pytest.approx(50.0)
    assert a["arthur_deg"] == pytest.approx(57.5)


@pytest.mark.slow
@pytest.mark.skipif(MPI.COMM_WORLD.size > 1, reason="mpi: runs the demo in a subprocess")
def test_demo_interrupted_and_continued_equals_the_uninterrupted_run(tmp_path):
    # Exit status 3 and the command that continues the run; the continued history equals
    # the uninterrupted one as written (every column but the wall time).
    import os
    import shlex

    args = ["--quick", "--nx", "2", "--imperfection", "25,50,20,0.05", "--final-strain", "1.2",
            "--write-every", "0"]
    full = _demo(tmp_path / "full", *args)
    assert full.returncode == 0, full.stdout[-3000:] + full.stderr[-3000:]
    env = dict(os.environ, H3D_TEST_INTERRUPT_AT_STEP="3")
    cut = subprocess.run([sys.executable, str(REPO / "demos" / "biaxial.py"), "--output",
                          str(tmp_path / "cut"), *args], capture_output=True, text=True,
                         timeout=300, env=env)
    assert cut.returncode == 3, cut.stdout[-3000:] + cut.stderr[-3000:]
    line = next(x for x in cut.stdout.splitlines() if x.startswith("continue with: "))
    command = shlex.split(line.removeprefix("continue with: "))
    assert command[0] == "python" and command[-2:] == ["--restart", str(tmp_path / "cut")]
    rest = subprocess.run([sys.executable, *command[1:]], capture_output=True, text=True,
                          timeout=300, cwd=REPO)
    assert rest.returncode == 0, rest.stdout[-3000:] + rest.stderr[-3000:]
    assert "continuing from the checkpoint of step 3" in rest.stdout
    a = np.genfromtxt(tmp_path / "full" / "history.csv", delimiter=",", names=True)
    b = np.genfromtxt(tmp_path / "cut" / "history.csv", delimiter=",", names=True)
    assert len(a) == len(b) > 5
    for key in a.dtype.names:
        if key != "wall_s":
            np.testing.assert_array_equal(a[key], b[key], err_msg=key)
    for name in ("band.json", "fields_end.png", "fields_restart1.xdmf"):
        assert (tmp_path / "cut" / name).is_file(), name
    # a folder without a checkpoint, or another run's: exit 2 with one line
    for folder, extra, message in [(tmp_path, [], "holds no complete checkpoint"),
                                   (tmp_path / "cut", ["--D", "7"], "another settings (D)")]:
        bad = _demo(tmp_path / "x", *args, *extra, "--restart", str(folder))
        assert bad.returncode == 2, bad.stdout + bad.stderr
        lines = bad.stdout.strip().splitlines()
        assert message in lines[-1] and lines[-1].startswith("error: "), lines


@pytest.mark.slow
@pytest.mark.skipif(MPI.COMM_WORLD.size > 1, reason="mpi: runs the study in a subprocess")
def test_study_resumes_an_interrupted_run_and_keeps_finished_ones(tmp_path):
    import os

    study = [sys.executable, str(REPO / "demos" / "biaxial_d_study.py"), "--nx", "2", "--D",
             "50", "--final-strain", "1", "--output", str(tmp_path / "runs"), "--table",
             str(tmp_path / "table.csv")]

    def run(*extra, env=None):
        return subprocess.run([*study, *extra], capture_output=True, text=True, timeout=600,
                              env=dict(os.environ, **(env or {})))

    cut = run(env={"H3D_TEST_INTERRUPT_AT_STEP": "2"})  # as if the run got SIGTERM
    assert cut.returncode == 1 and "was interrupted" in cut.stdout and "--resume" in cut.stdout
    resumed = run("--resume")
    assert resumed.returncode == 0, resumed.stdout[-3000:] + resumed.stderr[-3000:]
    assert "continuing from" in resumed.stdout
    log = (tmp_path / "runs" / "nx2_D50.log").read_text()
    assert "continuing from the checkpoint of step 2" in log and log.count("wall_s=") == 2
    kept = run("--resume")
    assert kept.returncode == 0 and "done before" in kept.stdout
    rows = np.genfromtxt(tmp_path / "table.csv", delimiter=",", names=True, dtype=None,
                         encoding=None)
    assert rows["status"] == "done" and np.isclose(rows["final_eps_a"], 0.01)
    other = run("--resume", "--diagonal", "crossed")
    assert other.returncode == 1 and "cannot resume nx = 2, D = 50 N" in other.stdout
