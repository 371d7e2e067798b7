"""Whole drained triaxial curves of the unchanged law, and their spread under a 1e-15 nudge.

Generates, under ``tests/regression/data/curves/``:

* ``<set>_e<e0>_p<kPa>.csv``: the drained triaxial curve (columns eps_a, q, p, eps_v, e;
  Pa, compression positive, strains from the start of the shear) of the material-point
  driver (``isotropic_then_drained``'s two stages: isotropic compression to p0 in 20
  stress increments, then drained triaxial to 25 % axial strain at d_eps_a = 1e-3) for
  the default parameters (e0 0.53 and 0.63, the default orientation set) and for
  ``h3d_fenicsx/data/karlsruhe-fine-sand-turnover.toml`` (e0 0.75 and 0.95, its own set), at
  p0 = 50, 200 and 400 kPa;
* ``perturbed.npz``: for each curve, ``N_PERTURBED`` runs from the same state at p0 with
  every floating-point field of its meso-structures multiplied by (1 + 1e-15 u),
  u uniform in [-1, 1] (seeded): the spread the unchanged kernel shows under round-off;
* ``spread.csv``: per curve, the peak q and its strain, and the largest deviation of the
  perturbed runs from the reference: |d peak q|, the median |dq| over the steps within
  +-2 % axial strain of the peak, max |d eps_v| over the whole curve (absolute).

Made from commit d58a5cb (the kernel before its rewrite). Command (one core, low
priority; about 30 s per curve with the default set on a 2 GHz core)::

    NUMBA_NUM_THREADS=1 nice -n 19 python tests/regression/make_curves.py

A rewritten kernel passes where its difference from these curves (peak q, median
|dq| around the peak, eps_v) is within 3x the spread or within 0.5 % of the peak
(0.1 % in eps_v), whichever is larger.
"""

from __future__ import annotations

import argparse
import csv
import sys
import time
from pathlib import Path

import numpy as np

from h3d_fenicsx.law import kernel as _k
from h3d_fenicsx.law.parameters import H3DParameters, default_parameters
from h3d_fenicsx.point import (
    PointResults,
    drained_triaxial,
    isotropic_compression,
    make_h3d_material,
)

HERE = Path(__file__).resolve().parent
OUT = HERE / "data" / "curves"
KARLSRUHE = HERE.parents[1] / "h3d_fenicsx" / "data" / "karlsruhe-fine-sand-turnover.toml"
PRESSURES = (50e3, 200e3, 400e3)
EPS_A_MAX, D_EPS, N_ISO = 0.25, 1e-3, 20
N_PERTURBED = 3
RELATIVE_NUDGE = 1e-15
#: Half-width (axial strain) of the window around the peak for the median |dq|.
PEAK_WINDOW = 0.02
COLUMNS = ("eps_a", "q", "p", "eps_v", "e")


def cases() -> list[tuple[str, H3DParameters, float]]:
    """(name, parameters, p0) of every curve."""
    out = []
    for tag, base, e0s in (("default", default_parameters(), (0.53, 0.63)),
                           ("karlsruhe", H3DParameters.from_toml(KARLSRUHE), (0.75, 0.95))):
        for e0 in e0s:
            for p0 in PRESSURES:
                out.append((f"{tag}_e{e0:.2f}_p{p0 / 1e3:.0f}", base.with_overrides(e0=e0), p0))
    return out


def nudge(state: np.ndarray, k: int, rng: np.random.Generator) -> np.ndarray:
    """The state with every float field of its meso-structures (not the status) scaled
    by (1 + 1e-15 u), u uniform in [-1, 1]."""
    out = state.copy()
    meso = out[:, _k.NX:_k.NX + _k.NF * k].reshape(out.shape[0], k, _k.NF)
    fields = [f for f in range(_k.NF) if f != _k.ST]
    meso[..., fields] *= 1.0 + RELATIVE_NUDGE * rng.uniform(-1.0, 1.0, meso[..., fields].shape)
    return out


def curve(res: PointResults) -> np.ndarray:
    return np.column_stack([res.eps_a, res.q, res.p, res.eps_v, res.e])


def spread(ref: np.ndarray, runs: list[np.ndarray]) -> dict[str, float]:
    """Largest deviation of the perturbed runs from the reference (see module doc)."""
    eps_a, q = ref[:, 0], ref[:, 1]
    i = int(np.argmax(q))
    window = np.abs(eps_a - eps_a[i]) <= PEAK_WINDOW + 1e-12
    d_peak = max(abs(r[:, 1].max() - q[i]) for r in runs)
    d_med = max(float(np.median(np.abs(r[window, 1] - q[window]))) for r in runs)
    d_ev = max(float(np.max(np.abs(r[:, 3] - ref[:, 3]))) for r in runs)
    return {"peak_q": float(q[i]), "eps_a_peak": float(eps_a[i]), "d_peak_q": d_peak,
            "median_dq_peak": d_med, "max_d_eps_v": d_ev}


def write_csv(path: Path, data: np.ndarray) -> None:
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(COLUMNS)
        w.writerows([[repr(float(v)) for v in row] for row in data])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--only", default=None, help="run only the curves whose name contains this")
    args = ap.parse_args(argv)
    OUT.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(20261219)
    perturbed: dict[str, np.ndarray] = {}
    rows = []
    for name, params, p0 in cases():
        if args.only and args.only not in name:
            continue
        t0 = time.time()
        mat = make_h3d_material(params)
        iso = isotropic_compression(mat, p0, N_ISO, axis="x1")
        runs = []
        for j in range(N_PERTURBED + 1):
            state = iso.state if j == 0 else nudge(iso.state, mat.orientations.size, rng)
            res = drained_triaxial(mat, state, EPS_A_MAX, D_EPS, "x1", confining=p0,
                                   strain=iso.end_strain)
            runs.append(curve(res))
        write_csv(OUT / f"{name}.csv", runs[0])
        perturbed[name] = np.stack(runs[1:])
        s = spread(runs[0], runs[1:])
        rows.append({"curve": name, **s})
        print(f"{name}: {time.time() - t0:.0f} s, " + ", ".join(f"{k} {v:.6g}" for k, v in
                                                            s.items()), file=sys.stderr)
    np.savez_compressed(OUT / "perturbed.npz", **perturbed)
    with (OUT / "spread.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
