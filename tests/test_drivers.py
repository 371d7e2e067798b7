"""Tests of the material-point driver, the laboratory tests and the h3d-point command line.

Linear elasticity gives exact answers for every test; small toy laws check the
cut-and-retry logic and the event loop; the 3D-H tests run when the kernel
(h3d_fenicsx.law.h3d) is present.
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from h3d_fenicsx.law.elastic import LinearElastic
from h3d_fenicsx.law.material import Material
from h3d_fenicsx.point import cli, driver
from h3d_fenicsx.point import laboratory as lab

E, NU = 80e6, 0.3
K = E / (3 * (1 - 2 * NU))
G = E / (2 * (1 + NU))
P0 = 150e3


@pytest.fixture
def elastic():
    return LinearElastic(E, NU)


def lateral_error(res: driver.PointResults, confining: float) -> float:
    """Largest relative error of the two lateral stresses over all records."""
    a = driver.AXES[res.axis]
    lat = [i for i in range(3) if i != a]
    return float(np.max(np.abs(res.stress[:, lat] - confining)) / confining)


# -- exact elastic answers ---------------------------------------------------------------


def test_isotropic_compression_gives_p_over_K(elastic):
    res = lab.isotropic_compression(elastic, P0, n_steps=5)
    assert res.p[-1] == pytest.approx(P0, rel=1e-12)
    np.testing.assert_allclose(res.eps_v, res.p / K, rtol=1e-10, atol=1e-18)
    np.testing.assert_allclose(res.q, 0.0, atol=1e-6)
    assert res.n_steps == 5


@pytest.mark.parametrize("axis", ["x1", "x2", "x3"])
def test_drained_triaxial_exact(elastic, axis):
    res = lab.isotropic_then_drained(elastic, P0, eps_a_max=0.004, d_eps=2e-4, axis=axis)
    assert res.n_steps == 20
    np.testing.assert_allclose(res.q[1:], E * res.eps_a[1:], rtol=1e-9)
    np.testing.assert_allclose(res.eps_v[1:], (1 - 2 * NU) * res.eps_a[1:], rtol=1e-9)
    assert lateral_error(res, P0) < 1e-6
    assert np.all(res.iterations[1:] <= 2)  # linear law: Newton is exact in one step
    # eps_a counted from the start of axial loading: the isotropic stage is in res.preload.
    assert res.eps_a[0] == 0.0 and res.preload.p[-1] == pytest.approx(P0)


def test_axis_choice_permutes_the_answer(elastic):
    runs = {ax: lab.isotropic_then_drained(elastic, P0, 0.002, 2e-4, axis=ax)
            for ax in ("x1", "x2", "x3")}
    for ax, perm in (("x2", [1, 0, 2]), ("x3", [2, 1, 0])):
        np.testing.assert_allclose(runs[ax].strain[:, :3], runs["x1"].strain[:, perm],
                                   rtol=1e-12, atol=1e-18)
        np.testing.assert_allclose(runs[ax].stress[:, :3], runs["x1"].stress[:, perm],
                                   rtol=1e-12)
        np.testing.assert_allclose(runs[ax].q, runs["x1"].q, rtol=1e-12, atol=1e-6)


def test_undrained_keeps_volume_and_gives_3G(elastic):
    iso = lab.isotropic_compression(elastic, P0, 4)
    res = lab.undrained_triaxial(elastic, iso.state, 0.003, 1e-4, axis="x2",
                                 strain=iso.end_strain)
    np.testing.assert_allclose(res.eps_v, 0.0, atol=1e-15)
    np.testing.assert_allclose(res.q[1:], 3 * G * res.eps_a[1:], rtol=1e-9)
    np.testing.assert_allclose(res.p, P0, rtol=1e-9)


def test_oedometric_ratio(elastic):
    res = lab.oedometric_compression(elastic, None, 0.002, 1e-4, axis="x3")
    np.testing.assert_allclose(res.strain[:, :2], 0.0, atol=1e-18)
    ratio = res.stress[1:, 0] / res.stress[1:, 2]
    np.testing.assert_allclose(ratio, NU / (1 - NU), rtol=1e-10)
    np.testing.assert_allclose(res.eps_v, res.eps_a, rtol=1e-12)


def test_mixed_path_reproduces_drained(elastic):
    iso = lab.isotropic_compression(elastic, P0, 4)
    seg = lab.PathSegment("essess", [2e-4, P0, P0, 0.0, 0.0, 0.0], n_steps=10)
    mixed = lab.mixed_path(elastic, iso.state, [seg], strain=iso.end_strain)
    drained = lab.drained_triaxial(elastic, iso.state, 2e-3, 2e-4, strain=iso.end_strain)
    np.testing.assert_allclose(mixed.q, drained.q, rtol=1e-10, atol=1e-6)
    np.testing.assert_allclose(mixed.eps_v, drained.eps_v, rtol=1e-10, atol=1e-18)


def test_mixed_path_shear(elastic):
    # Simple shear stress path: tau_xy to 10 kPa, all normal strains fixed at zero.
    seg = lab.PathSegment("eeeees", [0, 0, 0, 0, 0, 10e3], n_steps=5)
    res = lab.mixed_path(elastic, None, [seg])
    assert res.stress[-1, 5] == pytest.approx(10e3, rel=1e-10)
    assert res.strain[-1, 5] == pytest.approx(10e3 / (2 * G), rel=1e-10)  # tensor shear


# -- the command line --------------------------------------------------------------------


def test_cli_gives_the_python_numbers(elastic, tmp_path):
    out = tmp_path / "cli"
    cmd = [sys.executable, "-m", "h3d_fenicsx.point", "drained", "--material", "elastic",
           "--young", str(E), "--poisson", str(NU), "--p0", str(P0), "--n-iso", "20",
           "--eps-max", "0.003", "--d-eps", "1e-4", "--axis", "x3", "--out", str(out),
           "--no-png"]
    subprocess.run(cmd, check=True, capture_output=True, text=True)
    from_cli = driver.read_csv(out.with_suffix(".csv"))
    py = lab.isotropic_then_drained(elastic, P0, 0.003, 1e-4, axis="x3", n_iso=20)
    py.to_csv(tmp_path / "py.csv")
    ref = driver.read_csv(tmp_path / "py.csv")
    assert list(from_cli) == list(ref)
    for col in ref:
        np.testing.assert_array_equal(from_cli[col], ref[col], err_msg=col)


def test_cli_bad_input_names_the_value(tmp_path):
    cmd = [sys.executable, "-m", "h3d_fenicsx.point", "drained", "--material", "elastic",
           "--p0", "-5", "--out", str(tmp_path / "x"), "--no-png"]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    assert proc.returncode == 2
    assert "p0 = -5.0" in proc.stderr


def test_cli_without_matplotlib_asks_for_it_or_no_png(tmp_path, monkeypatch, capsys):
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *a: None if name == "matplotlib" else real(name, *a))
    args = ["oedometric", "--material", "elastic", "--sigma-v", "25,50",
            "--out", str(tmp_path / "oed")]
    assert cli.main(args) == 2
    assert "--no-png" in capsys.readouterr().err.splitlines()[-1]
    assert not (tmp_path / "oed.csv").exists()  # refused before the run
    assert cli.main([*args, "--no-png"]) == 0


def test_cli_writes_png(tmp_path):
    from conftest import require

    require("matplotlib")
    out = tmp_path / "oed"
    assert cli.main(["oedometric", "--material", "elastic", "--sigma-v", "25,50",
                     "--out", str(out)]) == 0
    assert out.with_suffix(".png").stat().st_size > 1000


# -- bad inputs --------------------------------------------------------------------------


@pytest.mark.parametrize(
    "call, message",
    [
        (lambda m: lab.isotropic_compression(m, 0.0), "p0 = 0.0"),
        (lambda m: lab.isotropic_compression(m, -1e3), "p0 = -1000.0"),
        (lambda m: lab.isotropic_then_drained(m, 1e5, 0.01, -1e-4), "d_eps = -0.0001"),
        (lambda m: lab.isotropic_then_drained(m, 1e5, 0.01, 0.0), "d_eps = 0.0"),
        (lambda m: lab.isotropic_then_drained(m, 1e5, 0.01, 1e-4, axis="z"), "axis = 'z'"),
        (lambda m: lab.drained_triaxial(m, None, 0.01, 3e-3, confining=1e5), "whole number"),
        (lambda m: lab.drained_triaxial(m, None, 0.01, 1e-3, confining=-1.0), "confining = -1.0"),
        (lambda m: lab.isotropic_compression(m, 1e5, n_steps=0), "n_steps = 0"),
        (lambda m: lab.PathSegment("esx", [0] * 6), "control = 'esx'"),
    ],
)
def test_bad_inputs_raise_naming_the_value(elastic, call, message):
    with pytest.raises(driver.DriverError, match=message.replace("(", r"\(")):
        call(elastic)


# -- cut and retry -----------------------------------------------------------------------


class NaNAbove(LinearElastic):
    """Elastic, but returns NaN stresses for any strain increment above ``limit``.

    Records every state it was asked to start from, so the test can check that
    no non-converged state was ever committed.
    """

    def __init__(self, limit):
        super().__init__(E, NU)
        self.limit = limit
        self.started_from: list[np.ndarray] = []

    def update(self, deps, state0, stress, tangent, state1):
        self.started_from.append(state0.copy())
        super().update(deps, state0, stress, tangent, state1)
        if np.max(np.abs(deps)) > self.limit:
            stress[:] = np.nan
            state1[:] = np.nan


def test_failed_step_is_cut_and_never_committed():
    mat = NaNAbove(limit=3e-4)
    iso = lab.isotropic_compression(LinearElastic(E, NU), P0, 4)
    res = lab.drained_triaxial(mat, iso.state, 0.004, 1e-3, strain=iso.end_strain)
    assert np.all(res.cuts[1:] >= 2)  # 1e-3 -> 5e-4 -> 2.5e-4 accepted
    assert all(np.all(np.isfinite(s)) for s in mat.started_from)
    assert np.all(np.isfinite(res.stress))
    np.testing.assert_allclose(res.q[1:], E * res.eps_a[1:], rtol=1e-9)
    np.testing.assert_allclose(res.eps_a, np.arange(5) * 1e-3, rtol=1e-12, atol=1e-18)
    assert lateral_error(res, P0) < 1e-6


def test_minimum_increment_raises_and_keeps_the_state():
    mat = NaNAbove(limit=1e-12)
    iso = lab.isotropic_compression(LinearElastic(E, NU), P0, 4)
    drv = driver.PointDriver(mat, iso.state, driver.DriverOptions(max_cuts=5))
    before = drv.state.copy()
    ctrl = driver.component_control([-1e-3, None, None, 0, 0, 0], [0, -P0, -P0, 0, 0, 0])
    with pytest.raises(driver.ConvergenceError, match="smallest increment"):
        drv.step(ctrl)
    np.testing.assert_array_equal(drv.state, before)
    np.testing.assert_array_equal(drv.strain, np.zeros(6))


# -- the event loop ----------------------------------------------------------------------


class OneEvent(Material):
    """Elastic law with one discontinuous event, to exercise the event loop.

    When the axial (xx) compression strain passes ``at``, the step only flags the
    event (the stiffness of the start of the step is kept, as the 3D-H event mode
    does); ``commit_events`` then softens the law (E -> E/2) and drops the
    stress by 20 %, so the lateral stress must be restored at the same axial
    strain. State: stress (6), strain (6), flagged, committed.
    """

    state_size = 14

    def __init__(self, at):
        self.at = at
        self.stiff = LinearElastic(E, NU).stiffness
        self.n_commit_calls = 0

    def initial_state(self, n):
        return np.zeros((n, self.state_size))

    def update(self, deps, state0, stress, tangent, state1):
        for p in range(deps.shape[0]):
            c = self.stiff * (0.5 if state0[p, 13] else 1.0)
            stress[p] = state0[p, :6] + c @ deps[p]
            state1[p, :6] = stress[p]
            state1[p, 6:12] = state0[p, 6:12] + deps[p]
            state1[p, 12] = float(not state0[p, 13] and -state1[p, 6] > self.at)
            state1[p, 13] = state0[p, 13]
            if tangent is not None:
                tangent[p] = c

    def stress_of(self, state):
        return np.ascontiguousarray(state[:, :6])

    def pending_events(self, state):
        return state[:, 12].astype(np.int64)

    def commit_events(self, state):
        self.n_commit_calls += 1
        n = 0
        for p in range(state.shape[0]):
            if state[p, 12]:
                state[p, 12], state[p, 13] = 0.0, 1.0
                state[p, :6] *= 0.8
                n += 1
        return n


def test_event_loop_commits_and_reequilibrates():
    mat = OneEvent(at=2.05e-3 + 1e-3)  # isotropic strain ~1e-3, then 2.05e-3 axial
    iso = lab.isotropic_compression(mat, P0, 4)
    res = lab.drained_triaxial(mat, iso.state, 0.004, 1e-4, strain=iso.end_strain)
    step = int(np.argmax(res.events))
    assert res.events.sum() == 1 and res.event_rounds[step] == 1
    assert mat.n_commit_calls == 1
    assert lateral_error(res, P0) < 1e-6
    # The axial strain of the event step is exactly that of the step (rest: zero axial).
    np.testing.assert_allclose(np.diff(res.eps_a), 1e-4, rtol=1e-9)
    # After the event the law is softer: q grows by E/2 per unit strain.
    dq = np.diff(res.q)
    np.testing.assert_allclose(dq[step + 1:], 0.5 * E * 1e-4, rtol=1e-7)
    np.testing.assert_allclose(dq[:step - 1], E * 1e-4, rtol=1e-7)


def _event_test(rest_predictor=True):
    """The event of :class:`OneEvent` in the first axial step (whose Newton starts from
    zero, so that the step has a Jacobian to predict the re-equilibration with)."""
    opt = driver.DriverOptions(rest_predictor=rest_predictor)
    mat = OneEvent(at=np.inf)
    iso = lab.isotropic_compression(mat, P0, 4, options=opt)
    mat.at = -iso.end_strain[0] + 0.5e-4
    return lab.drained_triaxial(mat, iso.state, 0.0005, 1e-4, strain=iso.end_strain,
                                options=opt)


def test_reequilibration_from_the_prediction_of_the_last_jacobian(monkeypatch):
    """The re-equilibration after an event starts from -J^-1 r (J: the last Jacobian of
    the step, r: the out-of-balance at zero, known without an evaluation): the same
    answer as a start from zero, to the Newton tolerance, with the same events."""
    plain = _event_test(rest_predictor=False)
    starts = []
    original = driver.PointDriver._rest_start

    def spy(self, fraction):
        starts.append(original(self, fraction))
        return starts[-1]

    monkeypatch.setattr(driver.PointDriver, "_rest_start", spy)
    predicted = _event_test()
    assert len(starts) == 1 and starts[0] is not None and np.abs(starts[0]).max() > 0
    assert plain.events[1] == predicted.events.sum() == 1
    np.testing.assert_array_equal(plain.events, predicted.events)
    np.testing.assert_array_equal(plain.event_rounds, predicted.event_rounds)
    np.testing.assert_allclose(predicted.q, plain.q, rtol=1e-9, atol=1e-9 * P0)
    np.testing.assert_allclose(predicted.eps_v, plain.eps_v, rtol=1e-9, atol=1e-15)
    assert lateral_error(predicted, P0) < 1e-6


def test_failed_predicted_reequilibration_is_repeated_from_zero(monkeypatch):
    """A start that fails (here a runaway strain) costs no cut: the fraction is solved
    again from zero, which gives exactly the answer of a run without the predictor."""
    plain = _event_test(rest_predictor=False)
    starts = []

    def runaway(self, fraction):
        starts.append(fraction)
        return np.full(self._rest.n_unknowns, 1.0)  # far beyond max_strain_increment

    monkeypatch.setattr(driver.PointDriver, "_rest_start", runaway)
    failed_start = _event_test()
    assert starts == [1.0]  # one re-equilibration, its whole out-of-balance at once
    assert failed_start.cuts.sum() == 0
    for name in ("q", "p", "eps_v", "events", "event_rounds"):
        np.testing.assert_array_equal(getattr(failed_start, name), getattr(plain, name))


# -- the 3D-H law (when the kernel exists) -------------------------------------------------



@pytest.mark.parametrize("axis", ["x1", "x3"])
def test_h3d_drained_holds_lateral_stress(axis):
    mat = lab.make_h3d_material()
    res = lab.isotropic_then_drained(mat, 200e3, 0.03, 1e-4, axis=axis)
    assert lateral_error(res, 200e3) < 1e-6
    assert np.all(np.isfinite(res.q))
    assert res.events.sum() > 0  # the event loop was exercised (buckling before 3 %)
    # shear stresses (held at zero) and axial strain = sum of the increments
    assert np.max(np.abs(res.stress[:, 3:])) < 1e-6 * 200e3
    np.testing.assert_allclose(np.diff(res.eps_a), 1e-4, rtol=1e-9)


def test_h3d_invariants_along_a_drained_path():
    """Compatibility (eq. 8) and Coulomb at every committed step (read via meso_state)."""
    mat = lab.make_h3d_material()
    kn, tan_phi, two_r = mat.params.kn, mat.params.tan_phi_g, 2 * mat.params.r_g
    worst = {"compat": 0.0, "coulomb": 0.0, "pending": 0}

    def check(step, drv):
        ms = mat.meso_state(drv.state)
        for h, (d, dd, l2, al, n1, t1) in enumerate(
                (("d1", "d2", "l2", "alpha_a", "n1", "t1"), ("d3", "d4", "l3", "alpha_b", "n3",
                                                             "t3"))):
            alive = ~ms["buckled_a" if h == 0 else "buckled_b"][0]
            a = np.radians(ms[al][0][alive])
            c1 = ms["l1"][0][alive] - ms[dd][0][alive] - 2 * ms[d][0][alive] * np.cos(a)
            c2 = ms[l2][0][alive] - 2 * ms[d][0][alive] * np.sin(a)
            worst["compat"] = max(worst["compat"], np.max(np.abs(c1)) / two_r,
                                  np.max(np.abs(c2)) / two_r)
            excess = np.abs(ms[t1][0][alive]) - tan_phi * ms[n1][0][alive]
            worst["coulomb"] = max(worst["coulomb"], np.max(excess) / (kn * two_r))
            assert np.all(ms[n1][0][~alive] == 0.0) and np.all(ms[t1][0][~alive] == 0.0)
        worst["pending"] = max(worst["pending"], int(mat.pending_events(drv.state)[0]))

    opt = driver.DriverOptions(on_step=check)
    lab.isotropic_then_drained(mat, 200e3, 0.06, 2e-4, axis="x1", options=opt)
    assert worst["compat"] < 1e-12
    assert worst["coulomb"] < 1e-12
    assert worst["pending"] == 0  # every committed step leaves no uncommitted event


@pytest.mark.slow
def test_h3d_one_implicit_substep_is_converged():
    # The implicit sub-step keeps the balance row (9c) exact, so refining the kernel
    # integration within a load step hardly moves the drained curve: one sub-step per
    # 2e-4 against five, to 8 % through the peak and the buckling events, both axes.
    # Measured: 0.46 / 0.44 % of the peak in q, 5e-5 / 3e-5 in eps_v (x1 / x3); the
    # explicit update this replaced gave 13.8 / 12.9 % and 1.8e-3 / 1.4e-3 (1 against
    # 20 sub-steps).
    from h3d_fenicsx.law.parameters import default_parameters

    par = default_parameters().with_overrides(orientations="turned:24x24x24+sym")
    for axis in ("x1", "x3"):
        runs = [lab.isotropic_then_drained(lab.make_h3d_material(par), 200e3, 0.08, 2e-4,
                                           axis=axis, options=driver.DriverOptions(n_substeps=n))
                for n in (1, 5)]
        assert runs[0].events.sum() > 1000  # most meso-structures buckled on the way
        diff = np.max(np.abs(runs[0].q - runs[1].q)) / runs[1].q.max()
        assert diff < 1e-2, (axis, diff)
        assert np.max(np.abs(runs[0].eps_v - runs[1].eps_v)) < 1e-4


#: Fidelity of the calibration (demos/report/README.md): the shipped orientation set and
#: sub-steps (one implicit sub-step per increment is converged), axial increments of 1e-4.
CAL_D_EPS, CAL_NSUB = 1e-4, 1


def _q_over_p_window(res, lo=0.24, hi=0.25):
    sel = (res.eps_a >= lo - 1e-12) & (res.eps_a <= hi + 1e-12)
    return float(np.mean(res.q_over_p[sel]))


@pytest.mark.slow
def test_h3d_calibrated_defaults_peak_at_200kPa():
    mat = lab.make_h3d_material()
    res = lab.isotropic_then_drained(mat, 200e3, 0.08, CAL_D_EPS, axis="x1",
                                     options=driver.DriverOptions(n_substeps=CAL_NSUB))
    eps_peak = res.eps_a[int(np.argmax(res.q))]
    assert 0.04 <= eps_peak <= 0.06, eps_peak


@pytest.mark.slow
@pytest.mark.parametrize("p0", [100e3, 200e3, 400e3])
def test_h3d_calibrated_defaults_large_strain_ratio(p0):
    mat = lab.make_h3d_material()
    res = lab.isotropic_then_drained(mat, p0, 0.25, CAL_D_EPS, axis="x1",
                                     options=driver.DriverOptions(n_substeps=CAL_NSUB))
    assert abs(_q_over_p_window(res) - 1.25) <= 0.08, _q_over_p_window(res)


def test_h3d_cli_gives_the_python_numbers(tmp_path):
    out = tmp_path / "h3d"
    cmd = [sys.executable, "-m", "h3d_fenicsx.point", "drained", "--material", "h3d",
           "--p0", "150e3", "--eps-max", "0.004", "--d-eps", "2e-4", "--axis", "x2",
           "--orientations", "turned:8x8x8+sym", "--out", str(out), "--no-png"]
    subprocess.run(cmd, check=True, capture_output=True, text=True)
    from_cli = driver.read_csv(out.with_suffix(".csv"))
    from h3d_fenicsx.law.parameters import default_parameters

    mat = lab.make_h3d_material(default_parameters().with_overrides(
        orientations="turned:8x8x8+sym"))
    py = lab.isotropic_then_drained(mat, 150e3, 0.004, 2e-4, axis="x2")
    py.to_csv(tmp_path / "py.csv")
    ref = driver.read_csv(tmp_path / "py.csv")
    for col in ref:
        np.testing.assert_array_equal(from_cli[col], ref[col], err_msg=col)


@pytest.mark.slow
def test_h3d_fe_demo_fidelity_within_2_percent_of_the_fine_reference():
    # The fidelity target for the FE demo's settings (read from the demo): the
    # material point with the shipped law at the demo's axial increment, loading along
    # the specimen axis x3, stays within 2 % of the peak of the fine reference
    # (turned:48x48x48+sym at 1e-4) along the whole curve, with no one-step drop of q
    # above 1 % of the peak (report, section 3b).
    import importlib.util
    from pathlib import Path

    from conftest import require

    require("mpi4py")  # the demo imports it (skipped on a host without it, never in the image)
    path = Path(__file__).resolve().parents[1] / "demos" / "triaxial.py"
    spec = importlib.util.spec_from_file_location("triaxial_demo", path)
    demo = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(demo)
    d_eps = demo.DEFAULTS["step"] / 100.0
    assert "orientations" not in demo.DEFAULTS and "substeps" not in demo.DEFAULTS  # shipped
    from h3d_fenicsx.law.parameters import default_parameters

    fine = default_parameters().with_overrides(orientations="turned:48x48x48+sym")
    ref = lab.isotropic_then_drained(lab.make_h3d_material(fine), 200e3, 0.25, 1e-4, axis="x3")
    res = lab.isotropic_then_drained(lab.make_h3d_material(), 200e3, 0.25, d_eps, axis="x3")
    assert res.eps_a[-1] == pytest.approx(0.25)
    peak = ref.q.max()
    err = np.max(np.abs(res.q - np.interp(res.eps_a, ref.eps_a, ref.q))) / peak
    drop = max(0.0, np.max(-np.diff(res.q))) / res.q.max()
    assert err < 0.02 and drop < 0.01, (err, drop)
