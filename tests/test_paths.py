"""Staged and cyclic programmes at the material point (h3d_fenicsx.point.paths)."""

from __future__ import annotations

import numpy as np
import pytest

from h3d_fenicsx.law import layout as kernel_layout
from h3d_fenicsx.law.elastic import LinearElastic
from h3d_fenicsx.law.h3d import H3DMaterial
from h3d_fenicsx.law.parameters import default_parameters
from h3d_fenicsx.point import cli, driver, laboratory, paths

E, NU = 100e6, 0.25
K, G = E / (3 * (1 - 2 * NU)), E / (2 * (1 + NU))
P0 = 200e3


def _iso(p=P0):
    return paths.Stage("isotropic", p=p, n_steps=4)


def test_elastic_drained_cycles_are_closed_loops_with_the_exact_answers():
    stages = [_iso()] + paths.cyclic_stages(2, q_max=150e3, q_min=-50e3, d_eps=2e-4)
    res = paths.run_programme(LinearElastic(E, NU), stages)
    shear = res.stage > 1
    # Triaxial elasticity: q = E eps_a, eps_v = (1 - 2 nu) eps_a, p = p0 + q / 3.
    np.testing.assert_allclose(res.q[shear], E * res.eps_a[shear], rtol=1e-9, atol=1e-3)
    np.testing.assert_allclose(res.eps_v[shear] - res.eps_v[res.meta["stage_ends"][0]],
                               (1 - 2 * NU) * res.eps_a[shear], rtol=1e-9, atol=1e-14)
    np.testing.assert_allclose(res.p[shear], P0 + res.q[shear] / 3, rtol=1e-9)
    # Each stage ends exactly on its target (landing step), so the loops close.
    ends = res.meta["stage_ends"][1:]
    np.testing.assert_allclose(res.q[ends], [150e3, -50e3] * 2, atol=1e-8 * P0)
    np.testing.assert_allclose(res.eps_a[ends], [1.5e-3, -0.5e-3] * 2, atol=1e-12)
    assert list(np.unique(res.stage)) == [0, 1, 2, 3, 4, 5]


def test_elastic_undrained_cycles_keep_p_and_give_3G():
    stages = [_iso()] + paths.cyclic_stages(2, drained=False, eps_max=1e-3, eps_min=-1e-3,
                                            d_eps=1e-4)
    res = paths.run_programme(LinearElastic(E, NU), stages)
    shear = res.stage > 1
    np.testing.assert_allclose(res.p[shear], P0, rtol=1e-9)
    np.testing.assert_allclose(res.q[shear], 3 * G * res.eps_a[shear], rtol=1e-9, atol=1e-3)
    np.testing.assert_allclose(res.eps_v[shear], res.eps_v[res.meta["stage_ends"][0]],
                               atol=1e-15)
    ends = res.meta["stage_ends"][1:]
    np.testing.assert_allclose(res.eps_a[ends], [1e-3, -1e-3] * 2, atol=1e-12)


def _h3d():
    return H3DMaterial(default_parameters().with_overrides(orientations="turned:12x12x12+sym"))


@pytest.mark.parametrize("at", [0.005, 0.02])
def test_h3d_unloading_is_at_least_twice_as_stiff_as_loading(at):
    d = 1e-4
    stages = [paths.Stage("isotropic", p=P0), paths.Stage("drained", eps_a=at, d_eps=d),
              paths.Stage("drained", eps_a=at - 2 * d, d_eps=d)]
    res = paths.run_programme(_h3d(), stages)
    end = res.meta["stage_ends"][1]
    loading = (res.q[end] - res.q[end - 1]) / (res.eps_a[end] - res.eps_a[end - 1])
    unloading = (res.q[end + 1] - res.q[end]) / (res.eps_a[end + 1] - res.eps_a[end])
    assert loading > 0 and unloading > 2 * loading, (loading, unloading)
    assert res.eps_a[end] == pytest.approx(at, abs=1e-12)


def test_h3d_buckled_meso_structures_stay_buckled_through_cycles():
    mat = _h3d()
    buckled = []

    def keep(step, driver):
        lay = kernel_layout
        st = lay.status(driver.state, mat.orientations.size)[0].astype(np.int64)
        buckled.append((st & 3) != 0)

    opt = driver.DriverOptions(on_step=keep)
    stages = [paths.Stage("isotropic", p=P0)] + paths.cyclic_stages(
        3, q_max=500e3, q_min=50e3, d_eps=2e-4)
    res = paths.run_programme(mat, stages, options=opt)
    assert res.quantities["buckled_fraction"][-1] > 0.05
    for before, after in zip(buckled, buckled[1:], strict=False):
        assert np.all(after[before])  # once buckled, buckled for good
    assert np.all(np.diff(res.quantities["buckled_fraction"]) >= 0.0)


def test_first_undrained_branch_of_cyclic_equals_undrained():
    mat = _h3d()
    iso = laboratory.isotropic_compression(mat, P0, 20)
    und = laboratory.undrained_triaxial(mat, iso.state, 0.01, 1e-4, strain=iso.end_strain)
    cyc = paths.run_programme(mat, paths.cyclic_stages(1, drained=False, eps_max=0.01,
                                                       eps_min=0.0, d_eps=1e-4),
                              state=iso.state, strain=iso.end_strain)
    branch = slice(0, und.n_steps + 1)
    for name in ("q", "p", "eps_a", "eps_v"):
        np.testing.assert_array_equal(getattr(cyc, name)[branch], getattr(und, name), name)
    np.testing.assert_array_equal(cyc.events[branch], und.events)


def test_programme_file(tmp_path):
    f = tmp_path / "prog.toml"
    f.write_text('axis = "x1"\n[[stage]]\ntype = "isotropic"\np = 100e3\nn_steps = 4\n'
                 '[[stage]]\ntype = "drained"\nq = 150e3\nd_eps = 2e-4\n'
                 '[[stage]]\ntype = "undrained"\nq = 0.0\nd_eps = 2e-4\n')
    stages, axis = paths.load_programme(f)
    res = paths.run_programme(LinearElastic(E, NU), stages, axis)
    ends = res.meta["stage_ends"]
    np.testing.assert_allclose(res.p[ends[0]], 100e3, rtol=1e-9)
    np.testing.assert_allclose(res.q[ends[1:]], [150e3, 0.0], atol=1e-8 * 100e3)
    np.testing.assert_allclose(res.p[ends[2]], res.p[ends[1]], rtol=1e-9)  # undrained: p held


@pytest.mark.parametrize("text, message", [
    ("[[stage]]\ntype = \"sheared\"\n", "stage type = 'sheared'"),
    ("[[stage]]\ntype = \"drained\"\n", "exactly one target"),
    ("[[stage]]\ntype = \"isotropic\"\np = -3.0\n", "p = -3.0"),
    ("[[stage]]\ntype = \"drained\"\nq = 1e5\nd_eps = 0.0\n", "d_eps = 0.0"),
    ("[[stage]]\ntype = \"drained\"\nq = 1e5\nspeed = 2\n", "speed"),
    ("axis = \"x7\"\n[[stage]]\ntype = \"isotropic\"\np = 1e5\n", "x7"),
    ("[[stage]\n", "not readable TOML"),
    ("title = 3\n", "title"),
])
def test_bad_programme_files_name_the_value(tmp_path, text, message):
    f = tmp_path / "bad.toml"
    f.write_text(text)
    with pytest.raises(driver.DriverError, match=message):
        paths.load_programme(f)


def test_unreachable_target_is_an_error_naming_it():
    stages = [paths.Stage("isotropic", p=P0), paths.Stage("drained", q=5e6, d_eps=1e-3)]
    with pytest.raises(driver.DriverError, match="q = 5000000.0 Pa is not reached"):
        paths.run_programme(_h3d(), stages)


def test_cli_cyclic_and_path_give_the_python_numbers(tmp_path):
    common = ["--material", "elastic", "--young", str(E), "--poisson", str(NU), "--p0",
              str(P0), "--n-iso", "4", "--d-eps", "2e-4", "--no-png"]
    assert cli.main(["cyclic", "--q-max", "150e3", "--q-min=-50e3", "--cycles", "2",
                     *common, "--out", str(tmp_path / "cyc")]) == 0
    out = driver.read_csv(tmp_path / "cyc.csv")
    stages = [_iso()] + paths.cyclic_stages(2, q_max=150e3, q_min=-50e3, d_eps=2e-4)
    py = paths.run_programme(LinearElastic(E, NU), stages, test="cyclic")
    py.to_csv(tmp_path / "py.csv")
    ref = driver.read_csv(tmp_path / "py.csv")
    for col in ("stage", "eps_a", "q_Pa", "p_Pa", "eps_v"):
        np.testing.assert_array_equal(out[col], ref[col], err_msg=col)
    prog = tmp_path / "prog.toml"
    prog.write_text('[[stage]]\ntype = "isotropic"\np = 1e5\nn_steps = 4\n'
                    '[[stage]]\ntype = "undrained"\neps_a = 1e-3\nd_eps = 2e-4\n')
    assert cli.main(["path", str(prog), *common, "--out", str(tmp_path / "prog")]) == 0
    out = driver.read_csv(tmp_path / "prog.csv")
    np.testing.assert_allclose(out["q_Pa"][-1], 3 * G * 1e-3, rtol=1e-9)


@pytest.mark.parametrize("args, message", [
    (["cyclic", "--q-max", "1e5"], "q_min = None"),
    (["cyclic", "--q-max", "1e5", "--q-min", "nan"], "q_min = nan"),
    (["cyclic", "--q-max", "1e5", "--q-min", "0", "--cycles", "0"], "cycles = 0"),
    (["cyclic", "--q-max", "1e5", "--q-min", "0", "--eps-min", "0"], "one pair"),
    (["path"], "give the programme file"),
    (["path", "/no/such/prog.toml"], "/no/such/prog.toml"),
])
def test_cli_cyclic_and_path_bad_input_exits_2(capsys, args, message):
    assert cli.main([*args, "--material", "elastic", "--no-png", "--out", "/tmp/h3d-x"]) == 2
    assert message in capsys.readouterr().err.strip().splitlines()[-1]


def test_cli_cyclic_that_cannot_reach_its_limit_exits_1_and_keeps_the_steps(tmp_path, capsys):
    args = ["cyclic", "--q-max", "5e6", "--q-min", "0", "--cycles", "1", "--d-eps", "1e-3",
            "--orientations", "turned:12x12x12+sym", "--no-png", "--out", str(tmp_path / "c")]
    assert cli.main(args) == 1
    assert "is not reached" in capsys.readouterr().err
    assert len(driver.read_csv(tmp_path / "c.csv")["q_Pa"]) > 21  # isotropic + shear steps
