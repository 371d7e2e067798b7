"""A shear band in a 2D specimen: its angle and width from the deviatoric strain.

The accumulated deviatoric strain of a cell is ``eps_d = sqrt(2/3 e : e)`` with ``e``
the deviator of the 3D small strain of the total displacement (plane strain: ``eps_33
= 0``, so ``e_33 = -tr(eps)/3``), at the cell midpoint. A straight band is found by a
search over its inclination ``theta`` (from the x1 axis, both senses): the cells are
binned by their distance ``s = x . n`` along the band normal ``n = (-sin theta, cos
theta)``, and the band is the line (inclination and bin) along which the excess of
``eps_d`` over its median is largest when summed (the longest, most strained straight
band: of a V- or X-shaped pattern, its longest branch; bins with less than half the
median number of cells, cut off by a corner, are left out). Its width is the full width
at half maximum of the binned mean profile across it above the median (the level
outside the band), interpolated between bins. The inclinations of
Coulomb, Roscoe and Arthur to compare with: :func:`theory_angles`.

The measure is only as fine as the mesh: bins are one mesh size wide, so a width below
about two mesh sizes is not resolved.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import ufl
from dolfinx import fem
from dolfinx import mesh as dmesh


@dataclasses.dataclass
class Band:
    """A measured band.

    Attributes:
        angle_deg: Inclination from the x1 axis (degrees, in (0, 180)).
        width: Full width at half maximum across the band (m).
        offset: Position ``s`` of the band's centre line along its normal (m).
        peak: Peak of the binned deviatoric strain profile.
        base: Its median (outside the band).
        s, profile: The binned profile (bin centres, means).
        found: The sharpest line is inclined (at least ``PLATEN_ANGLE_DEG`` from the
            platens: a zone along a platen is no shear band) and its peak is at least
            twice the median.
    """

    angle_deg: float
    width: float
    offset: float
    peak: float
    base: float
    s: np.ndarray
    profile: np.ndarray
    found: bool = True


def deviatoric_strain_cells(msh, displacement):
    """Midpoints ``[n, 2]`` and ``eps_d [n]`` of all cells, gathered on every rank.

    Args:
        msh: The 2D mesh.
        displacement: The total displacement (a 2D vector function or a UFL
            expression of one), e.g. ``ufl.split(w)[0]``.
    """
    comm = msh.comm
    e2 = ufl.sym(ufl.grad(displacement))
    tr = ufl.tr(e2)
    dev = e2 - tr / 3 * ufl.Identity(2)
    # e : e of the 3D deviator: the in-plane part plus e_33 = -tr / 3.
    eps_d = ufl.sqrt(2.0 / 3.0 * (ufl.inner(dev, dev) + (tr / 3) ** 2))
    tdim = msh.topology.dim
    n_owned = msh.topology.index_map(tdim).size_local
    cells = np.arange(n_owned, dtype=np.int32)
    ref_mid = np.array([[1.0 / 3.0, 1.0 / 3.0]]) if msh.topology.cell_name() == "triangle" \
        else np.array([[0.5, 0.5]])
    values = fem.Expression(eps_d, ref_mid).eval(msh, cells).reshape(-1)
    mid = dmesh.compute_midpoints(msh, tdim, cells)[:, :2]
    mids = np.concatenate(comm.allgather(mid))
    vals = np.concatenate(comm.allgather(values))
    return mids, vals


#: Inclinations tried by default (degrees from x1), both senses.
ANGLES_DEG = tuple(float(a) for a in range(0, 180))
#: A zone within this angle of the platens (x1) is not taken for an inclined band.
PLATEN_ANGLE_DEG = 25.0


def measure_band(points: np.ndarray, values: np.ndarray, h: float,
                 angles_deg=ANGLES_DEG) -> Band:
    """The straightest, sharpest band through the cell values (see the module docstring).

    Args:
        points: Cell midpoints ``[n, 2]``.
        values: Their deviatoric strain ``[n]``.
        h: Bin width (the mesh size), > 0.
        angles_deg: Inclinations tried (from the x1 axis).
    """
    if not h > 0:
        raise ValueError(f"bin width h = {h!r} must be > 0")
    best = None
    base = float(np.median(values))
    for a in angles_deg:
        t = math.radians(a)
        s = points @ np.array([-math.sin(t), math.cos(t)])
        edges = np.arange(s.min(), s.max() + h, h)
        idx = np.clip(np.digitize(s, edges) - 1, 0, len(edges) - 2)
        counts = np.bincount(idx, minlength=len(edges) - 1)
        sums = np.bincount(idx, weights=values, minlength=len(edges) - 1)
        # Bins cut off by a corner hold a few cells only: their mean is no profile.
        ok = counts >= max(1.0, 0.5 * np.median(counts[counts > 0]))
        centres = 0.5 * (edges[:-1] + edges[1:])[ok]
        profile = sums[ok] / counts[ok]
        # The score of a line: the excess over the base summed along it, so that the
        # longest straight branch of a V- or X-shaped pattern wins over the short,
        # intense zone where two branches meet.
        excess = np.bincount(idx, weights=np.maximum(values - base, 0.0),
                             minlength=len(edges) - 1)[ok]
        k = int(np.argmax(excess))
        if best is None or excess[k] > best[0]:
            best = (float(excess[k]), float(a), centres, profile, k)
    _, angle, s, profile, k = best
    k = max(k - 1, 0) + int(np.argmax(profile[max(k - 1, 0):k + 2]))  # the profile's top
    peak = float(profile[k])
    half = base + 0.5 * (peak - base)

    def crossing(step):
        j = k
        while 0 <= j + step < len(profile) and profile[j + step] > half:
            j += step
        if not 0 <= j + step < len(profile):
            return s[j]  # the band reaches the end of the profile
        a, b = profile[j], profile[j + step]
        return s[j] + (s[j + step] - s[j]) * (a - half) / (a - b)

    lo, hi = crossing(-1), crossing(+1)
    inclined = PLATEN_ANGLE_DEG <= angle <= 180.0 - PLATEN_ANGLE_DEG
    found = inclined and peak >= 2 * base
    return Band(angle, float(hi - lo), float(s[k]), peak, base, s, profile, found)


def theory_angles(history, p0: float) -> dict:
    """Band inclinations (deg from the minor principal stress, x1) of Coulomb 45 + phi/2,
    Roscoe 45 + psi/2 and Arthur 45 + (phi + psi)/4, from the law's mobilised friction
    and dilatancy angles at the peak of q (plane strain, compression positive):
    sin phi = (s1 - s3) / (s1 + s3) = q / (q + 2 p0), and sin psi = -d eps_v / (d eps_1 -
    d eps_3) = -d eps_v / (2 d eps_a - d eps_v) over the steps on either side of the peak.
    """
    q, ea, ev = history["q"], history["eps_a"], history["eps_v"]
    k = int(np.argmax(q))
    a, b = max(k - 1, 0), min(k + 1, len(q) - 1)
    phi = math.degrees(math.asin(q[k] / (q[k] + 2.0 * p0)))
    de1, dev = ea[b] - ea[a], ev[b] - ev[a]
    psi = math.degrees(math.asin(max(-1.0, min(1.0, -dev / (2.0 * de1 - dev))))) \
        if de1 > 0 else float("nan")
    return {"phi_peak_deg": phi, "psi_peak_deg": psi, "coulomb_deg": 45 + phi / 2,
            "roscoe_deg": 45 + psi / 2, "arthur_deg": 45 + (phi + psi) / 4}
