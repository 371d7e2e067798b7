"""What the regression net stores and how a point is rerun (shared by ``make_net.py`` and
``tests/test_regression_net.py``).

A point of the net is rebuilt through the public interface only, so that the net
survives a change of the state layout: its material from a row of the parameter table
and its orientation (three Euler angles, ``euler_rotation``, eq. 4: a one-orientation
set) or a named small set; its starting state from ``initial_state`` and a history of
``update`` calls (an isotropic compression, optionally one more increment), each
followed by ``commit_events`` and ``commit_renewal`` as the drivers do (the second one
optionally not, which leaves pending flags in the starting state); then the stored step
``update(deps)``. Its outputs are read with public methods only (``meso_state``,
``quantities``, ``pending_events``, ``stress_of``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from h3d_fenicsx.law.h3d import H3DMaterial
from h3d_fenicsx.law.orientations import OrientationSet, euler_rotation, orientation_set
from h3d_fenicsx.law.parameters import H3DParameters

#: Float columns of the parameter table.
PARAM_FLOATS = ("kn", "kt_over_kn", "phi_g", "e0", "r_g", "renewal_strain", "renewal_load")
#: Integer columns: hexagon-wise buckling, literal localisation, renewal "turnover",
#: kernel sub-steps, event mode.
PARAM_INTS = ("hexagon", "literal", "renewal", "substeps", "event_mode")
#: Floats of ``meso_state`` stored per meso-structure of the new state.
MESO_FLOATS = ("l1", "l2", "l3", "d1", "d3", "alpha_a", "alpha_b", "t1", "t3")
#: Per meso-structure regime flags, one bit each (the kernel's status bits, read back
#: through ``meso_state``).
FLAG_BITS = ("buckled_a", "buckled_b", "flagged_a", "flagged_b", "sliding_a", "sliding_b")
#: Threshold bands a point may have been built near (index = stored code).
BANDS = ("none", "opening", "sliding", "buckling")
#: Half-width of every band in its own unit: 2 r_g (opening: the overlap of contact 1
#: or 3 past the opening criterion), tan(phi_g) N (sliding: |T| of the elastic trial
#: against the Coulomb cone), rad (buckling: the opening angle of a hexagon against the
#: angle at which contact 2 or 4 opens or the hexagon flattens).
BAND_WIDTH = 1e-9
#: Starting-state kinds (index = stored code), from the state's flags.
KINDS = ("isotropic", "elastic", "sliding", "mixed")


@dataclass
class Group:
    """The arrays of one group of points (one orientation each, or one small set)."""

    name: str
    set_name: str          # "" for one-orientation points
    data: dict[str, np.ndarray]

    @property
    def n(self) -> int:
        return self.data["param"].shape[0]


_PARAMS: dict[tuple, H3DParameters] = {}


def parameters(table: dict[str, np.ndarray], i: int, set_name: str) -> H3DParameters:
    """Row ``i`` of the parameter table as validated parameters (cached by value)."""
    key = (set_name,) + tuple(float(table[k][i]) for k in PARAM_FLOATS + PARAM_INTS)
    if key not in _PARAMS:
        _PARAMS[key] = _parameters(table, i, set_name)
    return _PARAMS[key]


def _parameters(table, i, set_name) -> H3DParameters:
    f = {k: float(table[k][i]) for k in PARAM_FLOATS}
    return H3DParameters(
        kn=f["kn"], kt_over_kn=f["kt_over_kn"], phi_g=f["phi_g"], e0=f["e0"], r_g=f["r_g"],
        orientations=set_name or "product:1x1x1",
        localisation="literal" if table["literal"][i] else "normal",
        buckling="hexagon" if table["hexagon"][i] else "meso",
        substeps=int(table["substeps"][i]),
        renewal="turnover" if table["renewal"][i] else "none",
        renewal_strain=f["renewal_strain"], renewal_load=f["renewal_load"])


def one_orientation(angles) -> OrientationSet:
    """The set of one meso-structure with Euler angles (theta, phi, psi), weight 1."""
    p = euler_rotation(float(angles[0]), float(angles[1]), float(angles[2]))
    return OrientationSet(name="one", rotations=p[None], weights=np.ones(1))


def material(table: dict[str, np.ndarray], i: int, set_name: str = "",
             angles=None) -> H3DMaterial:
    """The material of row ``i``: one orientation (``angles``) or the named set."""
    params = parameters(table, i, set_name)
    oset = orientation_set(set_name) if set_name else one_orientation(angles)
    return H3DMaterial(params, orientations=oset, event_mode=bool(table["event_mode"][i]))


def _step(mat: H3DMaterial, state: np.ndarray, deps: np.ndarray, commit: bool) -> np.ndarray:
    out = np.empty_like(state)
    mat.update(np.ascontiguousarray(deps), state, np.empty((state.shape[0], 6)), None, out)
    if commit:
        mat.commit_events(out)
        mat.commit_renewal(out)
    return out


def start_state(mat: H3DMaterial, e_iso: np.ndarray, shear: np.ndarray,
                has_shear: np.ndarray, commit_shear: np.ndarray) -> np.ndarray:
    """The starting states ``[n, m]`` of ``n`` points sharing ``mat`` (module doc).

    ``e_iso[n]``: compressive isotropic strain of the first step; ``shear[n, 6]``: the
    second increment (Mandel, tension positive), applied where ``has_shear``, then
    committed where ``commit_shear``.
    """
    n = e_iso.shape[0]
    iso = -e_iso[:, None] * np.array([1.0, 1.0, 1.0, 0.0, 0.0, 0.0])
    state = _step(mat, mat.initial_state(n), iso, True)
    for commit in (True, False):
        rows = np.flatnonzero(has_shear & (commit_shear == commit))
        if rows.size:
            state[rows] = _step(mat, np.ascontiguousarray(state[rows]), shear[rows], commit)
    return state


def flags_of(mat: H3DMaterial, state: np.ndarray, ms: dict | None = None) -> np.ndarray:
    """Per meso-structure regime flags ``[n, K]`` (uint8, bits in FLAG_BITS order);
    ``ms`` the ``meso_state`` of ``state`` if already read."""
    ms = mat.meso_state(state) if ms is None else ms
    out = np.zeros(ms["l1"].shape, dtype=np.uint8)
    for b, name in enumerate(FLAG_BITS):
        out |= (ms[name].astype(np.uint8) << b)
    return out


def run(mat: H3DMaterial, state0: np.ndarray, deps: np.ndarray) -> dict[str, np.ndarray]:
    """The stored step and what is read of it (the outputs the net keeps)."""
    n = state0.shape[0]
    deps = np.ascontiguousarray(deps)
    stress, tangent, state1 = np.empty((n, 6)), np.empty((n, 6, 6)), np.empty_like(state0)
    mat.update(deps, state0, stress, tangent, state1)
    stress_nt, state1_nt = np.empty((n, 6)), np.empty_like(state0)
    mat.update(deps, state0, stress_nt, None, state1_nt)
    ms = mat.meso_state(state1)
    committed = state1.copy()
    mat.commit_events(committed)
    mat.commit_renewal(committed)
    return {
        "stress": stress,
        "stress_no_tangent": stress_nt,
        "tangent": tangent,
        "meso": np.stack([ms[k] for k in MESO_FLOATS], axis=-1),
        "flags": flags_of(mat, state1, ms),
        "pending": mat.pending_events(state1),
        "void_ratio": mat.quantities(state1)["void_ratio"],
        "committed_stress": mat.stress_of(committed),
        "committed_flags": flags_of(mat, committed),
    }


def kind_of(flags0: np.ndarray, has_shear: np.ndarray) -> np.ndarray:
    """Starting-state kind per point from its flags ``[n, K]`` (KINDS codes)."""
    buck = (flags0 & 0b1111) != 0
    alive_a = (flags0 & 1) == 0
    alive_b = (flags0 & 2) == 0
    sl_a = ((flags0 & 16) != 0) & alive_a
    sl_b = ((flags0 & 32) != 0) & alive_b
    n_alive = alive_a.sum(1) + alive_b.sum(1)
    n_slide = sl_a.sum(1) + sl_b.sum(1)
    kind = np.where(n_slide == 0, 1, np.where(n_slide == n_alive, 2, 3))
    kind = np.where(buck.any(1), 3, kind)
    return np.where(has_shear, kind, 0)


def mean_pressure(stress: np.ndarray) -> np.ndarray:
    """p = -tr(sigma)/3 (compression positive), floored at 1e-3 of the stress norm and
    1 mPa (a buckled point carries no stress)."""
    p = -stress[:, :3].mean(axis=1)
    return np.maximum.reduce([p, 1e-3 * np.linalg.norm(stress, axis=1),
                              np.full(p.shape, 1e-3)])


def tan_phi(table, i) -> float:
    return math.tan(math.radians(float(table["phi_g"][i])))
