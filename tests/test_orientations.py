"""Orientation sets over SO(3): eq. (4)-(5), weights, isotropy, symmetry reduction."""

import numpy as np
import pytest

from h3d_fenicsx.law.material import mandel_from_tensor, tensor_from_mandel
from h3d_fenicsx.law.orientations import (
    ALIASES,
    _match,
    euler_rotation,
    orientation_set,
    symmetry_group,
    turn_rotation,
)


def test_eq5_closed_form():
    rng = np.random.default_rng(0)
    for th, ph, ps in rng.uniform(0, 2 * np.pi, (5, 3)):
        c, s = np.cos, np.sin
        p5 = np.array([
            [c(ph), -s(th) * s(ph), -c(th) * s(ph)],
            [-s(ph) * s(ps), c(th) * c(ps) - s(th) * c(ph) * s(ps),
             -s(th) * c(ps) - c(th) * c(ph) * s(ps)],
            [s(ph) * c(ps), c(th) * s(ps) + s(th) * c(ph) * c(ps),
             -s(th) * s(ps) + c(th) * c(ps) * c(ph)],
        ])
        np.testing.assert_allclose(euler_rotation(th, ph, ps), p5, atol=1e-15)


def _average_ptdp(oset, d):
    return np.einsum("k,kai,ab,kbj->ij", oset.weights, oset.rotations, d, oset.rotations)


@pytest.mark.parametrize("name", ["product:8x8x8", "turned:8x8x8", "product:4x4x4",
                                  "turned:12x12x12", "product:16x16x16"])
def test_full_sets_are_exactly_isotropic(name):
    o = orientation_set(name)
    assert o.weights.sum() == pytest.approx(1.0, abs=1e-14)
    assert np.all(o.weights > 0)
    rng = np.random.default_rng(1)
    for _ in range(3):
        d = rng.standard_normal((3, 3))
        d = d + d.T
        np.testing.assert_allclose(_average_ptdp(o, d), np.trace(d) / 3 * np.eye(3), atol=1e-14)


def test_mandel_rotation_matches_tensor_rotation():
    o = orientation_set("turned:4x4x4")
    r = o.mandel_rotations()
    rng = np.random.default_rng(2)
    v = rng.standard_normal(6)
    t = tensor_from_mandel(v)
    loc = np.einsum("kia,ab,kjb->kij", o.rotations, t, o.rotations)
    np.testing.assert_allclose(r @ v, mandel_from_tensor(loc), atol=1e-14)
    np.testing.assert_allclose(np.einsum("kji,kjl->kil", r, r), np.broadcast_to(np.eye(6), r.shape),
                               atol=1e-14)


def test_symmetry_group_is_d4():
    g = [m for m, _ in symmetry_group()]
    assert len(g) == 8
    for a in g:
        assert np.linalg.det(a) == pytest.approx(1.0)
        assert abs(a[0, 0]) == 1.0  # n stays on its axis
        for b in g:
            assert any(np.array_equal(a @ b, c) for c in g)  # closed
    assert sum(s for _, s in symmetry_group()) == 4  # 4 elements swap A and B


@pytest.mark.parametrize("name, size, group", [("product:8x8x8+sym", 64, 8),
                                               ("turned:16x16x16+sym", 512, 8),
                                               # n_psi = 6: no quarter turn about n
                                               ("product:8x8x6+sym", 96, 4),
                                               # one theta: only the turns about n
                                               ("axisym:8x8+sym", 16, 4),
                                               # odd sizes: no symmetry at all
                                               ("product:5x3x3+sym", 45, 1)])
def test_reduction_only_where_exact(name, size, group):
    o = orientation_set(name)
    assert (o.size, o.group_size) == (size, group)
    assert o.weights.sum() == pytest.approx(1.0, abs=1e-14)
    full = orientation_set(name.removesuffix("+sym"))
    # each representative carries the weight of its whole class
    j = np.argmax(o.rotations.reshape(-1, 9) @ full.rotations.reshape(-1, 9).T, axis=1)
    np.testing.assert_allclose(full.rotations[j], o.rotations, atol=1e-14)
    np.testing.assert_allclose(o.weights, group * full.weights[j], rtol=1e-12)
    # and every full entry is g P of some representative, g in the group
    if group == 8 and full.size <= 512:
        images = np.concatenate([np.einsum("ij,kjl->kil", g, o.rotations)
                                 for g, _ in symmetry_group()])
        d = np.abs(images.reshape(-1, 1, 9) - full.rotations.reshape(1, -1, 9)).max(axis=2)
        assert np.all(d.min(axis=0) < 1e-12)


def test_reduced_set_keeps_the_response_average():
    # local stresses diag(a, b, b) (A and B alike): the reduced set averages them to the
    # same global tensor as the full set (and to the isotropic one), for any a, b
    for name in ("product:8x8x8", "turned:8x8x8"):
        full, red = orientation_set(name), orientation_set(name + "+sym")
        d = np.diag([3.0, -1.0, -1.0])
        np.testing.assert_allclose(_average_ptdp(red, d), _average_ptdp(full, d), atol=1e-14)
        np.testing.assert_allclose(_average_ptdp(red, d), np.eye(3) / 3, atol=1e-14)


def test_turned_set_aligns_no_class_with_axes():
    o = orientation_set("turned:8x8x8+sym")
    q = turn_rotation()
    assert np.allclose(q @ q.T, np.eye(3)) and np.linalg.det(q) == pytest.approx(1.0)
    for axis in range(3):
        # loading axisymmetric about x_axis: a class is fixed by the squared direction
        # cosines of n and the unordered pair for t, w; all classes must be distinct
        c = o.rotations[:, :, axis] ** 2
        key = np.round(np.c_[c[:, 0], np.sort(c[:, 1:], axis=1)], 9)
        assert len(np.unique(key, axis=0)) == o.size
    # whereas the product grid has whole theta rings of copies for loading along x1
    p = orientation_set("product:8x8x8+sym")
    c = p.rotations[:, :, 0] ** 2
    key = np.round(np.c_[c[:, 0], np.sort(c[:, 1:], axis=1)], 9)
    assert len(np.unique(key, axis=0)) < p.size / 4


def test_names_and_errors():
    assert "default" in ALIASES
    assert orientation_set("default") is orientation_set("default")  # cached
    for bad in ("lebedev", "product:8x8", "turned:8x8x8x8", "axisym:8x8x8", "product:0x4x4",
                "product:8x8x8+sum"):
        with pytest.raises(ValueError, match=r"unknown orientation set .*default.*product:"):
            orientation_set(bad)


def test_reflections_are_refused():
    from h3d_fenicsx.law.orientations import OrientationSet

    mirror = np.diag([1.0, 1.0, -1.0])[None]
    with pytest.raises(ValueError, match="rotation 0 is a reflection"):
        OrientationSet("mirror", mirror, np.ones(1))
    OrientationSet("identity", np.eye(3)[None], np.ones(1))  # a proper rotation is fine


def _match_brute_force(p, q, tol):
    """The definition of the match, O(n^2): the nearest rotation of p in max norm."""
    d = np.max(np.abs(p.reshape(len(p), 1, 9) - q.reshape(1, len(q), 9)), axis=2)
    j = np.argmin(d, axis=0)
    return np.where(d[j, np.arange(len(q))] < tol, j, -1)


def test_match_equals_brute_force():
    """The hashed lookup of the symmetry reduction finds what a brute-force search does:
    permuted copies perturbed below the tolerance, entries straddling a rounding line
    of the lookup grid (1e-6), and rotations that are not in the set."""
    rng = np.random.default_rng(3)
    p = euler_rotation(*rng.uniform(0, 2 * np.pi, (3, 300))).reshape(-1, 3, 3)
    perm = rng.permutation(300)
    q = p[perm] + rng.uniform(-1e-11, 1e-11, (300, 3, 3))
    # row 0 of p with an entry on a grid half-line, its copy just across it
    p[perm[0], 0, 0] = 0.5e-6 * (2 * 123 + 1) - 1e-12
    q[0, 0, 0] = 0.5e-6 * (2 * 123 + 1) + 1e-12
    q[1] = euler_rotation(0.1, 0.2, 0.3)  # not in p
    q[2, 1, 1] += 1e-6  # close, but beyond the tolerance
    got = _match(p, q, tol=1e-9)
    expected = _match_brute_force(p, q, 1e-9)
    np.testing.assert_array_equal(got, expected)
    assert got[0] == perm[0] and got[1] == -1 and got[2] == -1
    np.testing.assert_array_equal(got[3:], perm[3:])
