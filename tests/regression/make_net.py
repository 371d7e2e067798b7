"""Generate the regression net of the 3D-H kernel: stored input/output pairs of
``Material.update``, made from commit d58a5cb (the kernel before its rewrite).

Writes ``tests/regression/data/net.npz`` (compressed). Command (a few minutes, one
core)::

    NUMBA_NUM_THREADS=1 nice -n 19 python tests/regression/make_net.py

What it holds (every array per point; how a point is rebuilt and rerun through the
public interface only is in ``netlib.py``):

* a parameter table (``table_*``): the default set, the Karlsruhe set (renewal
  "turnover") and random variations of kn, kt/kn, phi_g, e0, r_g, of the buckling
  mode (meso/hexagon), the localisation (normal/literal), the renewal, the sub-steps
  and the event mode;
* group ``one``: ``N_GENERIC`` points of random state and increment and
  ``N_PER_BAND`` points per threshold band, each with its own one-orientation set
  (Euler angles); group ``small_*``: points with the small sets ``SMALL_SETS``;
* inputs: ``param`` (table row), ``angles``, ``e_iso``, ``shear``, ``has_shear``,
  ``commit_shear`` (the starting state's history), ``deps`` (the step);
* outputs: ``stress``, ``tangent``, ``meso`` (``MESO_FLOATS`` of the new state; group
  ``one`` only), ``flags`` (per meso-structure regime bits, ``FLAG_BITS``),
  ``pending``, ``void_ratio``, ``committed_stress`` and ``committed_flags`` (after
  ``commit_events`` and ``commit_renewal`` of the new state);
* ``kind`` (the starting state's regime, ``KINDS``), ``band`` (``BANDS``: the threshold
  the step was built near) and ``distance`` (signed distance to it in the band's unit,
  positive on the side where the hexagon has not switched; see ``netlib.BAND_WIDTH``).

Threshold points: along a random direction of the step the strain scale is bisected
to the last float before the first change of the regime flags; the distance is the
derivative of the band's measure times the offset in scale: for ``sliding``
(mu N - |T|) / (mu N) of the contact whose elastic trial reaches the Coulomb cone; for
``opening`` the overlap / 2 r_g of the contact that opens, past the criterion
-event_tol 2 r_g; for ``buckling`` the opening angle (rad) of the hexagon that is lost.
A meso-structure is lost when one of its contacts opens (H3D-NOTES §4), so the last
two bands are built on the same kind of event, measured in the two units of the
issue; in practice it is contact 2 or 4 (along n) in 97 % of them, contact 1 or 3 in
3 %, and the geometric limit (the hexagon flattens) twice. The point is then placed at
a target distance, 70 % within the band (1e-10 ... 5e-10), 30 % just outside it
(2e-9 ... 1e-7), on either side. Not closer than 1e-10: there a change of the
round-off alone flips the regime (the elastic trial force is T1 + kt d1 sin(alpha' -
alpha), the rotation of a step as a difference of nearly equal products; for a small
step from an isotropic state its round-off reaches 2e-11 of the cone, measured with the
rewritten kernel against d58a5cb), so such a point cannot tell a round-off change from
a real one.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import netlib as nl  # noqa: E402

from h3d_fenicsx.law import kernel as _k  # noqa: E402
from h3d_fenicsx.law.parameters import H3DParameters, default_parameters  # noqa: E402

OUT = Path(__file__).resolve().parent / "data" / "net.npz"
#: Nearest distance to a threshold of a point inside its band (module doc).
INSIDE_MIN = 1e-10
REPO = Path(__file__).resolve().parents[2]
KARLSRUHE = REPO / "h3d_fenicsx" / "data" / "karlsruhe-fine-sand-turnover.toml"
SEED = 22
N_PARAMS = 32
N_GENERIC = 4500
N_PER_BAND = 1850
SMALL_SETS = {"turned:4x4x4": 150, "turned:6x6x6+sym": 100, "axisym:6x4": 150}
#: Scan of the strain scale for the first change of regime.
SCAN = np.geomspace(1e-7, 3e-2, 24)


def parameter_table(rng: np.random.Generator) -> dict[str, np.ndarray]:
    rows = []
    for base in (default_parameters(), H3DParameters.from_toml(KARLSRUHE)):
        rows.append(dict(kn=base.kn, kt_over_kn=base.kt / base.kn, phi_g=base.phi_g,
                         e0=base.e0, r_g=base.r_g, renewal_strain=base.renewal_strain,
                         renewal_load=base.renewal_load, hexagon=0, literal=0,
                         renewal=int(base.renewal == "turnover"), substeps=1, event_mode=1))
    while len(rows) < N_PARAMS:
        r_g = float(rng.choice([3e-4, 1e-4, 1e-3]))
        rows.append(dict(
            kn=r_g * 10 ** rng.uniform(7.7, 9.0), kt_over_kn=rng.uniform(0.1, 1.0),
            phi_g=rng.uniform(15.0, 40.0), e0=rng.uniform(0.45, 1.0), r_g=r_g,
            renewal_strain=rng.uniform(0.01, 0.1), renewal_load=rng.uniform(0.0, 1.0),
            hexagon=int(rng.random() < 0.25), literal=int(rng.random() < 0.15),
            renewal=0, substeps=int(rng.choice([1, 1, 1, 2, 3])),
            event_mode=int(rng.random() < 0.85)))
        if not rows[-1]["hexagon"] and rng.random() < 0.45:
            rows[-1]["renewal"] = 1  # the renewal regains whole meso-structures only
    table = {k: np.array([r[k] for r in rows], dtype=np.float64) for k in nl.PARAM_FLOATS}
    table.update({k: np.array([r[k] for r in rows], dtype=np.int8) for k in nl.PARAM_INTS})
    return table


def random_history(rng, table, i, axisym: bool) -> tuple[float, np.ndarray, bool, bool]:
    """(e_iso, shear, has_shear, commit_shear) of one point."""
    stiff = table["kn"][i] / table["r_g"][i]
    e_iso = 10 ** rng.uniform(4.0, 6.0) / stiff  # about 10 kPa ... 1 MPa
    has_shear = rng.random() < 0.75
    shear = np.zeros(6)
    if has_shear:
        shear = random_direction(rng, axisym) * 10 ** rng.uniform(-4.5, -2.0)
    return e_iso, shear, has_shear, bool(rng.random() < 0.8)


def random_direction(rng, axisym: bool) -> np.ndarray:
    if axisym:
        a, b = rng.normal(size=2)
        u = np.array([a, b, b, 0.0, 0.0, 0.0])
    else:
        u = rng.normal(size=6)
    return u / np.linalg.norm(u)


class Step:
    """One material and starting state; the stored step along a direction ``u``."""

    def __init__(self, mat, state0, u):
        self.mat, self.state0, self.u = mat, state0, u

    def state1(self, s: float) -> np.ndarray:
        out = np.empty_like(self.state0)
        self.mat.update(np.ascontiguousarray(s * self.u[None]), self.state0,
                        np.empty((1, 6)), None, out)
        return out

    def flags(self, s: float) -> np.ndarray:
        """``netlib.flags_of`` of the state at scale s, read from this commit's layout
        (``kernel.ST``; the same bits, many times faster than ``meso_state``)."""
        k = self.mat.orientations.size
        st = self.state1(s)[0, _k.NX + _k.ST:_k.NX + _k.NF * k:_k.NF].astype(np.uint8)
        alive_a, alive_b = (st & 1) == 0, (st & 2) == 0
        return (st & 15) | (st & 16) * alive_a | (st & 32) * alive_b


def _switch(step: Step) -> tuple[float, float] | None:
    """(s_a, s_b): adjacent floats of the scale across the first change of flags."""
    prev, f_prev = SCAN[0], step.flags(SCAN[0])
    for s in SCAN[1:]:
        f = step.flags(s)
        if not np.array_equal(f, f_prev):
            lo, hi, f_lo = prev, s, f_prev
            while True:
                mid = 0.5 * (lo + hi)
                if mid <= lo or mid >= hi:
                    return lo, hi
                if np.array_equal(step.flags(mid), f_lo):
                    lo = mid
                else:
                    hi = mid
        prev, f_prev = s, f
    return None


def _measure(step: Step, s: float, k: int, band: str, hexagon: str, contact: str) -> float:
    """The band's measure at scale s for meso-structure k (see module doc)."""
    ms = step.mat.meso_state(step.state1(s))
    two_r = 2.0 * step.mat.params.r_g
    if band == "opening":
        return (two_r - ms[contact][0, k]) / two_r
    if band == "sliding":
        n, t = (ms["n1"], ms["t1"]) if hexagon == "a" else (ms["n3"], ms["t3"])
        mu_n = step.mat.params.tan_phi_g * n[0, k]
        return (mu_n - abs(t[0, k])) / mu_n
    return math.radians(ms[f"alpha_{hexagon}"][0, k])


def classify(step: Step, want: str) -> dict | None:
    """The first threshold along the step: band, the last unswitched scale, its side
    and the slope of the band's measure; None if there is none or it is unclear."""
    sw = _switch(step)
    if sw is None:
        return None
    s_a, s_b = sw
    fa, fb = step.flags(s_a), step.flags(s_b)
    k = int(np.flatnonzero(fa != fb)[0])
    diff = int(fa[k] ^ fb[k])
    event_bits = 0b1111
    if diff & event_bits:
        switched_at_b = bool(fb[k] & diff & event_bits)
    else:
        switched_at_b = bool(fb[k] & diff)
    s_u, s_s = (s_a, s_b) if switched_at_b else (s_b, s_a)
    f_u = fa if switched_at_b else fb
    ms = step.mat.meso_state(step.state1(s_u))
    two_r = 2.0 * step.mat.params.r_g
    tol = step.mat.event_tol
    if diff & event_bits:
        # the contact that opens: the smallest margin over the alive hexagons
        margins = {}
        for h, contacts in (("a", ("d1", "d2")), ("b", ("d3", "d4"))):
            if not ms[f"buckled_{h}"][0, k]:
                for c in contacts:
                    margins[(h, c)] = (two_r - ms[c][0, k]) / two_r + tol
        (hexagon, contact), m = min(margins.items(), key=lambda kv: kv[1])
        # a contact opens: measured as an overlap (opening) or as the hexagon's angle
        # (buckling), whichever band still wants points; the geometric limit (the
        # hexagon flattens, no contact at its criterion) has only the angle
        band = want if (m < 1e-9 and want in ("opening", "buckling")) else "buckling"
    else:
        hexagon = "a" if diff & 16 else "b"
        band, contact = "sliding", ""
    direction = 1.0 if s_u > s_s else -1.0  # from the threshold into the unswitched side
    for rel in (1e-7, 1e-9, 1e-11):
        s_u2 = s_u + direction * rel * s_u
        if np.array_equal(step.flags(s_u2), f_u):
            break
    else:
        return None
    g1 = _measure(step, s_u, k, band, hexagon, contact)
    g2 = _measure(step, s_u2, k, band, hexagon, contact)
    slope = abs((g2 - g1) / (s_u2 - s_u))
    if not (math.isfinite(slope) and slope > 0.0):
        return None
    return dict(band=band, s_u=s_u, direction=direction, slope=slope, f_u=f_u,
                f_s=step.flags(s_s))


def place(step: Step, c: dict, rng) -> tuple[float, float] | None:
    """(scale, signed distance) of a point at a random target distance from c's band."""
    inside = rng.random() < 0.7
    target = 10 ** (rng.uniform(math.log10(INSIDE_MIN), math.log10(5e-10)) if inside
                    else rng.uniform(math.log10(2e-9), -7.0))
    side = 1.0 if rng.random() < 0.5 else -1.0
    s = c["s_u"] + c["direction"] * side * target / c["slope"]
    dist = c["slope"] * (s - c["s_u"]) * c["direction"]
    f = step.flags(s)
    expected = c["f_u"] if dist >= 0.0 else c["f_s"]
    if abs(dist) > 1e-13 and not np.array_equal(f, expected):
        return None  # another switch close by: not a clean point of this band
    return s, dist


def generate_group(rng, table, set_name: str, n_generic: int, n_per_band: int,
                   params_ok) -> dict[str, np.ndarray]:
    axisym = set_name.startswith("axisym")
    quota = {"none": n_generic, **{b: n_per_band for b in nl.BANDS[1:]}}
    rows: list[dict] = []
    tries = 0
    while any(v > 0 for v in quota.values()):
        tries += 1
        if tries > 50 * (n_generic + 3 * n_per_band):
            raise RuntimeError(f"{set_name or 'one'}: quotas not met: {quota}")
        i = int(rng.choice(params_ok))
        angles = np.array([rng.uniform(0, 2 * np.pi), math.acos(rng.uniform(-1, 1)),
                           rng.uniform(0, 2 * np.pi)])
        mat = nl.material(table, i, set_name, angles)
        e_iso, shear, has_shear, commit = random_history(rng, table, i, axisym)
        state0 = nl.start_state(mat, np.array([e_iso]), shear[None], np.array([has_shear]),
                                np.array([commit]))
        u = random_direction(rng, axisym)
        row = dict(param=i, angles=angles, e_iso=e_iso, shear=shear, has_shear=has_shear,
                   commit_shear=commit)
        bands_left = any(quota[b] > 0 for b in nl.BANDS[1:])
        want_band = bands_left and (quota["none"] <= 0 or (rng.random() < 0.5
                                                           and table["substeps"][i] == 1))
        if not want_band:
            if rng.random() < 0.01:
                s = 0.0
            else:
                s = 10 ** rng.uniform(-9.0, -2.5)
            row.update(deps=s * u, band=0, distance=np.inf)
            quota["none"] -= 1
        else:
            if table["substeps"][i] != 1:
                continue
            step = nl_step(mat, state0, u)
            open_bands = [b for b in nl.BANDS[1:] if quota[b] > 0]
            c = classify(step, str(rng.choice(open_bands)))
            if c is None or quota[c["band"]] <= 0:
                continue
            placed = place(step, c, rng)
            if placed is None:
                continue
            s, dist = placed
            row.update(deps=s * u, band=nl.BANDS.index(c["band"]), distance=dist)
            quota[c["band"]] -= 1
        out = nl.run(mat, state0, row["deps"][None])
        row["kind"] = int(nl.kind_of(nl.flags_of(mat, state0), np.array([has_shear]))[0])
        for key, v in out.items():
            if key != "stress_no_tangent":
                row[key] = v[0]
        rows.append(row)
    data = {k: np.array([r[k] for r in rows]) for k in rows[0]}
    data["param"] = data["param"].astype(np.int16)
    data["band"] = data["band"].astype(np.int8)
    data["kind"] = data["kind"].astype(np.int8)
    data["pending"] = data["pending"].astype(np.int32)
    if set_name:
        del data["angles"], data["meso"]  # the sets are named; meso floats: one-orientation only
    print(f"{set_name or 'one'}: {len(rows)} points from {tries} candidates", file=sys.stderr)
    return data


def nl_step(mat, state0, u) -> Step:
    return Step(mat, state0, u)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description="Generate the regression net (module doc).")
    ap.add_argument("--fraction", type=float, default=1.0,
                    help="make only this fraction of the points (a trial run)")
    ap.add_argument("--out", type=Path, default=OUT)
    args = ap.parse_args(argv)
    f = args.fraction
    t0 = time.time()
    rng = np.random.default_rng(SEED)
    table = parameter_table(rng)
    out = {f"table_{k}": v for k, v in table.items()}
    out["made_by"] = np.array(f"commit d58a5cb, tests/regression/make_net.py, seed {SEED}")
    all_rows = np.arange(N_PARAMS)
    groups = {"one": generate_group(rng, table, "", int(f * N_GENERIC), int(f * N_PER_BAND),
                                    all_rows)}
    normal = all_rows[table["literal"] == 0]
    for name, n in SMALL_SETS.items():
        ok = normal if "+sym" in name or name.startswith("axisym") else all_rows
        groups[name] = generate_group(rng, table, name, int(f * n / 2), int(f * n / 6), ok)
    for g, data in groups.items():
        for k, v in data.items():
            out[f"{g}/{k}"] = v
    args.out.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(args.out, **out)
    print(f"wrote {args.out} ({args.out.stat().st_size} bytes) in {time.time() - t0:.0f} s",
          file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
