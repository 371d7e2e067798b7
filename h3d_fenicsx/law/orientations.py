"""Orientation sets over SO(3): rotation matrices P[k, 3, 3] and weights[k] summing to 1.

A meso-structure of the 3D-H law lives in a local frame (n, t, w); the rows of
``P = Rx(psi) Ry(phi) Rx(theta)`` (eq. 4, product eq. 5) are n, t and w in global
coordinates, so local strain = ``P eps P^T`` and global stress = ``P^T sigma P``
(eqs. 6 and 16). For an X-Y-X Euler sequence ``sin(phi) dphi dtheta dpsi`` is the
invariant (Haar) measure (H3D-NOTES §1); the rules below integrate it.

Set names (``orientation_set(name)``):

``product:NPHIxNTHETAxNPSI``
    The paper-style product rule: Gauss-Legendre in cos(phi) (NPHI nodes) x uniform
    theta (NTHETA) x uniform psi (NPSI). Uniform nodes sit at (j + 1/2) 2 pi / N.
``turned:NPHIxNTHETAxNPSI``
    The same grid turned by a fixed generic rotation Q (``P -> P Q^T``): exact
    isotropy is kept (the average of ``P^T D P`` is ``tr(D)/3 I`` to round-off) and no
    symmetry class is aligned with x1, x2 or x3, so symmetric copies do not buckle
    together under loading along a coordinate axis.
``axisym:NPHIxNPSI``
    Fast path for loading axisymmetric about x1 (``deps = diag(a, b, b)``): theta drops
    out of ``P eps P^T`` exactly, so one theta value (theta = 0) carries the weight and
    the global stress is averaged over theta afterwards (:func:`axisymmetric_projection`,
    applied by the material). Valid only for such loading (the material checks it).
suffix ``+sym``
    Keep one representative per class of the meso-structure symmetry group under
    which the set is invariant (see :func:`reduce_by_symmetry`), with the summed
    weight. Exact only with the normal-projection localisation.

Aliases: ``"default"`` (FE use, arbitrary loading axis) and ``"paper"`` (8x8x8
product grid); see :data:`ALIASES`. Changing the default is a one-line change there.
"""

from __future__ import annotations

import dataclasses
import re

import numpy as np

#: Named sets. ``"default"`` is what the FE and the drivers use unless told otherwise.
ALIASES = {
    # The cheapest set meeting, at 200 kPa on both axes, q within 2 % of a fine
    # reference and one-step drops of q below 1 % (increments of 1e-4, one sub-step);
    # demos/report/README.md, section 2.
    "default": "turned:40x40x40+sym",
    "paper": "product:8x8x8",
}

_KIND_SIZES = {"product": 3, "turned": 3, "axisym": 2}
_PATTERN = re.compile(r"^(product|turned|axisym):(\d+(?:x\d+)*)(\+sym)?$")

#: Fixed generic rotation of the ``turned`` sets: a rotation by 1.1 rad about the
#: axis (1, sqrt 2, sqrt 3)/sqrt 6. Generic: none of its entries is 0 or +-1 and no
#: small-integer angle relation with the product grid.
_TURN_AXIS = np.array([1.0, np.sqrt(2.0), np.sqrt(3.0)]) / np.sqrt(6.0)
_TURN_ANGLE = 1.1


@dataclasses.dataclass(frozen=True, eq=False)
class OrientationSet:
    """Orientations of the meso-structures of one material point.

    Attributes:
        name: The name it was built from.
        rotations: ``P[k, 3, 3]``, rows n, t, w of each local frame.
        weights: ``w[k] > 0``, summing to 1 (the normalised eq. 16 average).
        group_size: Number of symmetric copies each entry stands for (1: not reduced).
        swaps_ab: True if some copies are A/B-swapped (quarter turns about n); then
            per-hexagon averages of A and B must be symmetrised to equal the full set.
        axisymmetric: True for the one-theta sets (``axisym:``): valid only for
            increments axisymmetric about x1, and the global stress must be averaged
            over theta (see :func:`axisymmetric_projection`).
    """

    name: str
    rotations: np.ndarray
    weights: np.ndarray
    group_size: int = 1
    swaps_ab: bool = False
    axisymmetric: bool = False

    def __post_init__(self):
        p = np.ascontiguousarray(self.rotations, dtype=np.float64)
        w = np.ascontiguousarray(self.weights, dtype=np.float64)
        if p.ndim != 3 or p.shape[1:] != (3, 3) or w.shape != (p.shape[0],):
            raise ValueError(f"bad orientation arrays: rotations {p.shape}, weights {w.shape}")
        if not np.allclose(np.einsum("kij,klj->kil", p, p), np.eye(3), atol=1e-12):
            raise ValueError("rotations must be orthogonal")
        det = np.linalg.det(p)
        if np.any(det < 0.0):
            k = int(np.flatnonzero(det < 0.0)[0])
            raise ValueError(f"rotation {k} is a reflection (det = {det[k]:.3g}): the frames "
                             "(n, t, w) must be right-handed, det = +1")
        if abs(w.sum() - 1.0) > 1e-12 or np.any(w <= 0.0):
            raise ValueError("weights must be positive and sum to 1")
        p.flags.writeable = False
        w.flags.writeable = False
        object.__setattr__(self, "rotations", p)
        object.__setattr__(self, "weights", w)

    @property
    def size(self) -> int:
        """Number of entries (meso-structures per point)."""
        return self.weights.shape[0]

    @property
    def reduced(self) -> bool:
        """True if built with the ``+sym`` reduction (valid for normal projection only)."""
        return self.group_size > 1

    def mandel_rotations(self) -> np.ndarray:
        """``R[k, 6, 6]``: local Mandel strain = ``R[k] @`` global Mandel strain.

        ``R`` is orthogonal, so the global Mandel stress of a local stress ``s`` is
        ``R[k].T @ s``; for a diagonal local stress only rows 0-2 are needed, and row
        i is the Mandel vector of ``n_i n_i^T`` (n_i the i-th row of P).
        """
        return mandel_rotation(self.rotations)


def mandel_rotation(p: np.ndarray) -> np.ndarray:
    """Mandel form ``R[..., 6, 6]`` of ``eps -> P eps P^T`` for rotations ``P[..., 3, 3]``."""
    from h3d_fenicsx.law.material import mandel_from_tensor, tensor_from_mandel

    p = np.asarray(p, dtype=np.float64)
    basis = tensor_from_mandel(np.eye(6))  # [6 (column j), 3, 3]
    rotated = np.einsum("...ia,jab,...kb->...jik", p, basis, p)
    return np.ascontiguousarray(np.swapaxes(mandel_from_tensor(rotated), -1, -2))


def axisymmetric_projection() -> np.ndarray:
    """Mandel matrix of the average over theta of ``Rx(theta)^T S Rx(theta)``.

    With one theta value, the meso-structures of the ``axisym`` sets stand for a ring
    of copies ``P Rx(theta)``, theta in [0, 2 pi), with the same local state when the
    loading is axisymmetric about x1; their global stresses differ by the rotation
    about x1, whose average keeps S11, replaces S22 and S33 by their mean and cancels
    the shear components.
    """
    pr = np.zeros((6, 6))
    pr[0, 0] = 1.0
    pr[1:3, 1:3] = 0.5
    return pr


def rx(a):
    """Rotation about x1 by ``a`` (array-friendly), the first and third factor of eq. (4)."""
    a = np.asarray(a, dtype=np.float64)
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    return np.stack([np.stack([o, z, z], -1), np.stack([z, c, -s], -1),
                     np.stack([z, s, c], -1)], -2)


def ry(a):
    """Rotation about x2 by ``a`` as printed in eq. (4) (``[[c, 0, -s], [0, 1, 0], [s, 0, c]]``)."""
    a = np.asarray(a, dtype=np.float64)
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    return np.stack([np.stack([c, z, -s], -1), np.stack([z, o, z], -1),
                     np.stack([s, z, c], -1)], -2)


def euler_rotation(theta, phi, psi) -> np.ndarray:
    """``P = Rx(psi) Ry(phi) Rx(theta)``, eq. (4) (closed form eq. 5)."""
    return rx(psi) @ ry(phi) @ rx(theta)


def _uniform(n: int) -> np.ndarray:
    return 2.0 * np.pi * (np.arange(n) + 0.5) / n


def product_rule(n_phi: int, n_theta: int, n_psi: int) -> tuple[np.ndarray, np.ndarray]:
    """Gauss-Legendre in cos(phi) x uniform theta x uniform psi: ``(P, w)``."""
    x, gw = np.polynomial.legendre.leggauss(n_phi)
    phi = np.arccos(x)
    th, ps = _uniform(n_theta), _uniform(n_psi)
    ph_g, th_g, ps_g = np.meshgrid(phi, th, ps, indexing="ij")
    p = euler_rotation(th_g, ph_g, ps_g).reshape(-1, 3, 3)
    w = np.broadcast_to((gw / 2.0)[:, None, None], ph_g.shape) / (n_theta * n_psi)
    return p, w.reshape(-1).copy()


def turn_rotation() -> np.ndarray:
    """The fixed generic rotation Q of the ``turned`` sets (Rodrigues formula)."""
    k = np.array([[0.0, -_TURN_AXIS[2], _TURN_AXIS[1]], [_TURN_AXIS[2], 0.0, -_TURN_AXIS[0]],
                  [-_TURN_AXIS[1], _TURN_AXIS[0], 0.0]])
    return np.eye(3) + np.sin(_TURN_ANGLE) * k + (1.0 - np.cos(_TURN_ANGLE)) * (k @ k)


def symmetry_group() -> list[tuple[np.ndarray, bool]]:
    """The 8 rotations of the local frame that leave a meso-structure's response unchanged.

    Acting as ``P -> g P`` (new rows n', t', w' from n, t, w): signed permutations with
    det +1 that keep n on its axis and t, w on theirs or swap them (group D4). Under
    the normal projection half-turns about n, t, w leave the local normal strains
    unchanged; the others (quarter turns about n, half-turns about (t +- w)/sqrt 2)
    exchange e_tt and e_ww, i.e. hexagons A and B. Returns ``(g, swaps_ab)`` pairs.
    """
    out = []
    for perm in ((1, 2), (2, 1)):
        for sn in (1.0, -1.0):
            for s1 in (1.0, -1.0):
                for s2 in (1.0, -1.0):
                    g = np.zeros((3, 3))
                    g[0, 0] = sn
                    g[1, perm[0]] = s1
                    g[2, perm[1]] = s2
                    if np.linalg.det(g) > 0.0:
                        out.append((g, perm == (2, 1)))
    return out


#: Odd 64-bit multipliers of the rotation keys' hash (fixed: the matching is deterministic).
_HASH_MULTIPLIERS = np.array([0x9E3779B97F4A7C15, 0xC2B2AE3D27D4EB4F, 0x165667B19E3779F9,
                              0xD6E8FEB86659FD93, 0xFF51AFD7ED558CCD, 0xC4CEB9FE1A85EC53,
                              0x94D049BB133111EB, 0xBF58476D1CE4E5B9, 0x2545F4914F6CDD1D],
                             dtype=np.uint64)


def _match(p: np.ndarray, q: np.ndarray, tol: float = 1e-9) -> np.ndarray:
    """Index j with ``p[j] == q[i]`` (to ``tol``, max norm) for each i, or -1.

    Rotations are looked up by their entries rounded to a grid much coarser than
    ``tol``: rows of both sets with equal rounded entries get equal keys (a 64-bit hash
    of the nine integers; the lowest j of a key is the candidate) and a candidate is
    accepted if it is within ``tol``. A hash collision (about 1e-9 likely for the
    default set) or an entry next to a grid line (two equal rotations rounded apart)
    leaves a row unmatched; those few are matched by brute force, so the result is
    exact either way. Vectorised: the 64000 rotations of the default set are matched
    in a few hundredths of a second (a loop over them in Python took 1.4 s per
    symmetry element).
    """
    a = p.reshape(len(p), 9)
    b = q.reshape(len(q), 9)
    grid = 1e-6
    rounded = np.round(np.concatenate([a, b]) / grid).astype(np.int64).astype(np.uint64)
    hashed = rounded @ _HASH_MULTIPLIERS  # wraps modulo 2**64
    _, key = np.unique(hashed, return_inverse=True)
    key = key.reshape(-1)
    first = np.full(key.max() + 1, len(a), dtype=np.int64)
    np.minimum.at(first, key[: len(a)], np.arange(len(a)))  # lowest j of each key
    j = first[key[len(a):]]
    out = np.full(len(q), -1, dtype=np.int64)
    cand = np.flatnonzero(j < len(a))
    close = np.max(np.abs(a[j[cand]] - b[cand]), axis=1) < tol
    out[cand[close]] = j[cand[close]]
    for i in np.flatnonzero(out < 0):
        jb = int(np.argmin(np.max(np.abs(a - b[i]), axis=1)))
        if np.max(np.abs(a[jb] - b[i])) < tol:
            out[i] = jb
    return out


def reduce_by_symmetry(oset: OrientationSet) -> OrientationSet:
    """Keep one representative per symmetry class, with the summed weight.

    Exact only if the set is invariant under the group used: this function finds the
    subgroup H of :func:`symmetry_group` under which the set (rotations and weights)
    is invariant, checked numerically entry by entry, and reduces by H only. The
    A/B-swapping elements are valid because all meso-structures start identical
    (A and B alike), so a swapped copy evolves as the swapped state of its
    representative. Valid for the normal-projection localisation only (the literal
    eq. 6 sees the off-diagonal local strains, which half-turns change in sign).
    """
    p, w = oset.rotations, oset.weights
    group = []
    for g, swaps in symmetry_group():
        idx = _match(p, np.matmul(g, p))
        if np.all(idx >= 0) and np.allclose(w[idx], w, rtol=1e-12, atol=0.0):
            group.append((idx, swaps))
    images = np.stack([idx for idx, _ in group])  # [|H|, k]; identity included
    rep = images.min(axis=0)
    keep = np.flatnonzero(rep == np.arange(len(w)))
    w_red = np.zeros(len(w))
    np.add.at(w_red, rep, w)
    return OrientationSet(
        name=oset.name, rotations=p[keep], weights=w_red[keep] / w_red[keep].sum(),
        group_size=len(group), swaps_ab=any(s for _, s in group),
        axisymmetric=oset.axisymmetric,
    )


def _parse(name: str) -> tuple[str, tuple[int, ...], bool]:
    full = ALIASES.get(name, name)
    m = _PATTERN.match(full) if isinstance(full, str) else None
    sizes = tuple(int(x) for x in m.group(2).split("x")) if m else ()
    if not m or len(sizes) != _KIND_SIZES[m.group(1)] or min(sizes) < 1:
        raise ValueError(
            f"unknown orientation set {name!r}; valid names: {', '.join(ALIASES)}, "
            "product:NPHIxNTHETAxNPSI, turned:NPHIxNTHETAxNPSI, axisym:NPHIxNPSI "
            "(sizes >= 1), each optionally with the suffix +sym"
        )
    return m.group(1), sizes, bool(m.group(3))


def check_orientation_name(name: str) -> None:
    """Raise ValueError (listing the valid names) if ``name`` is not a valid set name."""
    _parse(name)


_CACHE: dict[str, OrientationSet] = {}


def orientation_set(name: str) -> OrientationSet:
    """Build (and cache) the orientation set of a name (see the module docstring).

    Raises:
        ValueError: unknown name (the message lists the valid names).
    """
    kind, sizes, sym = _parse(name)
    if name in _CACHE:
        return _CACHE[name]
    if kind == "axisym":
        p, w = product_rule(sizes[0], 1, sizes[1])  # the one theta node is theta = pi
    else:
        p, w = product_rule(*sizes)
        if kind == "turned":
            p = p @ turn_rotation().T
    oset = OrientationSet(name=name, rotations=p, weights=w, axisymmetric=kind == "axisym")
    if sym:
        oset = reduce_by_symmetry(oset)
    _CACHE[name] = oset
    return oset
