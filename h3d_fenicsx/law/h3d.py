"""The 3D-H law (Xiong, Nicot & Yin 2017) through the batched material interface.

:class:`H3DMaterial` wraps the Numba kernel (:mod:`h3d_fenicsx.law.kernel`, where the
algorithm, the state layout, the sign convention and the tangent are documented).
Importing this module needs only numpy and numba.

Buckling events (H3D-NOTES §4). A contact *opens* when its overlap
``2 r_g - d`` falls below ``-event_tol * 2 r_g`` (``event_tol = 1e-12``: the band
sits just below zero, far above round-off of the overlaps, so an exactly touching
contact such as those of the stress-free initial state never triggers it; physically
it is the criterion N <= 0 of the notes to 1e-12 kn 2 r_g). With ``event_mode=True``
(default) ``update`` keeps the buckled set of ``state0`` frozen: a contact that would
open keeps following the contact law as if it stayed closed, so the stress stays a
smooth function of the increment, and the meso-structure (or hexagon) is only
flagged in ``state1`` (flags of ``state0`` that were not committed are kept).
:meth:`H3DMaterial.commit_events` then buckles every flagged one at once; it depends
only on the flags, so copies that are exact symmetric images of each other under a
symmetry of the loading buckle in the same commit as long as their opening criteria
do not straddle the band edge, which needs the overlap to land within round-off
(~1e-16 of 2 r_g) of the band edge in that step. With ``event_mode=False`` a
meso-structure buckles inside ``update`` at the sub-step where it opens.
"""

from __future__ import annotations

import math

import numpy as np

from h3d_fenicsx.law import kernel as _k
from h3d_fenicsx.law import kernel_lanes as _lanes
from h3d_fenicsx.law import layout as _lay
from h3d_fenicsx.law import renewal_kernel as _renewal
from h3d_fenicsx.law.material import Material, check_update_arrays
from h3d_fenicsx.law.orientations import OrientationSet, axisymmetric_projection, orientation_set
from h3d_fenicsx.law.parameters import E0_MAX, E0_MIN, H3DParameters, e0_to_alpha0, meso_volume


def _deviatoric(strain: np.ndarray) -> np.ndarray:
    """eps_d = sqrt(2/3 e : e) of Mandel strains ``[n, 6]`` (e the deviator)."""
    dev = strain.copy()
    dev[:, :3] -= strain[:, :3].mean(axis=1, keepdims=True)
    return np.sqrt(2.0 / 3.0 * np.einsum("ij,ij->i", dev, dev))


class H3DMaterial(Material):
    """The 3D-H micromechanical law, batched over quadrature points.

    Args:
        params: Validated parameters.
        orientations: Orientation set (default: ``orientation_set(params.orientations)``).
        event_mode: Flag buckling events instead of applying them (see the module doc).
        n_substeps: Equal sub-steps per step (attribute, fixed by the caller for a step);
            default ``params.substeps``.
        event_tol: Relative band of the opening criterion.
        threads: Spread the points of an update over ``NUMBA_NUM_THREADS`` threads
            (attribute; for batches of material points; bitwise the same results). Off by
            default: the FE runs one thread per MPI rank, and the calibration tool one per
            worker process.

    Raises:
        ValueError: a symmetry-reduced orientation set with the literal localisation
            (the reduction is exact only for the normal projection).
    """

    quantity_names = (
        "void_ratio",
        "volumetric_strain",
        "deviatoric_strain",
        "buckled_fraction",
        "sliding_fraction",
        "flagged_fraction",
        "mean_alpha_a",
        "mean_alpha_b",
    )

    def __init__(
        self,
        params: H3DParameters,
        orientations: OrientationSet | None = None,
        event_mode: bool = True,
        n_substeps: int | None = None,
        event_tol: float = 1e-12,
        threads: bool = False,
    ):
        if not isinstance(params, H3DParameters):
            raise TypeError("params must be an H3DParameters")
        oset = orientations if orientations is not None else orientation_set(params.orientations)
        if oset.reduced and params.localisation == "literal":
            raise ValueError(
                f"orientation set {oset.name!r} is symmetry-reduced, which is exact only with "
                "localisation 'normal'; use the set without '+sym' for 'literal'"
            )
        if not (math.isfinite(event_tol) and 0.0 <= event_tol < 1e-3):
            raise ValueError(f"event_tol = {event_tol!r} is not allowed: it must be in [0, 1e-3)")
        self.params = params
        self.orientations = oset
        self.event_mode = bool(event_mode)
        self.n_substeps = params.substeps if n_substeps is None else n_substeps
        self.event_tol = float(event_tol)
        self.threads = bool(threads)
        k = oset.size
        #: Renewal: per-point weights and the strain of the last renewal are
        #: kept after the meso-structures (``wofs`` their offset; 0 = the set's weights).
        self.renews = params.renewal == "turnover"
        self._wofs = _lay.weights_offset(k) if self.renews else 0
        #: Volumetric mechanism: the mean overlap at the last renewal follows the
        #: renewal block (``oofs`` its offset; 0 = off, the weights are removed at once).
        self.rearranges = params.volumetric == "rearrangement"
        self._oofs = _lay.overlap_offset(k) if self.rearranges else 0
        self.state_size = _lay.state_size(k, self.renews, self.rearranges)
        self.state_layout = _lay.STATE_LAYOUT + (
            f"; renewal block: weights (K), strain at the last renewal ({_lay.N_REF})"
            if self.renews else "") + (
            "; mean overlap at the last renewal (1)" if self.rearranges else "")
        self._rot = oset.mandel_rotations()
        #: Rows n n, t t, w w of the rotations, in blocks and per meso-structure
        #: ``[K, 18]`` (the vectorised kernel's tables).
        self._rot3 = _lanes.rotation_blocks(self._rot)
        self._rotk = np.ascontiguousarray(self._rot[:, :3, :].reshape(k, 18))
        self._w = np.ascontiguousarray(oset.weights)
        self._dummy_tangent = np.zeros((1, 6, 6))
        self._two_r = 2.0 * params.r_g
        self._axi = axisymmetric_projection() if oset.axisymmetric else None
        # The general kernel handles both localisations; the normal projection has a
        # faster one (same algorithm). Tests switch this to cross-check the two.
        self._general_kernel = False

    # -- state ----------------------------------------------------------------------------
    def initial_state(self, n: int, e0=None) -> np.ndarray:
        """Stress-free meso-structures: d = 2 r_g, alpha = alpha0, T = 0 (H3D-NOTES §4).

        Args:
            n: Number of points.
            e0: ``None`` (every point at the parameters' e0: the published law), or one
                initial void ratio per point (``[n]``, a void-ratio field): each point
                then starts at its own alpha0 (eq. 20) and V_d12(alpha0) (eq. 18).

        Raises:
            ValueError: an e0 outside the domain of eq. (20), naming the first such
                point and its value (never clipped).
        """
        if e0 is None:
            return self._initial_states(n, [self.params.e0], [self.params.alpha0],
                                        np.zeros(n, dtype=np.int64))
        e0 = np.asarray(e0, dtype=np.float64)
        if e0.shape != (n,):
            raise ValueError(f"e0 has shape {e0.shape}, expected ({n},): one per point")
        values, index = np.unique(e0, return_inverse=True)
        bad = ~np.isfinite(values) | (values < E0_MIN) | (values > E0_MAX)
        if np.any(bad):
            i = int(np.flatnonzero(bad[index])[0])
            raise ValueError(f"e0 = {float(e0[i])!r} at point {i} is not allowed: it must be "
                             f"in [{E0_MIN:.5f}, {E0_MAX:.5f}] (eq. 20)")
        alphas = [e0_to_alpha0(v) for v in values]
        return self._initial_states(n, values, alphas, index)

    def _initial_states(self, n, e0s, alphas, index) -> np.ndarray:
        tr = self._two_r
        k = self.orientations.size
        state = np.zeros((n, self.state_size))
        for j, (e0, alpha0) in enumerate(zip(e0s, alphas, strict=True)):
            a0 = math.radians(alpha0)
            # the kernel derives the angle from the branch and the distance (eq. 8):
            # s = l2 / (2 d1), c = sqrt(1 - s^2); l1 is built from that same c, so that
            # d2 = l1 - 2 d1 c is 2 r_g to round-off and the state is stress-free
            l2 = 2.0 * tr * math.sin(a0)
            s = 0.5 * l2 / tr
            c = math.sqrt(1.0 - s * s)
            rows = index == j
            state[rows, _lay.E0] = e0
            state[rows, _lay.V0] = meso_volume(self.params.r_g, alpha0)
            for f, value in ((_lay.L1, tr + 2.0 * tr * c), (_lay.L2, l2), (_lay.L3, l2),
                             (_lay.D1, tr), (_lay.D3, tr)):
                _lay.field(state, k, f)[rows] = value
        if self.renews:
            state[:, self._wofs:self._wofs + k] = self._w
        return state

    def initial_void_ratio(self, state: np.ndarray) -> np.ndarray:
        """The initial void ratio of each point of ``state`` (``[n]``)."""
        return np.array(state[:, _lay.E0])

    # -- interface ------------------------------------------------------------------------
    def update(self, deps, state0, stress, tangent, state1) -> None:
        check_update_arrays(self, deps, state0, stress, tangent, state1)
        nsub = self.n_substeps
        if not (isinstance(nsub, int | np.integer) and nsub >= 1):
            raise ValueError(f"n_substeps = {nsub!r} is not allowed: it must be an integer >= 1")
        if state1 is state0 or np.shares_memory(state0, state1):
            raise ValueError("state1 must not share memory with state0 (state0 is never written)")
        with_tangent = tangent is not None
        if self._axi is not None:
            self._check_axisymmetric(deps)
        p = self.params
        t = tangent if with_tangent else self._dummy_tangent
        common = (self._rot, self._w, p.kn, p.kt, p.tan_phi_g, self._two_r, int(nsub),
                  with_tangent, self.event_mode)
        if self.rearranges and not self._lanes:
            raise ValueError(f"n_substeps = {nsub!r} is not allowed with volumetric = "
                             f"{p.volumetric!r}: it must be 1")
        if self._lanes:
            kernel = (_lanes.update_kernel_lanes_threads if self.threads
                      else _lanes.update_kernel_lanes)
            kernel(deps, state0, stress, t, state1, self._rot3, self._rotk, self._w, p.kn, p.kt,
                   p.tan_phi_g, self._two_r, with_tangent, self.event_mode,
                   p.buckling == "hexagon", self.event_tol, self._wofs, self._oofs)
        else:
            kernel = _k.update_kernel_threads if self.threads else _k.update_kernel
            kernel(deps, state0, stress, t, state1, *common, p.localisation == "literal",
                   p.buckling == "hexagon", self.event_tol, self._wofs)
        if self._axi is not None:
            # one-theta set: average the global stress over theta (rotations about x1)
            stress[:] = stress @ self._axi.T
            if with_tangent:
                tangent[:] = np.einsum("ij,njk->nik", self._axi, tangent)

    @property
    def _lanes(self) -> bool:
        """Whether the vectorised kernel runs the update (normal projection, one
        sub-step), or the scalar one (literal localisation, sub-steps, tests)."""
        return (self.params.localisation == "normal" and self.n_substeps == 1
                and not self._general_kernel)

    def _check_axisymmetric(self, deps: np.ndarray) -> None:
        scale = np.abs(deps).max(axis=1)
        bad = (np.abs(deps[:, 1] - deps[:, 2]) > 1e-12 * scale) | (
            np.abs(deps[:, 3:]).max(axis=1) > 1e-12 * scale)
        if np.any(bad):
            i = int(np.flatnonzero(bad)[0])
            raise ValueError(
                f"orientation set {self.orientations.name!r} is valid only for increments "
                f"axisymmetric about x1 (deps = diag(a, b, b)); point {i} has deps = {deps[i]}"
            )

    def stress_of(self, state: np.ndarray) -> np.ndarray:
        state = np.ascontiguousarray(state, dtype=np.float64)
        if state.ndim != 2 or state.shape[1] != self.state_size:
            raise ValueError(f"state has shape {state.shape}, expected (n, {self.state_size})")
        out = np.empty((state.shape[0], 6))
        if self._lanes or self.rearranges:  # summed as the update sums it
            _lanes.stress_kernel_lanes(state, self._rot3, self._rotk, self._w, self.params.kn,
                                       self._two_r, out, self._wofs, self._oofs)
        else:
            _k.stress_kernel(state, self._rot, self._w, self.params.kn, self._two_r, out,
                             self._wofs)
        return out if self._axi is None else out @ self._axi.T

    def meso_state(self, state: np.ndarray) -> dict[str, np.ndarray]:
        """Per meso-structure quantities ``name -> [n, K]`` (forces zero once buckled).

        Keys: l1, l2, l3, d1..d4, alpha_a, alpha_b (deg), n1..n4, t1, t3 (N, compression
        positive), buckled_a/b, flagged_a/b, sliding_a/b (bool).
        """
        with np.errstate(all="ignore"):  # the fields of a buckled one may be anything
            return self._meso_state(np.ascontiguousarray(state, dtype=np.float64))

    def _meso_state(self, state: np.ndarray) -> dict[str, np.ndarray]:
        k = self.orientations.size
        st = _lay.status(state, k).astype(np.int64)
        kn, tr = self.params.kn, self._two_r
        out = {name: _lay.field(state, k, f).copy() for name, f in (
            ("l1", _lay.L1), ("l2", _lay.L2), ("l3", _lay.L3), ("d1", _lay.D1), ("d3", _lay.D3))}
        for h, lb, d, dn in (("a", "l2", "d1", "d2"), ("b", "l3", "d3", "d4")):
            # eq. (8) across n, formed as the kernel forms it (hexagon.start_angle)
            s = np.clip(0.5 * out[lb] * (1.0 / out[d]), -1.0, 1.0)
            c = np.sqrt(1.0 - s * s)
            out[f"alpha_{h}"] = np.degrees(np.arctan2(s, c))
            out[dn] = out["l1"] - 2.0 * out[d] * c  # eq. (8) along n
        for bit, h in ((_lay.BUCKLED_A, "a"), (_lay.BUCKLED_B, "b")):
            out[f"buckled_{h}"] = (st & bit) != 0
        out["flagged_a"] = (st & _lay.FLAG_A) != 0
        out["flagged_b"] = (st & _lay.FLAG_B) != 0
        alive_a, alive_b = ~out["buckled_a"], ~out["buckled_b"]
        # sliding bits describe the last sub-step of alive hexagons only
        out["sliding_a"] = ((st & _lay.SLIDE_A) != 0) & alive_a
        out["sliding_b"] = ((st & _lay.SLIDE_B) != 0) & alive_b
        if self.renews:
            out["weight"] = np.where(alive_a, state[:, self._wofs:self._wofs + k], 0.0)
        for name, d, alive in (("n1", "d1", alive_a), ("n2", "d2", alive_a), ("n3", "d3", alive_b),
                               ("n4", "d4", alive_b)):
            out[name] = np.where(alive, kn * (tr - out[d]), 0.0)
        out["t1"] = np.where(alive_a, _lay.field(state, k, _lay.T1), 0.0)
        out["t3"] = np.where(alive_b, _lay.field(state, k, _lay.T3), 0.0)
        return out

    def canonical_state(self, state: np.ndarray) -> np.ndarray:
        """A copy of ``state`` with the fields of every wholly buckled meso-structure set
        to zero. The kernels never read nor write them (:mod:`h3d_fenicsx.law.layout`), so
        they keep whatever the buffer held; two states of the same material state are
        equal bit for bit once canonical."""
        out = np.array(state, dtype=np.float64, copy=True, order="C")
        k = self.orientations.size
        dead = (_lay.status(out, k) & _lay.BUCKLED) == _lay.BUCKLED
        records = out[:, _lay.NX:_lay.NX + _lay.NFIELDS * k].reshape(out.shape[0], k, -1)
        records[dead] = 0.0
        return out

    def quantities(self, state: np.ndarray) -> dict[str, np.ndarray]:
        """Per-point outputs.

        ``void_ratio`` e = (1 + e0) J - 1, J = exp(-eps_v) (H3D-NOTES §3), e0 of the
        point;
        ``volumetric_strain`` the trace of the total strain, tension positive (= -eps_v);
        ``deviatoric_strain`` eps_d = sqrt(2/3 e : e), e the deviator of the total strain
        (the accumulated shear of a band);
        ``buckled_fraction`` weighted fraction of buckled hexagons (= of meso-structures
        with ``meso`` buckling; with a renewal, the pool: the weight the living
        meso-structures do not carry); ``sliding_fraction`` weighted fraction of meso-structures
        with a sliding hexagon in the last sub-step of the last call (in a load step with
        buckling events that is the re-equilibration at fixed load, which unloads most
        survivors elastically: such steps show few sliding contacts); ``flagged_fraction``
        weighted fraction with a pending event; ``mean_alpha_a``/``_b`` weighted mean
        opening angle (deg) of the non-buckled hexagons A/B (symmetrised between A and B
        for sets reduced with A/B-swapping copies, so that they equal the full set's
        averages).
        """
        state = np.ascontiguousarray(state, dtype=np.float64)
        eps_v = state[:, 0]
        stats = np.empty((state.shape[0], 5))
        _k.fractions_kernel(state, self._w, self.orientations.swaps_ab, stats, self._wofs)
        return {
            "void_ratio": (1.0 + state[:, _lay.E0]) * np.exp(-eps_v) - 1.0,
            "volumetric_strain": -eps_v,
            "deviatoric_strain": _deviatoric(state[:, 1:7]),
            "buckled_fraction": stats[:, 0],
            "sliding_fraction": stats[:, 1],
            "flagged_fraction": stats[:, 2],
            "mean_alpha_a": stats[:, 3],
            "mean_alpha_b": stats[:, 4],
        }

    def pending_events(self, state: np.ndarray) -> np.ndarray:
        """Number of flagged meso-structures (not yet committed) per point."""
        counts = np.zeros(state.shape[0], dtype=np.int64)
        _k.pending_kernel(np.ascontiguousarray(state, dtype=np.float64), self.orientations.size,
                          counts)
        return counts

    def commit_events(self, state: np.ndarray) -> int:
        """Buckle every flagged hexagon of ``state`` in place, clear the flags.

        Deterministic: depends only on the flags written by ``update``. Idempotent:
        a second call finds no flags. Returns the number of meso-structures committed.
        """
        _check_in_place(state, "committed")
        return int(_k.commit_kernel(state, self.orientations.size))

    def commit_renewal(self, state: np.ndarray) -> int:
        """Renew the meso-structures of ``state`` in place (``renewal = "turnover"``).

        Called once per committed load step, after its buckling events, like a commit
        (:func:`h3d_fenicsx.law.kernel.renewal_kernel`: the drive is the strain since the
        last renewal, kept in the state, so a second call without new strain does nothing
        and a step cut back and retried renews once, with its own increment).
        Deterministic and pointwise. Returns the number of points renewed (0 for
        the published law, whose state is never touched).
        """
        if not self.renews:
            return 0
        _check_in_place(state, "renewed")
        p = self.params
        # the mean overlap at the reference pressure: delta / 2 r_g = p / (kn / r_g)
        dref = self._two_r * _renewal.P_REF / p.kn_over_r_g
        return int(_renewal.renewal_kernel(state, self._rot, self._w, self.orientations.size,
                                           p.renewal_strain, p.renewal_load, self._two_r,
                                           p.rearrangement_strain, p.critical_state_slope,
                                           dref, self._oofs))

    def describe(self) -> dict:
        d = {"material": "h3d", **self.params.to_dict(), "alpha0": self.params.alpha0}
        d.update(
            orientation_set=self.orientations.name,
            n_orientations=self.orientations.size,
            symmetry_group_size=self.orientations.group_size,
            event_mode=self.event_mode,
            n_substeps=self.n_substeps,
            event_tol=self.event_tol,
        )
        return d


def _check_in_place(state, what: str) -> None:
    """A state changed in place by a kernel must be a C-contiguous 2D float64 array
    (a converted copy would take the change instead)."""
    if not (isinstance(state, np.ndarray) and state.dtype == np.float64
            and state.flags.c_contiguous and state.ndim == 2):
        raise ValueError(f"state must be a C-contiguous float64 array ({what} in place)")
