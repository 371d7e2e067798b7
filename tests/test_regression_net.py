"""The regression net of the 3D-H kernel: ``Material.update`` against stored pairs.

``tests/regression/data/net.npz`` holds input/output pairs made by the unchanged kernel
(commit d58a5cb, ``tests/regression/make_net.py``): about 10 000 material points with a
one-orientation set each and a few hundred with small sets, in isotropic, elastic,
sliding and mixed starting states, with and without the renewal block, many of them
built within 1e-9 of a threshold (a contact opening, in units of 2 r_g; the Coulomb
cone, in units of tan(phi_g) N; buckling, in rad of the hexagon's opening angle), but
not closer than 1e-10 (closer, a change of the round-off alone flips the regime).
Each point is rebuilt through the public interface only (``netlib.py``), so the
net survives a new state layout, and rerun with the current code. Checked:

* the regime flags (per meso-structure buckled / flagged / sliding bits of the new
  state and after its commit, the pending events) agree in at least 99.9 % of the
  points, and every disagreement lies within the threshold band its point was built
  in (|distance| <= 1e-9 in the band's unit);
* where they agree: |d sigma| <= 1e-9 p + 10 sigma_N (p the mean stress at the start or
  the end of the step, whichever is larger; the stress with and without the tangent,
  and after the commit). The floor sigma_N = kn BALANCE_TOL (2 r_g)^2 / V0 is the
  stress of one contact force at the Newton tolerance of the balance row (9c): neither
  kernel resolves a state finer than that (a step that opens most contacts ends near
  zero stress; measured differences there are up to 8 sigma_N); the tangent within 1e-8 of its norm
  (Frobenius), and the new state read through ``meso_state`` (lengths within
  1e-12 2 r_g, angles of the living hexagons within 1e-9 rad, tangential forces within
  1e-9 of the point's largest contact force, plus 10 times the force kn BALANCE_TOL
  2 r_g of the Newton floor) and its void ratio (1e-12). The angle of a buckled
  hexagon is not a state variable (its contacts are gone): d58a5cb kept the one it
  buckled at, the packed layout reads it from the branch vector (eq. 8).

It is a regression net, not a proof of correctness: it tells a round-off change of
the kernel from a real one, measured against what d58a5cb computed, right or wrong;
that the law itself is right is checked elsewhere (hand values, the paper's features,
the tangent against differences).

The fast tier reruns every 8th point (about 1 300, some 6-10 s); the whole net (about
1 min) is marked ``slow``. The checker is tested too: stored stresses moved by 1e-8 p
and a flag flipped far from any threshold are caught, kn x (1 + 1e-8) fails the net,
and the general kernel (a round-off change, ``slow``) passes it.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

REGRESSION = Path(__file__).resolve().parent / "regression"
sys.path.insert(0, str(REGRESSION))
import netlib as nl  # noqa: E402

from h3d_fenicsx.law.hexagon import BALANCE_TOL  # noqa: E402

DATA = REGRESSION / "data" / "net.npz"
#: Where the flags agree: stress within this times p, tangent within this of its norm.
STRESS_TOL, TANGENT_TOL = 1e-9, 1e-8
#: The new state where the flags agree: lengths (of 2 r_g), angles (rad), tangential
#: forces (of the point's largest), void ratio (absolute).
LENGTH_TOL, ANGLE_TOL, FORCE_TOL, VOID_TOL = 1e-12, 1e-9, 1e-9, 1e-12
#: The stress floor in units of sigma_N (module doc; measured up to 8 sigma_N, at a
#: meso-structure flagged at the opening and sliding on both hexagons).
NEWTON_FLOOR = 10.0
#: The share of points whose flags must agree.
MIN_AGREEMENT = 0.999
FAST_STRIDE = 8

pytestmark = pytest.mark.serial
LENGTHS = [nl.MESO_FLOATS.index(k) for k in ("l1", "l2", "l3", "d1", "d3")]
DISTANCES = [nl.MESO_FLOATS.index(k) for k in ("d1", "d3")]
ANGLES = [nl.MESO_FLOATS.index(k) for k in ("alpha_a", "alpha_b")]
FORCES = [nl.MESO_FLOATS.index(k) for k in ("t1", "t3")]


def load() -> tuple[dict[str, np.ndarray], dict[str, nl.Group]]:
    """The parameter table and the groups of the stored net."""
    with np.load(DATA) as z:
        arrays = {k: z[k] for k in z.files}
    table = {k[len("table_"):]: v for k, v in arrays.items() if k.startswith("table_")}
    groups: dict[str, dict[str, np.ndarray]] = {}
    for key, v in arrays.items():
        if "/" in key:
            g, name = key.split("/", 1)
            groups.setdefault(g, {})[name] = v
    return table, {g: nl.Group(g, "" if g == "one" else g, d) for g, d in groups.items()}


def rerun(table, group: nl.Group, rows: np.ndarray) -> dict[str, np.ndarray]:
    """The current code's outputs of the stored points ``rows`` of ``group``."""
    d = group.data
    outs: list[dict[str, np.ndarray]] = []
    order: list[np.ndarray] = []
    if group.set_name:  # one material per table row: the points of a row in one batch
        for i in np.unique(d["param"][rows]):
            sel = rows[d["param"][rows] == i]
            mat = nl.material(table, int(i), group.set_name)
            outs.append(_run(mat, d, sel))
            order.append(sel)
    else:
        for r in rows:
            mat = nl.material(table, int(d["param"][r]), "", d["angles"][r])
            outs.append(_run(mat, d, np.array([r])))
            order.append(np.array([r]))
    pos = np.argsort(np.concatenate(order), kind="stable")
    return {k: np.concatenate([o[k] for o in outs])[pos] for k in outs[0]}


def _run(mat, d, sel) -> dict[str, np.ndarray]:
    state0 = nl.start_state(mat, d["e_iso"][sel], d["shear"][sel], d["has_shear"][sel],
                            d["commit_shear"][sel])
    out = nl.run(mat, state0, d["deps"][sel])
    out["start_pressure"] = nl.mean_pressure(mat.stress_of(state0))
    p = mat.params
    out["sigma_n"] = np.full(len(sel), p.kn * BALANCE_TOL * (2.0 * p.r_g) ** 2 / p.meso_volume0)
    return out


@dataclass
class Verdict:
    """What the comparison of one group found (indices are positions in ``rows``)."""

    n: int
    disagree: np.ndarray
    outside_band: np.ndarray
    failures: dict[str, np.ndarray] = field(default_factory=dict)

    def problems(self) -> list[str]:
        msgs = [f"{name}: {idx.size} point(s), first {idx[:5].tolist()}"
                for name, idx in self.failures.items() if idx.size]
        if self.outside_band.size:
            first = self.outside_band[:5].tolist()
            msgs.append(f"flags differ outside their threshold band at "
                        f"{self.outside_band.size} point(s), first {first}")
        return msgs


def compare(table, group: nl.Group, rows: np.ndarray, new: dict[str, np.ndarray]) -> Verdict:
    """Stored (``group.data[rows]``) against ``new`` by the rules of the module doc."""
    d = {k: v[rows] for k, v in group.data.items()}
    agree = (np.all(new["flags"] == d["flags"], axis=1)
             & np.all(new["committed_flags"] == d["committed_flags"], axis=1)
             & (new["pending"] == d["pending"]))
    disagree = np.flatnonzero(~agree)
    in_band = (d["band"] > 0) & (np.abs(d["distance"]) <= nl.BAND_WIDTH)
    outside = np.flatnonzero(~agree & ~in_band)
    # the scale of the stress: the mean pressure at the start or the end of the step,
    # whichever is larger (a step that opens most contacts ends near zero stress, and its
    # round-off is that of the forces it started from)
    p = np.maximum.reduce([nl.mean_pressure(d["stress"]), nl.mean_pressure(d["committed_stress"]),
                           new["start_pressure"]])
    fail = {}
    for key in ("stress", "stress_no_tangent", "committed_stress"):
        ref = d["stress"] if key == "stress_no_tangent" else d[key]
        err = np.linalg.norm(new[key] - ref, axis=1)
        fail[key] = np.flatnonzero(agree & ~(err <= STRESS_TOL * p + NEWTON_FLOOR * new["sigma_n"]))
    dt = np.linalg.norm((new["tangent"] - d["tangent"]).reshape(-1, 36), axis=1)
    norm = np.linalg.norm(d["tangent"].reshape(-1, 36), axis=1)
    # floor: a buckled point's tangent is zero (1e-12 of kn / r_g is far below round-off
    # of any living one)
    floor = 1e-12 * table["kn"][d["param"]] / table["r_g"][d["param"]]
    fail["tangent"] = np.flatnonzero(agree & ~(dt <= TANGENT_TOL * np.maximum(norm, floor)))
    fail["void_ratio"] = np.flatnonzero(agree & ~(np.abs(new["void_ratio"] - d["void_ratio"])
                                                  <= VOID_TOL))
    if "meso" in d:
        two_r = 2.0 * table["r_g"][d["param"]]
        diff = np.abs(new["meso"] - d["meso"])
        # the force scale: the point's largest contact force, tangential or normal
        # (a nearly isotropic state has tangential forces at round-off of the normal ones)
        kn = table["kn"][d["param"]][:, None, None]
        normal = kn * np.abs(two_r[:, None, None] - d["meso"][..., DISTANCES])
        force = np.maximum(np.abs(d["meso"][..., FORCES]).max(axis=(1, 2)),
                           normal.max(axis=(1, 2)))
        # and the force of the Newton floor, kn BALANCE_TOL 2 r_g (an unloaded state)
        newton = NEWTON_FLOOR * table["kn"][d["param"]] * BALANCE_TOL * two_r
        buckled = np.stack([(d["flags"] & (1 << nl.FLAG_BITS.index(f"buckled_{h}"))) != 0
                            for h in "ab"], axis=-1)  # [n, K, 2], the angles' order
        angle_ok = (diff[..., ANGLES] <= math.degrees(ANGLE_TOL)) | buckled
        ok = (np.all(diff[..., LENGTHS] <= LENGTH_TOL * two_r[:, None, None], axis=(1, 2))
              & np.all(angle_ok, axis=(1, 2))
              & np.all(diff[..., FORCES] <= (FORCE_TOL * force + newton)[:, None, None],
                       axis=(1, 2)))
        fail["meso_state"] = np.flatnonzero(agree & ~ok)
    return Verdict(len(rows), disagree, outside, fail)


def check_net(stride: int) -> tuple[list[str], int, int]:
    """Rerun every ``stride``-th point of every group; (problems, points, disagreements)."""
    table, groups = load()
    problems, n, n_dis = [], 0, 0
    for g in groups.values():
        rows = np.arange(0, g.n, stride)
        v = compare(table, g, rows, rerun(table, g, rows))
        problems += [f"{g.name}: {m}" for m in v.problems()]
        n += v.n
        n_dis += v.disagree.size
    if n_dis > (1.0 - MIN_AGREEMENT) * n:
        problems.append(f"flags differ at {n_dis} of {n} points (more than "
                        f"{100 * (1 - MIN_AGREEMENT):.1f} %)")
    return problems, n, n_dis


def test_net_holds_what_the_issue_asks():
    """Guards the data file itself: enough points, every band and kind, both laws."""
    table, groups = load()
    one = groups["one"].data
    assert one["param"].size >= 10_000
    assert sum(g.n for name, g in groups.items() if name != "one") >= 200
    for b in range(1, len(nl.BANDS)):
        near = (one["band"] == b) & (np.abs(one["distance"]) <= nl.BAND_WIDTH)
        assert near.sum() >= 1000, nl.BANDS[b]
        assert (one["distance"][near] < 0).sum() >= 300  # both sides of every threshold
    for k in range(len(nl.KINDS)):
        assert (one["kind"] == k).sum() >= 300, nl.KINDS[k]
    renews = table["renewal"][one["param"]] == 1
    assert 0.2 < renews.mean() < 0.8


def test_net_fast_subset():
    """Every 8th point of the net, rerun with the current code."""
    problems, n, _ = check_net(FAST_STRIDE)
    assert n > 1000
    assert not problems, "\n".join(problems)


@pytest.mark.slow
def test_net_whole():
    """Every point of the net, rerun with the current code."""
    problems, n, _ = check_net(1)
    assert n > 10_000
    assert not problems, "\n".join(problems)


def test_checker_catches_a_real_change():
    """The checker itself: stored stresses of a few points moved by 1e-8 p (and twice
    the floor sigma_N), a tangent
    by 1e-7 of its norm and the flags of a point built far from any threshold are each
    reported, while a flag change of a point inside its band is let through."""
    table, groups = load()
    g = groups["one"]
    rows = np.arange(0, g.n, 97)
    new = rerun(table, g, rows)
    assert not compare(table, g, rows, new).problems()  # the unchanged code passes
    d = g.data
    stored = {k: v.copy() for k, v in d.items()}
    picks = np.arange(3, 3 + 5 * 7, 7)  # positions in rows
    p = nl.mean_pressure(d["stress"][rows[picks]])
    floor = NEWTON_FLOOR * new["sigma_n"][picks]
    stored["stress"][rows[picks], 0] += 1e-8 * p + 2.0 * floor
    stored["tangent"][rows[picks[:2]]] *= 1.0 + 1e-7
    v = compare(table, nl.Group(g.name, g.set_name, stored), rows, new)
    assert set(v.failures["stress"]) == set(picks)
    # the stored stress is also the reference of the update without the tangent
    assert set(v.failures["stress_no_tangent"]) == set(picks)
    assert set(v.failures["tangent"]) == set(picks[:2])
    assert all(idx.size == 0 for k, idx in v.failures.items()
               if k not in ("stress", "stress_no_tangent", "tangent"))
    # half the tolerance is let through
    stored["stress"][rows[picks], 0] = d["stress"][rows[picks], 0] + 0.5e-9 * p + 0.5 * floor
    assert not compare(table, nl.Group(g.name, g.set_name, stored), rows, new).failures[
        "stress"].size

    far = int(np.flatnonzero(d["band"][rows] == 0)[0])
    near = np.flatnonzero((d["band"][rows] > 0) & (np.abs(d["distance"][rows]) < 1e-9))
    flipped = {k: v.copy() for k, v in new.items()}
    flipped["flags"][far, 0] ^= 16
    flipped["flags"][near[0], 0] ^= 4
    v = compare(table, g, rows, flipped)
    assert v.outside_band.tolist() == [far]
    assert set(v.disagree) == {far, int(near[0])}


def _rerun_changed(kn_factor: float = 1.0, general_kernel: bool = False, rows=None):
    table, groups = load()
    table = dict(table, kn=table["kn"] * kn_factor)
    material = nl.material

    def patched(*args, **kwargs):
        mat = material(*args, **kwargs)
        mat._general_kernel = general_kernel
        return mat

    g = groups["one"]
    rows = np.arange(0, g.n, 97) if rows is None else rows
    nl.material = patched
    try:
        new = rerun(table, g, rows)
    finally:
        nl.material = material
    return compare(load()[0], g, rows, new), new, g.data["stress"][rows]


def test_net_catches_a_changed_law():
    """A real change as small as kn x (1 + 1e-8) fails the net at most points."""
    v, new, _ = _rerun_changed(kn_factor=1.0 + 1e-8)
    assert v.failures["stress"].size > 0.8 * new["stress"].shape[0]
    assert v.outside_band.size == 0


@pytest.mark.slow
def test_net_lets_a_round_off_change_through():
    """The general kernel (the same algorithm, the other arithmetic path) passes the net:
    its tolerances are not tighter than round-off. It differs from the fast kernel at a
    few elastic points only (up to about 1e-13 p), so those are rerun."""
    d = load()[1]["one"].data
    rows = np.flatnonzero((d["band"] == 0) & (d["kind"] == nl.KINDS.index("elastic")))
    v, new, stored = _rerun_changed(general_kernel=True, rows=rows)
    assert np.any(new["stress"] != stored)  # it does differ (at round-off)
    assert not v.problems() and v.disagree.size == 0
