"""Central differences of a material's stress update, for the tangent tests."""

from __future__ import annotations

import numpy as np


def central_differences(mat, state: np.ndarray, de: np.ndarray, h: float) -> np.ndarray:
    """d stress / d deps of point 0 of ``state`` at the increment ``de`` ([6]), by
    central differences of step ``h`` on each Mandel component ([6, 6])."""
    fd = np.zeros((6, 6))
    for c in range(6):
        out = []
        for sign in (1.0, -1.0):
            dd = np.array(de, dtype=float)
            dd[c] += sign * h
            sp, s2 = np.zeros((1, 6)), np.empty_like(state)
            mat.update(dd[None, :], state, sp, None, s2)
            out.append(sp[0])
        fd[:, c] = (out[0] - out[1]) / (2 * h)
    return fd
