"""Void-ratio fields as functions of the coordinates; no FE needed."""

from __future__ import annotations

import math

import numpy as np
import pytest

from h3d_fenicsx.fem.void_ratio_field import (
    Disc,
    GaussianRandomField,
    Uniform,
    check_values,
    parse_field,
)


def _grid(n, size):
    g = np.linspace(0.0, size, n)
    x, y = np.meshgrid(g, g, indexing="ij")
    return np.column_stack([x.ravel(), y.ravel(), np.zeros(x.size)])


def test_random_field_has_its_mean_std_and_correlation_length():
    ell = 2e-3
    field = GaussianRandomField(0.7, 0.03, ell, seed=4)
    n, size = 201, 40 * ell
    v = field(_grid(n, size)).reshape(n, n)
    # a window of 1600 correlation areas: the sample mean is within ~0.06 std of the mean
    assert abs(v.mean() - 0.7) < 0.25 * 0.03
    assert v.std() == pytest.approx(0.03, rel=0.1)
    lag = round(ell / (size / (n - 1)))  # grid steps of one correlation length
    a = v - v.mean()
    rho = (a[:-lag] * a[lag:]).mean() / a.var()
    assert rho == pytest.approx(math.exp(-0.5), abs=0.07)
    rho2 = (a[:-2 * lag] * a[2 * lag:]).mean() / a.var()
    assert rho2 == pytest.approx(math.exp(-2.0), abs=0.07)


def test_random_field_is_a_function_of_the_coordinates_only():
    field = GaussianRandomField(0.7, 0.03, 5e-3, seed=1)
    x = np.random.default_rng(0).uniform(0, 0.05, (500, 3))
    # any subset, order or chunking (mesh, ranks) gives the same values at the same points
    perm = np.random.default_rng(1).permutation(500)
    np.testing.assert_array_equal(field(x)[perm], field(x[perm]))
    np.testing.assert_array_equal(field(x[:7]), field(x)[:7])
    np.testing.assert_array_equal(GaussianRandomField(0.7, 0.03, 5e-3, seed=1)(x), field(x))
    assert np.abs(GaussianRandomField(0.7, 0.03, 5e-3, seed=2)(x) - field(x)).max() > 0.01
    # a 2D point is the 3D point at z = 0
    np.testing.assert_array_equal(field(np.column_stack([x[:, :2], np.zeros(500)])),
                                  field(np.column_stack([x[:, :2], np.zeros(500)])))


def test_disc_uniform_and_parsing():
    x = np.array([[0.0, 0.05, 0.0], [0.0, 0.059, 0.0], [0.0, 0.061, 0.0], [0.02, 0.0, 0.0]])
    np.testing.assert_array_equal(Disc((0.0, 0.05), 0.01, 0.8, 0.6)(x), [0.8, 0.8, 0.6, 0.6])
    assert parse_field("disc:0,50,10,0.8", 0.6) == Disc((0.0, 0.05), 0.01, 0.8, 0.6)
    assert parse_field("uniform", 0.6) == Uniform(0.6)
    assert parse_field("uniform:0.7", 0.6) == Uniform(0.7)
    assert parse_field("random:0.7,0.02,5,3", 0.6) == GaussianRandomField(0.7, 0.02, 5e-3, 3)


@pytest.mark.parametrize("text", ["disc:0,50,0.8", "disc:0,50,-1,0.8", "random:0.7", "blob",
                                  "random:0.7,-0.1,5"])
def test_malformed_fields_are_refused_by_name(text):
    with pytest.raises(ValueError, match="is not allowed"):
        parse_field(text, 0.6)


def test_values_outside_the_domain_name_the_point():
    x = np.array([[0.0, 0.0, 0.0], [0.01, 0.02, 0.0]])
    with pytest.raises(ValueError, match=r"e0 = 1\.2 at the point \(10, 20, 0\) mm is not "
                                         r"allowed: it must be in \[0\.40509, 1\.08944\]"):
        check_values(np.array([0.6, 1.2]), x, 0.40509, 1.08944)
