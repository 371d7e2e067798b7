"""Parameters of the 3D-H law: eq. (20), validation, TOML and the command line."""

import argparse
import math

import pytest

from h3d_fenicsx.law.parameters import (
    E0_MAX,
    E0_MIN,
    H3DParameters,
    add_arguments,
    alpha0_to_e0,
    default_parameters,
    e0_to_alpha0,
    from_args,
)

BASE = dict(kn=1.5e5, kt_over_kn=0.5, phi_g=27.0, e0=0.53, r_g=3e-4)


@pytest.mark.parametrize("e0, alpha0", [(0.43, 45.61), (0.53, 48.12), (0.63, 50.79),
                                        (0.70, 52.80)])
def test_e0_to_alpha0_notes_values(e0, alpha0):
    # H3D-NOTES §3 (values independent of this code)
    assert abs(e0_to_alpha0(e0) - alpha0) < 0.01


def test_eq20_closed_form_and_round_trip():
    # eq. (20) at 45 deg by hand: c = 1/sqrt2 -> e0 = (6 + 2 sqrt2 - 3 - sqrt2)/pi - 1
    c = 1.0 / math.sqrt(2.0)
    e45 = (-4 * c**3 - 6 * c**2 + 4 * c + 6) / math.pi - 1
    assert alpha0_to_e0(45.0) == pytest.approx(e45, rel=1e-14)
    assert alpha0_to_e0(45.0) == pytest.approx(0.40509, abs=1e-5)
    for a in (45.0, 46.3, 50.0, 60.0, 70.0, 74.0):
        assert e0_to_alpha0(alpha0_to_e0(a)) == pytest.approx(a, abs=1e-9)
    for e in (0.41, 0.5, 0.8, 1.0, 1.08):
        assert alpha0_to_e0(e0_to_alpha0(e)) == pytest.approx(e, abs=1e-12)


def test_eq20_domain_limits():
    # upper limit: maximum of eq. (20), d e0/d cos = 0 at cos = (sqrt(7/3) - 1)/2
    amax = math.degrees(math.acos((math.sqrt(7 / 3) - 1) / 2))
    assert amax == pytest.approx(74.71, abs=0.01)
    assert E0_MIN == pytest.approx(0.405, abs=1e-3) and E0_MAX == pytest.approx(1.0895, abs=1e-3)
    assert e0_to_alpha0(E0_MIN) == pytest.approx(45.0, abs=1e-9)
    assert e0_to_alpha0(E0_MAX) == pytest.approx(amax, abs=1e-4)
    # strictly increasing inside
    es = [alpha0_to_e0(45.0 + 0.5 * i) for i in range(59)]
    assert all(b > a for a, b in zip(es, es[1:], strict=False))


@pytest.mark.parametrize("e0", [0.40, 0.3, 1.1, 2.0, float("nan"), float("inf")])
def test_e0_outside_domain_is_an_error(e0):
    with pytest.raises(ValueError, match=r"e0 = .* must be in \[0\.40509, 1\.0894"):
        e0_to_alpha0(e0)
    with pytest.raises(ValueError, match="e0"):
        H3DParameters(**{**BASE, "e0": e0})


@pytest.mark.parametrize("alpha", [44.9, 74.8, 90.0])
def test_alpha0_outside_domain_is_an_error(alpha):
    with pytest.raises(ValueError, match=r"alpha0 = .* \[45\.0000, 74\.7066\]"):
        alpha0_to_e0(alpha)


@pytest.mark.parametrize(
    "key, value, pattern",
    [
        ("kn", 0.0, r"kn = 0\.0 N/m .* must be > 0"),
        ("kn", -1.0, r"kn = -1\.0 N/m .* must be > 0"),
        ("kn", float("nan"), r"kn = nan N/m .* finite"),
        ("kt_over_kn", -0.1, r"kt = .* must be >= 0"),
        ("phi_g", 0.0, r"phi_g = 0\.0 deg .* \(0, 55\]"),
        ("phi_g", 56.0, r"phi_g = 56\.0 deg .* \(0, 55\]"),
        ("phi_g", float("inf"), r"phi_g = inf deg .* finite"),
        ("r_g", 0.0, r"r_g = 0\.0 m .* must be > 0"),
        ("r_g", -3e-4, r"r_g = -0\.0003 m .* must be > 0"),
        ("localisation", "affine", r"localisation = 'affine' .* normal, literal"),
        ("buckling", "never", r"buckling = 'never' .* meso, hexagon"),
        ("orientations", "lebedev:50", r"unknown orientation set 'lebedev:50'.*default"),
    ],
)
def test_bad_values_name_value_and_range(key, value, pattern):
    with pytest.raises(ValueError, match=pattern):
        H3DParameters(**{**BASE, key: value})


def test_kt_and_ratio():
    p = H3DParameters(**{k: v for k, v in BASE.items() if k != "kt_over_kn"}, kt=3e4)
    assert p.kt_over_kn == pytest.approx(0.2)
    assert H3DParameters(**{**BASE, "kt_over_kn": None}).kt_over_kn == 0.5
    with pytest.raises(ValueError, match="disagree"):
        H3DParameters(**BASE, kt=1.0)
    with pytest.raises(ValueError, match=r"kt = -5\.0 N/m"):
        H3DParameters(**{k: v for k, v in BASE.items() if k != "kt_over_kn"}, kt=-5.0)


def test_default_set_and_derived():
    p = default_parameters()
    assert p.kn / p.r_g == pytest.approx(5e8)
    assert p.alpha0 == pytest.approx(48.12, abs=0.01)
    assert p.kt == pytest.approx(p.kt_over_kn * p.kn)
    # eq. (18) at alpha0
    a = math.radians(p.alpha0)
    assert p.meso_volume0 == pytest.approx(32 * p.r_g**3 * math.sin(a) ** 2
                                           * (math.cos(a) / 3 + 0.5))


def test_with_overrides_and_to_dict():
    p = H3DParameters(**BASE)
    q = p.with_overrides(kn=3e5)
    assert q.kt == pytest.approx(1.5e5) and q.kt_over_kn == 0.5  # ratio kept
    r = p.with_overrides(kt=1e4)
    assert r.kt_over_kn == pytest.approx(1e4 / 1.5e5)
    assert H3DParameters(**p.to_dict()) == p
    with pytest.raises(ValueError, match="unknown parameter"):
        p.with_overrides(friction=30)
    with pytest.raises(ValueError, match=r"phi_g = 60"):
        p.with_overrides(phi_g=60)


def test_from_toml(tmp_path):
    f = tmp_path / "p.toml"
    f.write_text('kn = 2e5\nkt_over_kn = 0.4\nphi_g = 30.0\ne0 = 0.63\nr_g = 4e-4\n'
                 'orientations = "product:8x8x8"\nbuckling = "hexagon"\n')
    p = H3DParameters.from_toml(f)
    assert (p.kn, p.kt, p.phi_g, p.buckling) == (2e5, pytest.approx(8e4), 30.0, "hexagon")
    assert p.alpha0 == pytest.approx(50.79, abs=0.01)
    f.write_text(f.read_text() + "stiffness = 3\nfoo = 1\n")
    with pytest.raises(ValueError, match="unknown key.*foo, stiffness"):
        H3DParameters.from_toml(f)
    with pytest.raises(FileNotFoundError, match="does not exist"):
        H3DParameters.from_toml(tmp_path / "missing.toml")
    f.write_text("kn = 2e5\n")
    with pytest.raises(ValueError, match="missing key.*e0"):
        H3DParameters.from_toml(f)
    f.write_text("kn = = 2\n")
    with pytest.raises(ValueError, match="not valid TOML"):
        H3DParameters.from_toml(f)


def test_command_line(tmp_path):
    parser = add_arguments(argparse.ArgumentParser())
    p = from_args(parser.parse_args([]))
    assert p == default_parameters()
    p = from_args(parser.parse_args(["--e0", "0.63", "--phi-g", "30", "--kt-over-kn", "0.3",
                                     "--orientations", "product:6x6x8", "--localisation",
                                     "literal"]))
    assert (p.e0, p.phi_g, p.kt_over_kn, p.orientations, p.localisation) == (
        0.63, 30.0, 0.3, "product:6x6x8", "literal")
    f = tmp_path / "p.toml"
    f.write_text("kn = 1e5\nphi_g = 25.0\ne0 = 0.5\nr_g = 2e-4\n")
    p = from_args(parser.parse_args(["--params", str(f), "--kn", "2e5"]))
    assert (p.kn, p.r_g, p.kt) == (2e5, 2e-4, pytest.approx(1e5))
    with pytest.raises(ValueError, match=r"e0 = 2\.0"):
        from_args(parser.parse_args(["--e0", "2"]))
