"""The oedometric test controlled by the vertical stress, and the KFS oedometer files.

Physics checked: with linear elasticity the sigma_v-controlled path is exact (constrained
modulus, K0 = nu/(1-nu), unloading retraces loading); the reader gives the numbers of
the data's own README; with the 3D-H law and the shipped Karlsruhe fine sand file the
model starts at the laboratory void ratio at 25 kPa and every branch ends on its target;
the calibration's objective of an oedometric test vanishes on the model's own curve and
not on another law's; bad input exits 2 with one line.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from h3d_fenicsx.law.elastic import LinearElastic
from h3d_fenicsx.law.parameters import H3DParameters
from h3d_fenicsx.point import labdata
from h3d_fenicsx.point.driver import DriverError, DriverOptions
from h3d_fenicsx.point.oedometer import branch_changes, oedometric_sigma_v

DATA = Path(__file__).resolve().parent / "data" / "kfs_oedometer"
KFS = Path(__file__).resolve().parent.parent / "h3d_fenicsx" / "data" / "karlsruhe-fine-sand.toml"
FAST = "axisym:16x16+sym"
E, NU = 80e6, 0.3
E_OED = E * (1 - NU) / ((1 + NU) * (1 - 2 * NU))
K0 = NU / (1 - NU)

#: The README's table: e0 (first row), loading de 25 -> 400 kPa, unloading de 400 -> 25
#: kPa, recovered fraction (3 / 4 / 4 / 2 decimals).
README = {"OE1": (1.039, 0.0419, 0.0063, 0.15), "OE4": (0.971, 0.0296, 0.0066, 0.22),
          "OE8": (0.833, 0.0177, 0.0060, 0.34), "OE12": (0.721, 0.0092, 0.0037, 0.40)}


# -- linear elasticity: the exact answers ----------------------------------------------


@pytest.mark.parametrize("axis, axisymmetric", [("x1", True), ("x3", False)])
def test_elastic_oedometer_is_exact(axis, axisymmetric):
    """K0 start from zero: eps_a = sigma_v / E_oed, K0 = nu/(1-nu) at every step, the
    unloading branch retraces the loading one, each branch ends on its target."""
    opt = DriverOptions(axisymmetric=axisymmetric)
    r = oedometric_sigma_v(LinearElastic(E, NU), [400e3, 25e3, 400e3], axis=axis, options=opt)
    sv = r.sigma_v_kpa * 1e3
    assert np.max(np.abs(r.eps_a_pct / 100 - sv / E_OED)) <= 1e-9 * (400e3 / E_OED)
    assert np.max(np.abs(r.k0[1:] - K0)) <= 1e-9
    ends = r.at_branch_ends()
    np.testing.assert_allclose(sv[ends], [25e3, 400e3, 25e3, 400e3], rtol=1e-9)
    # unloading retraces loading: the same strain at the same stress
    load, unload = r.branch <= 1, r.branch == 2  # the start leads into the loading
    back = np.interp(sv[unload], sv[load], r.eps_a_pct[load])
    assert np.max(np.abs(back - r.eps_a_pct[unload])) <= 1e-9 * r.eps_a_pct.max()
    # the ln sigma_v steps: at most 0.05, the lateral strains zero
    step = np.abs(np.diff(np.log(sv[r.branch >= 1])))
    assert step.max() <= 0.05 + 1e-12
    lat = [i for i in range(3) if i != "x1 x2 x3".split().index(axis)]
    assert np.max(np.abs(r.results.strain[:, lat])) == 0.0


def test_elastic_isotropic_start_then_ring():
    """Isotropic start to 25 kPa, then the ring: d eps_a = d sigma_v / E_oed and
    d sigma_h = K0 d sigma_v from the start on."""
    r = oedometric_sigma_v(LinearElastic(E, NU), [400e3], start="isotropic",
                           options=DriverOptions(axisymmetric=True))
    assert r.k0[0] == pytest.approx(1.0, abs=1e-12)  # the isotropic state at 25 kPa
    dsv = (r.sigma_v_kpa - 25.0) * 1e3
    deps = (r.eps_a_pct - r.eps_a_pct[0]) / 100
    assert np.max(np.abs(deps - dsv / E_OED)) <= 1e-9 * deps.max()
    assert np.max(np.abs((r.sigma_h_kpa - 25.0) * 1e3 - K0 * dsv)) <= 1e-9 * 400e3


@pytest.mark.parametrize("call, message", [
    (lambda m: oedometric_sigma_v(m, [400e3, -1.0]), "sigma_v = -1.0"),
    (lambda m: oedometric_sigma_v(m, [25e3]), "repeats"),
    (lambda m: oedometric_sigma_v(m, [400e3], start="cap"), "start = 'cap'"),
    (lambda m: oedometric_sigma_v(m, [400e3], d_ln_sigma=0.0), "d_ln_sigma = 0.0"),
    (lambda m: oedometric_sigma_v(m, [400e3], sigma_start=math.nan), "sigma_start = nan"),
])
def test_oedometer_bad_input(call, message):
    with pytest.raises(DriverError, match=message.replace("(", r"\(")):
        call(LinearElastic(E, NU))


# -- the command line ------------------------------------------------------------------


def test_cli_oedometric_by_sigma_v(tmp_path):
    from h3d_fenicsx.point import cli

    out = tmp_path / "oed"
    assert cli.main(["oedometric", "--material", "elastic", "--young", f"{E:g}", "--poisson",
                     f"{NU:g}", "--sigma-v", "25,400,25,400", "--out", str(out),
                     "--no-png"]) == 0
    data = np.genfromtxt(out.with_suffix(".csv"), delimiter=",", names=True)
    assert np.max(np.abs(data["eps_a_pct"] / 100 - data["sigma_v_kPa"] * 1e3 / E_OED)) < 1e-12
    assert np.max(np.abs(data["K0"][1:] - K0)) < 1e-9
    assert list(np.unique(data["branch"])) == [0, 1, 2, 3]


@pytest.mark.parametrize("argv, message", [
    (["oedometric"], "--sigma-v is missing: the test is now controlled by the vertical"),
    (["oedometric", "--eps-max", "0.01", "--d-eps", "1e-4"], "--eps-max does not apply"),
    (["oedometric", "--p0", "100e3", "--sigma-v", "25,400"], "--p0 does not apply"),
    (["oedometric", "--sigma-v", "25,-4"], "sigma_v = -4.0 kPa"),
    (["oedometric", "--sigma-v", "25,four"], "'25,four' is not understood"),
    (["oedometric", "--sigma-v", "25,400,400"], "400 kPa repeats"),
    (["oedometric", "--sigma-v", "25,400", "--d-ln-sigma", "2"], "d_ln_sigma = 2.0"),
    (["drained", "--sigma-v", "25,400"], "--sigma-v is not allowed with 'drained'"),
])
def test_cli_oedometric_bad_input_one_line(argv, message, capsys, tmp_path):
    from h3d_fenicsx.point import cli

    code = cli.main([*argv, "--material", "elastic", "--out", str(tmp_path / "x")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and message in err[0], err
    assert not (tmp_path / "x.csv").exists()


# -- the laboratory files --------------------------------------------------------------


@pytest.mark.parametrize("name", sorted(README))
def test_reader_gives_the_readme_numbers(name):
    t = labdata.read_test(DATA / f"{name}.dat", fmt="kfs-oedometer")
    e_first, de_load, de_unload, recovered = README[name]
    assert t.kind == "oedometric" and t.n_readings == 84  # 28 readings per branch
    # the reading repeated at each turn stays on the branch it ends
    assert list(np.bincount(t.branch)[1:]) == [29, 28, 27]
    assert t.sigma_v[0] == 0.0 and t.sigma_v[-1] == pytest.approx(407e3, abs=0.5e3)
    assert t.e[0] == pytest.approx(e_first, abs=5e-4)
    assert t.eps_a[0] == 0.0 and np.array_equal(t.eps_v, t.eps_a)
    got = branch_changes(t.sigma_v / 1e3, t.e, t.branch)
    assert got[0] == pytest.approx(de_load, abs=5e-5)
    assert got[1] == pytest.approx(de_unload, abs=5e-5)
    assert got[2] == pytest.approx(recovered, abs=5e-3)
    assert t.p0 == 25e3  # the start of the comparison, e0 = e there on first loading
    first = (t.branch == 1) & (t.sigma_v >= 20e3) & (t.sigma_v <= 30e3)
    assert min(t.e[first]) < t.e0 < max(t.e[first])


def _write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


HEAD = "sigma1   eps1   Void ratio\n[kPa]    [%]    [-]\n\n"


@pytest.mark.parametrize("body, message", [
    ("0 0 0.8 1\n30 1 0.79 1\n", "4 columns, expected 3"),
    ("0 0 0.8\n30 x 0.79\n", "'x' is not a number"),
    ("30 0 0.8\n400 1 0.79\n", "does not pass sigma_v = 25 kPa"),
    ("0 0 0.8\n-30 1 0.79\n", "sigma_v = -30000 Pa"),
    ("0 0 0.8\n30 1\n", "2 columns, the first reading has 3"),
])
def test_malformed_oedometer_file_is_one_line(tmp_path, body, message):
    f = _write(tmp_path / "bad.dat", HEAD + body)
    with pytest.raises(labdata.LabDataError, match=message):
        labdata.read_test(f, fmt="kfs-oedometer")


def _calibrate(argv, tmp_path, capsys, plots=False):
    pytest.importorskip("scipy")
    from h3d_fenicsx.point.calibrate import cli

    code = cli.main([*argv, "--fit", "phi_g", "--out", str(tmp_path / "out"), "--quiet",
                     *([] if plots else ["--no-plots"])])
    return code, capsys.readouterr().err.strip().splitlines()


@pytest.mark.parametrize("extra, message", [
    (["--format", "kfs-oedometer", "--type", "drained"], "test type 'drained' is not allowed"),
    (["--format", "kfs", "--type", "oedometric"], "not in the kfs format"),
    (["--format", "csv", "--type", "oedometric", "--columns", "p=1,e=3"],
     "now controlled and compared by the vertical stress"),
])
def test_calibrate_bad_oedometric_input_one_line(extra, message, tmp_path, capsys):
    code, err = _calibrate([str(DATA / "OE8.dat"), *extra], tmp_path, capsys)
    assert code == 2 and len(err) == 1 and message in err[0], err


def test_manifest_of_the_old_p_based_type_is_refused(tmp_path, capsys):
    csv = _write(tmp_path / "old.csv", "p,eps_v\n100,0\n200,0.5\n400,1.0\n")
    man = _write(tmp_path / "m.toml", f'[[test]]\nfile = "{csv.name}"\ntype = "oedometric"\n'
                 'e0 = 0.8\n')
    code, err = _calibrate([str(man)], tmp_path, capsys)
    assert code == 2 and len(err) == 1, err
    assert "oedometric tests are now controlled and compared by the vertical stress" in err[0]


def test_manifest_of_a_kfs_oedometer_file(tmp_path):
    man = _write(tmp_path / "m.toml", f'[[test]]\nfile = "{DATA / "OE4.dat"}"\n'
                 'format = "kfs-oedometer"\n')
    (t,) = labdata.read_manifest(man)
    assert t.kind == "oedometric" and t.e[0] == pytest.approx(README["OE4"][0], abs=5e-4)


# -- the 3D-H law: the start, the branches, the objective --------------------------------


@pytest.fixture(scope="module")
def kfs_params():
    return H3DParameters.from_toml(KFS)


def _oedometer_target(path):
    pytest.importorskip("scipy")
    from h3d_fenicsx.point import calibrate as cal

    t = labdata.read_test(path, fmt="kfs-oedometer")
    opts = cal.ObjectiveOptions()
    tg = cal.prepare_target(t, opts)
    return t, tg, cal.run_spec(tg, opts, cal.FitSettings(), orientations=FAST)


def test_h3d_starts_at_the_lab_e_at_25_kpa_and_reaches_the_targets(kfs_params):
    from h3d_fenicsx.point import calibrate as cal

    t, tg, spec = _oedometer_target(DATA / "OE8.dat")
    assert spec.sigma_v == (407089.0, 25e3, 407089.0) and spec.p0 == 25e3
    run = cal.simulate(spec, kfs_params.to_dict())
    assert run["error"] is None and run["failed"] is None and run["domain"] is None
    b, sv, e = run["branch"], run["sigma_v"], run["e"]
    start = np.flatnonzero(b == 0)[-1]
    assert sv[start] == pytest.approx(25e3, rel=1e-6)
    assert e[start] == pytest.approx(t.e0, abs=1e-6)  # the lab's e at 25 kPa
    ends = np.flatnonzero(np.r_[b[1:] != b[:-1], True])[1:]
    np.testing.assert_allclose(sv[ends], spec.sigma_v, rtol=1e-6)
    # the sand compresses on loading, swells on unloading, and ends below its start
    assert e[ends[0]] < e[start] < e[ends[1]] + 0.02 and e[ends[1]] > e[ends[0]]
    assert e[ends[2]] < e[ends[1]]


def test_objective_zero_on_the_model_own_curve(kfs_params, tmp_path):
    """The model's own run written as a kfs-oedometer file, read back and compared with a
    new run at the same parameters: zero; at another law: positive."""
    from h3d_fenicsx.point import calibrate as cal

    _, _, spec = _oedometer_target(DATA / "OE12.dat")
    run = cal.simulate(spec, kfs_params.to_dict())
    # the first reading is the unloaded state: zero to round-off of the stress-free
    # meso-structures (a laboratory file holds no tension)
    rows = "\n".join(f"{max(s, 0.0) / 1e3:.17g}\t{100 * a:.17g}\t{e:.17g}"
                     for s, a, e in zip(run["sigma_v"], run["eps_a"], run["e"], strict=True))
    own = _write(tmp_path / "own.dat", HEAD + rows + "\n")
    t, tg, spec2 = _oedometer_target(own)
    assert spec2.sigma_v == pytest.approx(spec.sigma_v, rel=1e-8)  # the Newton tolerance
    assert len(tg.x) > 100 and set(np.unique(tg.branch)) == {1, 2, 3}
    cur = cal.model_curve(cal.simulate(spec2, kfs_params.to_dict()), "engineering")
    r = cal.residuals(tg, cur)
    assert np.sum(tg.weights) == pytest.approx(1.0)
    assert np.max(np.abs(r)) < 1e-6
    other = kfs_params.with_overrides(kn=0.7 * kfs_params.kn)
    r2 = cal.residuals(tg, cal.model_curve(cal.simulate(spec2, other.to_dict()), "engineering"))
    assert np.sum(r2 * r2) > 1e-3
    errs = cal.test_errors(tg, cur)
    assert errs["de_load_ratio"] == pytest.approx(1.0, abs=1e-6)


def test_calibrate_runs_an_oedometric_test_end_to_end(tmp_path, capsys):
    """h3d-calibrate on OE12 (one evaluation): the report gives the oedometer's measures,
    the laboratory's those of the data's README."""
    code, err = _calibrate([str(DATA / "OE12.dat"), "--format", "kfs-oedometer", "--params",
                            str(KFS), "--orientations", FAST, "--max-evals", "1", "--no-check",
                            "--jobs", "1"], tmp_path, capsys, plots=True)
    assert code == 0, err
    md = (tmp_path / "out" / "report.md").read_text()
    (row,) = [ln for ln in md.splitlines() if ln.startswith("| OE12 |")]
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert float(cells[3]) == pytest.approx(README["OE12"][1], abs=1e-4)  # de lab
    assert float(cells[6]) == pytest.approx(README["OE12"][3], abs=0.01)  # recovered lab
    assert 0.0 < float(cells[5]) < 2.0 and (tmp_path / "out" / "OE12.png").stat().st_size > 1000


def test_cli_oedometric_h3d_reaches_the_targets(tmp_path):
    from h3d_fenicsx.point import cli

    out = tmp_path / "h3d"
    assert cli.main(["oedometric", "--params", str(KFS), "--orientations", FAST, "--sigma-v",
                     "25,200,50,200", "--out", str(out), "--no-png"]) == 0
    d = np.genfromtxt(out.with_suffix(".csv"), delimiter=",", names=True)
    ends = np.flatnonzero(np.r_[d["branch"][1:] != d["branch"][:-1], True])
    np.testing.assert_allclose(d["sigma_v_kPa"][ends], [25, 200, 50, 200], rtol=1e-6)
    assert np.max(np.abs(d["eps_a_pct"] - 100 * d["eps_v"])) < 1e-12  # the ring
    assert np.all(d["K0"][ends[1:]] < 1.0) and d["K0"][ends[2]] > d["K0"][ends[1]]


def test_branch_changes_accept_a_branch_ending_at_the_driver_tolerance():
    # A model branch meets its target to the driver's relative tolerance (1e-8): 3 mPa short
    # of 400 kPa and of 25 kPa it still reaches them; 1 Pa short (4e-5 of 25 kPa) it does not.
    sv = np.array([25.0, 100.0, 400.0 - 3e-6, 100.0, 25.0 + 3e-6])
    e = np.array([0.90, 0.88, 0.86, 0.862, 0.865])
    b = np.array([1, 1, 1, 2, 2])
    de_load, de_unload, rec = branch_changes(sv, e, b)
    assert de_load == pytest.approx(0.04, abs=1e-9) and de_unload == pytest.approx(0.005, abs=1e-9)
    assert rec == pytest.approx(0.125, abs=1e-7)
    sv[-1] = 25.001
    assert math.isnan(branch_changes(sv, e, b)[1])
