"""Isotropic linear elasticity through the batched material interface.

The reference law of the test suite: exact answers are known for every
homogeneous test, so it verifies the FE operator, the solver and the drivers
independently of the 3D-H law.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from h3d_fenicsx.law.material import Material, check_update_arrays

#: State layout per point: stress (Mandel, 6) then total strain (Mandel, 6).
_STRESS = slice(0, 6)
_STRAIN = slice(6, 12)


def elastic_stiffness(young: float, poisson: float) -> np.ndarray:
    """Isotropic stiffness as a 6x6 Mandel matrix, ``C = 3K J + 2G K``."""
    lam = young * poisson / ((1.0 + poisson) * (1.0 - 2.0 * poisson))
    mu = young / (2.0 * (1.0 + poisson))
    c = np.zeros((6, 6))
    c[:3, :3] = lam
    c[np.arange(6), np.arange(6)] += 2.0 * mu
    return c


@numba.njit(cache=True, nogil=True)
def _elastic_update(c, deps, state0, stress, tangent, state1, with_tangent):
    n = deps.shape[0]
    for p in range(n):
        for i in range(6):
            s = state0[p, i]
            for j in range(6):
                s += c[i, j] * deps[p, j]
            stress[p, i] = s
            state1[p, i] = s
            state1[p, 6 + i] = state0[p, 6 + i] + deps[p, i]
        if with_tangent:
            for i in range(6):
                for j in range(6):
                    tangent[p, i, j] = c[i, j]


class LinearElastic(Material):
    """Hooke's law ``sigma1 = sigma0 + C : deps``.

    Args:
        young: Young's modulus E (Pa), > 0.
        poisson: Poisson's ratio nu, in (-1, 0.5).
    """

    state_size = 12
    state_layout = "elastic-v1: stress (6), strain (6), Mandel"
    quantity_names = ("volumetric_strain",)

    def __init__(self, young: float, poisson: float):
        if not (math.isfinite(young) and young > 0.0):
            raise ValueError(f"Young's modulus E = {young!r} Pa is not allowed: it must be > 0")
        if not (math.isfinite(poisson) and -1.0 < poisson < 0.5):
            raise ValueError(
                f"Poisson's ratio nu = {poisson!r} is not allowed: it must be in (-1, 0.5)"
            )
        self.young = float(young)
        self.poisson = float(poisson)
        self.stiffness = elastic_stiffness(self.young, self.poisson)
        self._dummy_tangent = np.zeros((1, 6, 6))

    def initial_state(self, n: int) -> np.ndarray:
        return np.zeros((n, self.state_size))

    def update(self, deps, state0, stress, tangent, state1) -> None:
        check_update_arrays(self, deps, state0, stress, tangent, state1)
        with_tangent = tangent is not None
        t = tangent if with_tangent else self._dummy_tangent
        _elastic_update(self.stiffness, deps, state0, stress, t, state1, with_tangent)

    def stress_of(self, state: np.ndarray) -> np.ndarray:
        return np.ascontiguousarray(state[:, _STRESS])

    def quantities(self, state: np.ndarray) -> dict[str, np.ndarray]:
        return {"volumetric_strain": state[:, 6] + state[:, 7] + state[:, 8]}

    def describe(self) -> dict:
        return {"material": "elastic", "young": self.young, "poisson": self.poisson}
