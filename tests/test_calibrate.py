"""Tests of the calibration (``h3d-calibrate``: h3d_fenicsx.point.calibrate and .labdata).

The synthetic laboratory tests in ``tests/data`` were made by the package's own drivers
with known parameters (``tests/data/make_synthetic.py`` says how): drained triaxial
tests at 100, 200 and 400 kPa, 1 % noise, in the kfs format. The fast files use the same
orientation set and increments as the fits below (axisym:32x32+sym, 1e-3), so that the
round trip tests the calibration, not the discretisation; the slow study fits the files
made with the default set at 1e-4 increments.
"""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
import tomllib
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path

import numpy as np
import pytest
from conftest import require

require("scipy")  # the optimiser (skipped on a host without it, never in the image)

from h3d_fenicsx.law.parameters import H3DParameters, default_parameters  # noqa: E402
from h3d_fenicsx.point import calibrate as cal  # noqa: E402
from h3d_fenicsx.point import labdata  # noqa: E402
from h3d_fenicsx.point.calibrate import runs as cal_runs  # noqa: E402

pytestmark = pytest.mark.serial

DATA = Path(__file__).resolve().parent / "data"
sys.path.insert(0, str(DATA))
import make_synthetic as syn  # noqa: E402

SYN = [DATA / f"synthetic_p{p:.0f}.dat" for p in syn.PRESSURES_KPA]
FIT = "kn_over_r_g,kt_over_kn,phi_g"
#: The model of the synthetic files: fast set, uniform increments.
FAST = ["--orientations", syn.FAST_SET, "--d-eps", f"{syn.FAST_D_EPS:g}", "--eps-start", "0"]
#: A short fit (the equality tests): one test to 4 %, two least-squares evaluations.
SHORT = FAST + ["--eps-range", "0:0.04", "--max-evals", "2", "--no-check", "--no-plots",
                "--quiet"]


def write_start(path: Path, factor: float) -> Path:
    """A start file with the three fitted parameters ``factor`` times the truth."""
    base = default_parameters()
    p = base.with_overrides(kn=factor * syn.TRUE["kn_over_r_g"] * base.r_g,
                            kt_over_kn=factor * syn.TRUE["kt_over_kn"],
                            phi_g=factor * syn.TRUE["phi_g"])
    lines = [f"{k} = {v!r}" if not isinstance(v, str) else f'{k} = "{v}"'
             for k, v in p.to_dict().items() if v is not None and k != "kt"]
    path.write_text("\n".join(lines) + "\n")
    return path


def read_report(out: Path) -> dict[str, dict[str, str]]:
    import csv

    with (out / "report.csv").open() as f:
        rows = list(csv.DictReader(f))
    return {f"{r['row']}:{r['name']}": r for r in rows}


# -- reading laboratory files --------------------------------------------------------------


def test_kfs_file_first_row_gives_p0_and_e0():
    t = labdata.read_test(SYN[0])
    raw = SYN[0].read_bytes()
    assert b"\r\n" in raw  # CRLF as the database's files
    first = [float(v) for v in raw.split(b"\r\n")[3].split(b"\t")]
    assert t.kind == "drained" and t.name == "synthetic_p100"
    assert t.e0 == first[4]
    assert t.p0 == pytest.approx(1e3 * (first[6] - first[5] / 3.0), rel=1e-12)
    assert t.eps_a[0] == 0.0 and np.all(np.diff(t.eps_a) > 0)
    np.testing.assert_array_equal(t.q[:3], 1e3 * np.array(
        [float(r.split(b"\t")[5]) for r in raw.split(b"\r\n")[3:6]]))
    assert np.max(t.eps_a) == pytest.approx(syn.EPS_MAX, abs=1e-3)  # percent -> fraction


def write_csv_copy(src: Path, dst: Path) -> Path:
    """The readings of a kfs file as CSV: other order, fractions and Pa, exact values."""
    rows = [ln.split("\t") for ln in src.read_text().splitlines()[3:] if ln.strip()]
    with dst.open("w") as f:
        f.write("# converted from the kfs file\n")
        f.write("q_Pa,void,ea,epsv_frac,p_Pa\n")
        for r in rows:
            v = [float(x) for x in r]
            f.write(",".join(repr(x) for x in (v[5] * 1e3, v[4], v[0] * 1e-2, v[1] * 1e-2,
                                                v[6] * 1e3)) + "\n")
    return dst


def test_csv_with_column_mapping_equals_the_kfs_file(tmp_path):
    kfs = labdata.read_test(SYN[1])
    c = write_csv_copy(SYN[1], tmp_path / "copy.csv")
    t = labdata.read_test(c, columns="eps_a=ea,eps_v=4,q=q_Pa,p=5,e=void",
                          units="fraction,Pa")
    for k in ("eps_a", "eps_v", "q", "p", "e"):
        np.testing.assert_array_equal(getattr(t, k), getattr(kfs, k))
    assert (t.p0, t.e0) == (kfs.p0, kfs.e0)


def test_envelope_drops_loops_pauses_and_repeats():
    x = np.array([0.0, 0.1, 0.2, 0.15, 0.1, 0.18, 0.2, 0.21, 0.21, 0.3])
    np.testing.assert_array_equal(labdata.monotonic_envelope(x), [0, 1, 2, 7, 9])


# -- robustness of the objective -------------------------------------------------------------


def with_loop_and_pause(src: Path, dst: Path) -> Path:
    """A copy of a kfs file with an unload-reload loop and a pause inserted."""
    lines = src.read_text().splitlines()
    head, rows = lines[:3], [ln.split("\t") for ln in lines[3:] if ln.strip()]
    k = int(np.searchsorted([float(r[0]) for r in rows], 4.0))  # at 4 % axial strain
    ea, ev, q, p = (float(rows[k][j]) for j in (0, 1, 5, 6))
    loop = []
    for s in np.concatenate([np.linspace(1, 0, 8), np.linspace(0, 1, 8)[1:]]):
        # unload by 0.3 % axial strain to 30 % of q and reload (stiff, with hysteresis)
        de = 0.3 * (1 - s)
        qq = q * (0.3 + 0.7 * s) - 5.0 * (1 - s)
        loop.append([ea - de, ev - 0.02 * (1 - s), 0, 0, 0, qq, p - (q - qq) / 3, qq / p])
    m = int(np.searchsorted([float(r[0]) for r in rows], 8.0))
    ea2, q2 = float(rows[m][0]), float(rows[m][5])
    pause = [[ea2, float(rows[m][1]), 0, 0, 0, q2 * (1 - 0.01 * i), float(rows[m][6]), 1.0]
             for i in range(1, 6)]  # creep pause: q relaxes at constant strain
    out = rows[:k + 1] + [[f"{v:.9g}" for v in r] for r in loop] + rows[k + 1:m + 1] \
        + [[f"{v:.9g}" for v in r] for r in pause] + rows[m + 1:]
    dst.write_text("\r\n".join(head + ["\t".join(r) for r in out]) + "\r\n")
    return dst


def test_unload_reload_loop_and_pause_do_not_change_the_objective(tmp_path):
    loop = with_loop_and_pause(SYN[0], tmp_path / "synthetic_p100.dat")
    clean_t, loop_t = labdata.read_test(SYN[0]), labdata.read_test(loop)
    assert loop_t.n_readings == clean_t.n_readings + 20
    opts = cal.ObjectiveOptions(eps_range=(0.0, 0.10))
    a, b = cal.prepare_target(clean_t, opts), cal.prepare_target(loop_t, opts)
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.weights, b.weights)
    for k in a.values:
        np.testing.assert_array_equal(a.values[k], b.values[k])
    # the same objective at two parameter sets (a fit only sees the objective)
    base = default_parameters()
    fit = cal.make_fit_parameters(FIT.split(","), {}, base)
    settings = cal.FitSettings(orientations=syn.FAST_SET, d_eps=syn.FAST_D_EPS, eps_start=0.0)
    fs = []
    for test in (clean_t, loop_t):
        c = cal.Calibration([test], fit, base, opts, settings, log=None)
        u = [[0.5, 0.3, 0.5], [p.to_unit(p.start) for p in fit]]
        fs.append([float(r @ r) for r in c.evaluate(u)])
    assert fs[0] == fs[1]
    # whereas the raw readings of the loop would have counted
    naive = np.interp(loop_t.eps_a, clean_t.eps_a, clean_t.q) - loop_t.q
    assert np.max(np.abs(naive)) > 0.3 * np.max(clean_t.q)


def test_at_strains_compares_the_envelope_at_those_strains_equally_weighted():
    t = labdata.read_test(SYN[0])
    opts = cal.ObjectiveOptions(eps_range=(0.0, 0.10), at_strains=(0.05, 0.01, 0.02, 0.5))
    tg = cal.prepare_target(t, opts)
    env = labdata.monotonic_envelope(t.eps_a)
    np.testing.assert_array_equal(tg.x, [0.01, 0.02, 0.05])  # sorted, inside the range only
    np.testing.assert_array_equal(tg.weights, np.full(3, 1 / 3))
    np.testing.assert_allclose(tg.values["q"], np.interp(tg.x, t.eps_a[env], t.q[env]))
    np.testing.assert_allclose(tg.values["eps_v"], np.interp(tg.x, t.eps_a[env], t.eps_v[env]))
    full = cal.prepare_target(t, cal.ObjectiveOptions(eps_range=(0.0, 0.10)))
    assert tg.scales == full.scales and tg.x_max == full.x_max and tg.x_peak == full.x_peak
    with pytest.raises(cal.CalibrationError, match="--at-strains"):
        cal.ObjectiveOptions(at_strains=(0.0,))
    with pytest.raises(cal.CalibrationError, match="none of --at-strains 50 %"):
        cal.prepare_target(t, cal.ObjectiveOptions(eps_range=(0.0, 0.6), at_strains=(0.5,)))


# -- the void ratio --------------------------------------------------------------------------


def test_model_e0_gives_the_laboratory_void_ratio_after_compression():
    t = labdata.read_test(SYN[2])
    opts = cal.ObjectiveOptions(eps_range=(0.0, 0.01))
    st = cal.FitSettings(orientations=syn.FAST_SET, d_eps=syn.FAST_D_EPS, eps_start=0.0)
    spec = cal.run_spec(cal.prepare_target(t, opts), opts, st)
    pd = syn.true_parameters(syn.FAST_SET).to_dict()
    run = cal.simulate(spec, pd)
    assert run["error"] is None and run["domain"] is None
    assert run["e"][0] == pytest.approx(t.e0, abs=1e-9)
    assert run["e0_model"] == pytest.approx(syn.E0_MODEL, abs=1e-7)  # the generating e0
    # a laboratory e0 beyond the model's domain names the test and the value
    bad = cal.RunSpec(**{**spec.__dict__, "e_lab": 1.2, "name": "loose-one"})
    with pytest.raises(cal_runs._DomainError, match=r"loose-one.*1\.2000.*above 1\.0894"):
        cal.model_e0(H3DParameters.from_dict({**pd, "orientations": syn.FAST_SET}), bad)


# -- other test types: the model's own curves give a zero objective ---------------------------


@pytest.mark.parametrize("kind", ["undrained", "isotropic"])  # oedometric: test_oedometer.py
def test_other_test_types_match_their_own_model_curves(kind):
    params = syn.true_parameters("axisym:8x8+sym")
    p0, e_lab = 150e3, 0.75
    spec = cal.RunSpec("self", kind, p0, e_lab, 0.03 if kind == "undrained" else 0.0,
                       0.0 if kind == "undrained" else 600e3, 1e-3, 1e-3, 0.0,
                       "axisym:8x8+sym", True)
    run = cal.simulate(spec, params.to_dict())
    assert run["error"] is None and run["failed"] is None, run
    cur = cal.model_curve(run, "engineering")
    lab = labdata.LabTest("self", kind, "-", cur["eps_a"], cur["q"], cur["p"], cur["eps_v"],
                          cur["e"], p0, e_lab)
    tg = cal.prepare_target(lab, cal.ObjectiveOptions(eps_range=(0.0, 0.03)))
    assert set(tg.values) == ({"q", "p"} if kind == "undrained" else {"eps_v"})
    assert len(tg.x) > 5
    r = cal.residuals(tg, cur)
    assert np.max(np.abs(r)) < 1e-9
    # and a different law moves them
    other = cal.simulate(spec, params.with_overrides(phi_g=20.0, kn=params.kn * 0.5).to_dict())
    assert np.max(np.abs(cal.residuals(tg, cal.model_curve(other, "engineering")))) > 1e-3


def test_manifest_gives_type_and_e0_of_a_csv_file(tmp_path):
    """An undrained CSV without a void-ratio column, described by a TOML manifest: read,
    and at the generating parameters the objective is zero."""
    oset = "axisym:8x8+sym"
    params = syn.true_parameters(oset)
    spec = cal.RunSpec("u", "undrained", 120e3, 0.0, 0.03, 0.0, 1e-3, 1e-3, 0.0, oset, True)
    from h3d_fenicsx.point import driver, laboratory

    mat = laboratory.make_h3d_material(params)
    iso = laboratory.isotropic_compression(mat, spec.p0, spec.n_iso,
                                           options=driver.DriverOptions(axisymmetric=True))
    run = cal.simulate(dataclasses.replace(spec, e_lab=float(iso.e[-1])), params.to_dict())
    cur = cal.model_curve(run, "engineering")
    with (tmp_path / "und.csv").open("w") as f:
        f.write("axial strain %;p kPa;q kPa\n")
        for ea, p, q in zip(cur["eps_a"], cur["p"], cur["q"], strict=True):
            f.write(";".join(repr(float(v)) for v in (100 * ea, p / 1e3, q / 1e3)) + "\n")
    (tmp_path / "tests.toml").write_text(
        '[[test]]\nfile = "und.csv"\ntype = "undrained"\ncolumns = "eps_a=1,p=2,q=3"\n'
        f'units = "percent,kPa"\ne0 = {float(iso.e[-1])!r}\nname = "U1"\n')
    (t,) = labdata.read_manifest(tmp_path / "tests.toml")
    assert (t.name, t.kind, t.meta["e0_from"], t.meta["p0_from"]) == ("U1", "undrained",
                                                                      "given", "file")
    assert t.p0 == pytest.approx(120e3, rel=1e-12) and t.eps_v is None
    base = params
    fit = cal.make_fit_parameters(["phi_g"], {}, base)
    c = cal.Calibration([t], fit, base, cal.ObjectiveOptions(eps_range=(0.0, 0.03)),
                        cal.FitSettings(orientations=oset, d_eps=1e-3, eps_start=0.0), log=None)
    (r,) = c.evaluate([[fit[0].to_unit(base.phi_g)]])
    assert float(r @ r) < 1e-20
    with pytest.raises(labdata.LabDataError, match="unknown key.*pressure"):
        (tmp_path / "bad.toml").write_text('[[test]]\nfile = "und.csv"\npressure = 1\n')
        labdata.read_manifest(tmp_path / "bad.toml")


# -- the round trip --------------------------------------------------------------------------


@pytest.mark.slow
def test_synthetic_round_trip_from_30_percent_above_and_below(tmp_path):
    """Known parameters at three pressures, 1 % noise, fitted from starts 30 % above and
    below (the two fits run at once, one job each: --jobs 1 and 2 give the same fit)."""
    import importlib.util

    plots = importlib.util.find_spec("matplotlib") is not None
    argv = {}
    for name, factor in (("above", 1.3), ("below", 0.7)):
        start = write_start(tmp_path / f"start_{name}.toml", factor)
        argv[name] = ([str(f) for f in SYN] + ["--fit", FIT, "--params", str(start),
                      "--eps-range", "0:0.10", "--jobs", "1", "--no-check", "--quiet",
                      "--out", str(tmp_path / name)] + FAST + ([] if plots else ["--no-plots"]))
    with ProcessPoolExecutor(2, mp_context=get_context("spawn"),
                             initializer=cal_runs._worker_init) as ex:
        codes = list(ex.map(cal.main, argv.values()))
    assert codes == [0, 0]
    for name in argv:
        out = tmp_path / name
        fitted = H3DParameters.from_toml(out / "fitted.toml")  # loadable by --params
        rep = read_report(out)
        kn, kt, phi = (float(rep[f"parameter:{k}"]["value"]) for k in FIT.split(","))
        se_kt = float(rep["parameter:kt_over_kn"]["std_error"])
        assert fitted.kn_over_r_g == pytest.approx(kn, rel=1e-9)
        assert kn == pytest.approx(syn.TRUE["kn_over_r_g"], rel=0.01), name
        assert phi == pytest.approx(syn.TRUE["phi_g"], abs=0.1), name
        assert abs(kt - syn.TRUE["kt_over_kn"]) <= 2.0 * se_kt, (name, kt, se_kt)
        # the outputs
        assert {"fitted.toml", "report.md", "report.csv", "objective.csv"} <= {
            p.name for p in out.iterdir()}
        assert not plots or all((out / f"{f.stem}.png").stat().st_size > 10_000 for f in SYN)
        assert float(rep["overall:mean"]["mean_err_q"]) < 0.02  # the noise is 1 % of peak
        row = rep["test:synthetic_p200"]
        assert float(row["e0_model"]) == pytest.approx(syn.E0_MODEL, abs=1e-4)
        assert row["err_q_1"] != "" and row["err_ev_10"] != "" and row["err_q_15"] == ""
        hist = (out / "objective.csv").read_text().splitlines()
        assert hist[0].startswith("evaluation,stage,objective,best,kn_over_r_g")
        assert float(hist[-1].split(",")[3]) <= float(hist[1].split(",")[2])
        md = (out / "report.md").read_text()
        assert "kt_over_kn" in md and "| synthetic_p400 |" in md


@pytest.mark.slow
def test_kfs_and_csv_and_jobs_give_the_same_fit(tmp_path):
    csvs = [write_csv_copy(f, tmp_path / f"{f.stem}.csv") for f in SYN[1:2]]
    cols = ["--columns", "eps_a=ea,eps_v=4,q=q_Pa,p=5,e=void", "--units", "fraction,Pa"]
    kfs = [str(f) for f in SYN[1:2]]
    runs = {"kfs1": (kfs, 1, []), "kfs2": (kfs, 2, []), "csv1": ([str(f) for f in csvs], 1, cols)}
    out = {}
    for key, (files, jobs, extra) in runs.items():
        d = tmp_path / key
        rc = cal.main(files + ["--fit", FIT, "--jobs", str(jobs), "--out", str(d)] + SHORT + extra)
        assert rc == 0
        hist = [ln.rsplit(",", 1)[0] for ln in (d / "objective.csv").read_text().splitlines()]
        out[key] = ((d / "fitted.toml").read_text(), hist)
        assert len(hist) > 5
    assert out["kfs1"] == out["kfs2"]  # --jobs 1 = --jobs 2, every evaluation
    assert out["kfs1"] == out["csv1"]  # the same data as kfs and as CSV


# -- bad input -------------------------------------------------------------------------------


def _bad_cases(tmp_path: Path):
    malformed = tmp_path / "malformed.dat"
    lines = SYN[0].read_text().splitlines()
    lines[10] = lines[10].replace("\t", "\t1.2.3\t", 1)
    malformed.write_text("\n".join(lines) + "\n")
    no_e = tmp_path / "no_e.csv"
    no_e.write_text("ea,q,ev\n0,0,0\n1,50,0.1\n2,80,0.2\n3,90,0.25\n")
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    f0 = str(SYN[0])
    ok = ["--fit", FIT, "--out", str(tmp_path / "out")]
    return {
        "missing column": ([str(no_e), "--fit", FIT, "--out", str(tmp_path / "o"),
                            "--columns", "eps_a=ea,q=q,eps_v=7", "--e0", "0.8", "--p0", "100"],
                           "column eps_v=7 is missing"),
        "no readings in range": ([f0, "--eps-range", "0.3:0.4"] + ok,
                                 "no readings inside --eps-range 0.3:0.4"),
        "bounds outside the validated range": ([f0, "--bounds", "phi_g=20:60"] + ok,
                                               "phi_g = 60.0 deg is not allowed"),
        "unknown parameter": ([f0, "--fit", "kn_over_r_g,mu"] + ok[2:], "unknown parameter 'mu'"),
        "not fittable": ([f0, "--fit", "e0"] + ok[2:], "e0 cannot be fitted"),
        "missing file": ([str(tmp_path / "nope.dat")] + ok, "nope.dat' does not exist"),
        "unreadable file": ([str(tmp_path)] + ok, "is not a file"),
        "malformed number": ([str(malformed)] + ok, "line 11: '1.2.3' is not a number"),
        "unwritable out": ([f0, "--fit", FIT, "--out", str(blocker / "out")],
                           "a_file/out' is not writable"),
        "bad bounds syntax": ([f0, "--bounds", "phi_g=20-45"] + ok, "--bounds 'phi_g=20-45'"),
        "start outside bounds": ([f0, "--bounds", "phi_g=30:45"] + ok,
                                 "phi_g = 26 (from --params) is outside its bounds 30:45"),
        "e0 outside the domain": ([str(no_e), "--columns", "eps_a=ea,q=q,eps_v=ev", "--e0",
                                   "1.2", "--p0", "100"] + ok + FAST,
                                  "laboratory e0 = 1.2000 needs a model e0 above 1.0894"),
        "unknown unit": ([f0, "--units", "percent,psi"] + ok, "unknown unit 'psi'"),
        "bad eps range": ([f0, "--eps-range", "0:20"] + ok, "--eps-range 0:20 is not allowed"),
    }


@pytest.mark.parametrize("case", ["missing column", "no readings in range",
                                  "bounds outside the validated range", "unknown parameter",
                                  "not fittable", "missing file", "unreadable file",
                                  "malformed number", "unwritable out", "bad bounds syntax",
                                  "start outside bounds", "e0 outside the domain",
                                  "unknown unit", "bad eps range"])
def test_bad_input_exits_2_with_one_line_naming_it(tmp_path, capsys, case):
    argv, message = _bad_cases(tmp_path)[case]
    rc = cal.main(argv + ["--jobs", "1", "--no-check", "--no-plots", "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2
    assert err.count("\n") == 1 and err.startswith("h3d-calibrate: error: "), err
    assert message in err, err


def test_command_line_help_and_argparse_errors_exit_2_without_traceback(tmp_path):
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parent.parent))
    run = [sys.executable, "-m", "h3d_fenicsx.point.calibrate"]
    h = subprocess.run(run + ["--help"], capture_output=True, text=True, env=env, timeout=60)
    assert h.returncode == 0
    assert "fractions" in h.stdout and "0:0.20 = 0 to 20 %" in h.stdout.replace("\n", " ")
    for argv, what in (([str(SYN[0])], "--fit"),  # required option missing
                       ([str(SYN[0]), "--fit", FIT, "--out", str(tmp_path), "--jobs", "x"],
                        "'x'"),
                       ([str(tmp_path / "no.dat"), "--fit", FIT, "--out", str(tmp_path),
                         "--no-plots"], "no.dat")):
        r = subprocess.run(run + argv, capture_output=True, text=True, env=env, timeout=60)
        assert r.returncode == 2, r.stderr
        assert "Traceback" not in r.stderr and r.stderr.count("\n") == 1 and what in r.stderr


def test_fit_parameters_scaling_and_checks():
    base = default_parameters()
    fit = cal.make_fit_parameters(["kn_over_r_g", "phi_g"], {"phi_g": (20.0, 40.0)}, base)
    kn, phi = fit
    assert kn.log and not phi.log and (phi.lower, phi.upper) == (20.0, 40.0)
    for p, x in ((kn, 3e8), (phi, 27.5)):
        assert p.from_unit(p.to_unit(x)) == pytest.approx(x, rel=1e-12)
        h = 1e-6
        num = (p.from_unit(p.to_unit(x) + h) - p.from_unit(p.to_unit(x) - h)) / (2 * h)
        assert p.dx_du(x) == pytest.approx(num, rel=1e-6)
    assert cal.apply_values(base, ["kn_over_r_g"], [2e8]).kn == pytest.approx(2e8 * base.r_g)
    with pytest.raises(cal.CalibrationError, match="cannot be fitted together"):
        cal.parse_fit("kn,kn_over_r_g")
    with pytest.raises(cal.CalibrationError, match="kt_over_kn upper bound|kt_over_kn=0.1:-1"):
        cal.parse_bounds(["kt_over_kn=0.1:-1"])
    with pytest.raises(cal.CalibrationError, match="is outside the validated range"):
        cal.make_fit_parameters(["kt_over_kn"], {"kt_over_kn": (-0.5, 1.0)}, base)
    with pytest.raises(cal.CalibrationError, match="is not fitted"):
        cal.make_fit_parameters(["phi_g"], {"kn_over_r_g": (1e7, 1e9)}, base)


def test_fitted_toml_is_a_full_parameter_file(tmp_path):
    # written by the round trip too; here directly from a minimal result
    base = default_parameters()
    from h3d_fenicsx.law.parameters import default_parameters_path

    text = default_parameters_path().read_text()  # the installed file (the image has no source)
    keys = {k for k in tomllib.loads(text)}
    fit = cal.make_fit_parameters(["phi_g"], {}, base)
    res = cal.CalibrationResult(
        tests=[], targets=[], fit=fit, base=base, fitted=base.with_overrides(phi_g=31.0),
        values=np.array([31.0]), start_objective=1.0, objective=0.5, std_errors=np.ones(1),
        std_errors_stat=np.ones(1), roughness=0.0, s2=0.0, identifiable=["ok"], runs=[], curves=[],
        errors=[], start_errors=[], history=[], settings=cal.FitSettings(),
        options=cal.ObjectiveOptions(), timings={}, message="", n_evaluations=0)
    path = cal.write_fitted_toml(res, tmp_path / "fitted.toml")
    data = tomllib.loads(path.read_text())
    assert keys <= set(data) and data["phi_g"] == 31.0
    assert H3DParameters.from_toml(path) == base.with_overrides(phi_g=31.0)


# -- study (slow): the setting, data from the default set at 1e-4 ---------------------


@pytest.mark.slow
@pytest.mark.study
def test_study_round_trip_on_default_set_data(tmp_path):
    """Synthetic data made with the default set at 1e-4 increments, fitted with the fit's
    default (fast) settings: what the fast path's discretisation costs in the parameters."""
    ref = [DATA / f"reference_p{p:.0f}.dat" for p in syn.PRESSURES_KPA]
    if not all(f.exists() for f in ref):
        pytest.skip("run tests/data/make_synthetic.py --reference first")
    start = write_start(tmp_path / "start.toml", 1.3)
    out = tmp_path / "out"
    rc = cal.main([str(f) for f in ref] + ["--fit", FIT, "--params", str(start), "--eps-range",
                  "0:0.15", "--out", str(out), "--quiet", "--check-tests", "1"])
    assert rc == 0
    rep = read_report(out)
    kn, kt, phi = (float(rep[f"parameter:{k}"]["value"]) for k in FIT.split(","))
    se_kt = float(rep["parameter:kt_over_kn"]["std_error"])
    print(f"default-set data: kn/r_g {kn:.4g} (true {syn.TRUE['kn_over_r_g']:.4g}), kt/kn "
          f"{kt:.4g} +- {se_kt:.2g} ({syn.TRUE['kt_over_kn']}), phi_g {phi:.4g} "
          f"({syn.TRUE['phi_g']})")
    # measured: kn/r_g 1.1 % high, phi_g 0.02 deg low, kt/kn 0.016 low
    assert kn == pytest.approx(syn.TRUE["kn_over_r_g"], rel=0.02)
    assert phi == pytest.approx(syn.TRUE["phi_g"], abs=0.2)
    assert abs(kt - syn.TRUE["kt_over_kn"]) <= 2.0 * se_kt
