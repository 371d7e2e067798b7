"""The state layout of the 3D-H law (``h3d-v3``): one float64 row per material point.

One record of seven doubles per meso-structure (56 bytes: one or two cache lines, so
that the kernel touching only the living meso-structures reads little else), the
status bytes apart:

* ``[0]`` eps_v, the sum of the compression-positive volumetric increments;
  ``[1:7]`` the total strain (Mandel, tension positive); ``[7]`` the point's initial
  void ratio e0; ``[8]`` its initial meso-structure volume V_d12(alpha0) (eq. 18);
* K records of seven doubles, field ``f`` of meso-structure k at ``NX + 7 k + f``:
  ``l1 l2 l3`` (branch vector along n, t, w), ``d1 T1`` (hexagon A: distance and
  tangential force of contact 1), ``d3 T3`` (hexagon B alike);
* the status of the K meso-structures, one byte each (bit flags below), in
  ``ceil(K / 8)`` doubles at ``NX + 7 K``;
* with the renewal ``turnover`` a block follows: the per-point weights (K) and the
  total strain at the last renewal (6); with the volumetric mechanism
  ``rearrangement``, one more double: the mean contact overlap of the living
  meso-structures at the last renewal (the scale of gradual buckling, 0 before the
  first renewal).

Derived, never stored (they hold by construction): ``sin(alpha_A) = l2 / (2 d1)``,
``cos(alpha_A) = sqrt(1 - sin^2)`` (eq. 8 across n), ``d2 = l1 - 2 d1 cos(alpha_A)``
(eq. 8 along n), the normal forces ``N_i = kn (2 r_g - d_i)`` (eq. A2); hexagon B
alike with l3, d3. 7 1/8 doubles per meso-structure, against 12 in ``h3d-v2`` (which
also stored sin and cos of both angles and the status as a double).

The fields of a meso-structure whose two hexagons have buckled are dead: no kernel
reads or writes them (a renewal rebirth writes all of them again), so they may differ
between buffers. Only its status byte is kept.
"""

from __future__ import annotations

import numpy as np

#: Per-point doubles before the meso-structures: eps_v, total strain (6), e0, V0.
NX = 9
#: Offsets of the point's initial void ratio and initial meso-structure volume.
E0, V0 = 7, 8
#: Fields of a record (meso-structure k, field f at ``NX + NFIELDS k + f``).
L1, L2, L3, D1, T1, D3, T3 = range(7)
#: Doubles per record.
NFIELDS = 7
#: Names of the fields, in order.
FIELD_NAMES = ("l1", "l2", "l3", "d1", "t1", "d3", "t3")
#: Status bits.
BUCKLED_A, BUCKLED_B, FLAG_A, FLAG_B, SLIDE_A, SLIDE_B = 1, 2, 4, 8, 16, 32
BUCKLED = BUCKLED_A | BUCKLED_B
#: Per-point doubles of the renewal block after the status: the weights (K), then the
#: total strain at the last renewal (6, Mandel, tension positive).
N_REF = 6
#: Per-point doubles of the volumetric mechanism after the renewal block: the mean
#: overlap at the last renewal.
N_VOL = 1
#: Version of the layout (checkpoints record it and refuse another).
STATE_LAYOUT = ("h3d-v3: NX=9 (eps_v, strain, e0, V0), K records of 7 "
                "(l1 l2 l3 d1 T1 d3 T3), status bytes (K)")
#: The previous layout, named in the message that refuses its checkpoints.
OLD_LAYOUTS = ("h3d-v2",)


def status_doubles(k: int) -> int:
    """Doubles holding the K status bytes."""
    return (k + 7) // 8


def status_offset(k: int) -> int:
    """Offset (in doubles) of the status bytes."""
    return NX + NFIELDS * k


def weights_offset(k: int) -> int:
    """Offset of the renewal block (the per-point weights), just after the status."""
    return status_offset(k) + status_doubles(k)


def state_size(k: int, renews: bool, volumetric: bool = False) -> int:
    """Doubles per point for K meso-structures (with or without the renewal block and
    the volumetric mechanism's double)."""
    return weights_offset(k) + ((k + N_REF) if renews else 0) + (N_VOL if volumetric else 0)


def overlap_offset(k: int) -> int:
    """Offset of the volumetric mechanism's mean overlap (after the renewal block)."""
    return weights_offset(k) + k + N_REF


def field(state: np.ndarray, k: int, f: int) -> np.ndarray:
    """View ``[n, K]`` of field ``f`` of every record of ``state`` ``[n, m]``."""
    return state[:, NX:NX + NFIELDS * k].reshape(state.shape[0], k, NFIELDS)[:, :, f]


def status(state: np.ndarray, k: int) -> np.ndarray:
    """View ``[n, K]`` (uint8) of the status bytes of a C-contiguous ``state``."""
    o = status_offset(k)
    return state[:, o:o + status_doubles(k)].view(np.uint8)[:, :k]
