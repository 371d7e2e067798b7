"""The four Karlsruhe fine sand oedometer tests against the 3D-H law: the baseline.

``python demos/oedometer_kfs.py [--params FILE] [--orientations SET,...] [--output DIR]``

For each of OE1, OE4, OE8 and OE12 (``tests/data/kfs_oedometer``, or ``--data DIR``) and
each orientation set (default: the parameter file's own and ``axisym:16x16+sym``), the
oedometric test as ``h3d-calibrate`` runs it (:mod:`h3d_fenicsx.point.oedometer`): a K0
start to 25 kPa from the model e0 that gives the laboratory void ratio there, loading to
the test's largest vertical stress, unloading to 25 kPa, reloading. Reported per test: the
fall of e from 25 to 400 kPa on first loading, model over laboratory, and the fraction of
it recovered on unloading from 400 to 25 kPa, model and laboratory
(:func:`h3d_fenicsx.point.oedometer.branch_changes`). Writes ``oedometer_kfs.csv`` (one
row per test and set), ``oedometer_kfs_curves.csv`` (the model curves) and
``oedometer_kfs.png`` (e against ln sigma_v, the laboratory points as circles) into
``--output`` (default ``demos/report/oedometer``).
"""

from __future__ import annotations

import argparse
import csv
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from h3d_fenicsx.cli import check_writable_folder  # noqa: E402
from h3d_fenicsx.law.parameters import H3DParameters  # noqa: E402
from h3d_fenicsx.point import calibrate as cal  # noqa: E402
from h3d_fenicsx.point import labdata  # noqa: E402

TESTS = ("OE1", "OE4", "OE8", "OE12")
DATA = REPO / "tests" / "data" / "kfs_oedometer"
PARAMS = REPO / "h3d_fenicsx" / "data" / "karlsruhe-fine-sand.toml"
OUT = REPO / "demos" / "report" / "oedometer"


def run_one(test: labdata.LabTest, params: H3DParameters, oset: str) -> dict:
    """One model run of an oedometric test with the orientation set ``oset``."""
    opts = cal.ObjectiveOptions()
    target = cal.prepare_target(test, opts)
    spec = cal.run_spec(target, opts, cal.FitSettings(orientations=oset))
    t0 = time.perf_counter()
    run = cal.simulate(spec, params.to_dict())
    if run["error"] or run["failed"]:
        raise SystemExit(f"{test.name} with {oset}: {run['error'] or run['failed']}")
    curve = cal.model_curve(run, "engineering")
    err = cal.test_errors(target, curve)
    return {"test": test.name, "orientations": oset, "e_lab_25kPa": test.e0,
            "e0_model": run["e0_model"], "de_lab": err["de_load_lab"],
            "de_model": err["de_load_model"], "de_ratio": err["de_load_ratio"],
            "recovered_lab": err["recovered_lab"], "recovered_model": err["recovered_model"],
            "objective": err["objective"], "wall_s": time.perf_counter() - t0,
            "curve": curve}


def plot(rows: list[dict], tests: dict, path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sets = list(dict.fromkeys(r["orientations"] for r in rows))
    fig, axes = plt.subplots(1, len(sets), figsize=(6.5 * len(sets), 5), squeeze=False)
    for ax, oset in zip(axes[0], sets, strict=True):
        for i, name in enumerate(tests):
            t, color = tests[name], f"C{i}"
            ax.semilogx(t.sigma_v[t.sigma_v > 0] / 1e3, t.e[t.sigma_v > 0], "o", ms=3.5,
                        mfc="none", color=color, label=f"{name} laboratory")
            (r,) = [r for r in rows if r["test"] == name and r["orientations"] == oset]
            c = r["curve"]
            keep = c["branch"] > 0
            ax.semilogx(c["sigma_v"][keep] / 1e3, c["e"][keep], "-", color=color, lw=1.4,
                        label=f"{name} model (de x{r['de_ratio']:.2f})")
        ax.axvline(25.0, color="0.6", lw=0.8, ls=":")
        ax.set(xlabel="vertical stress sigma_v (kPa)", ylabel="void ratio e",
               title=f"oedometer, model from 25 kPa: {oset}")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7, ncol=2, loc="lower left")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--params", default=str(PARAMS), help="parameter file (default: shipped "
                   "karlsruhe-fine-sand.toml)")
    p.add_argument("--orientations", default=None,
                   help="comma-separated orientation sets (default: the file's, "
                        "axisym:16x16+sym)")
    p.add_argument("--data", default=str(DATA), help="folder of OE1/OE4/OE8/OE12.dat")
    p.add_argument("--output", default=str(OUT), help="output folder")
    args = p.parse_args(argv)
    try:
        params = H3DParameters.from_toml(args.params)
        sets = (args.orientations.split(",") if args.orientations
                else [params.orientations, "axisym:16x16+sym"])
        tests = {n: labdata.read_test(Path(args.data) / f"{n}.dat", fmt="kfs-oedometer")
                 for n in TESTS}
        out = Path(args.output)
        check_writable_folder(out, f"--output {args.output!r}")
    except (ValueError, OSError) as exc:
        print(f"oedometer_kfs: error: {exc}", file=sys.stderr)
        return 2
    rows = []
    for oset in sets:
        for name, t in tests.items():
            r = run_one(t, params, oset)
            rows.append(r)
            print(f"{oset:24s} {name:5s} de model/lab {r['de_ratio']:.3f}  recovered "
                  f"model {r['recovered_model']:.3f} lab {r['recovered_lab']:.3f}  "
                  f"({r['wall_s']:.1f} s)", flush=True)
    keys = [k for k in rows[0] if k != "curve"]
    with (out / "oedometer_kfs.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(keys)
        for r in rows:
            w.writerow([r[k] if isinstance(r[k], str) else f"{r[k]:.6g}" for k in keys])
    with (out / "oedometer_kfs_curves.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["test", "orientations", "branch", "sigma_v_kPa", "eps_a_pct", "e"])
        for r in rows:
            c = r["curve"]
            for b, s, ea, e in zip(c["branch"], c["sigma_v"], c["eps_a"], c["e"], strict=True):
                w.writerow([r["test"], r["orientations"], int(b), f"{s / 1e3:.6f}",
                            f"{100 * ea:.6f}", f"{e:.6f}"])
    png = plot(rows, tests, out / "oedometer_kfs.png")
    ratios = np.array([r["de_ratio"] for r in rows])
    print(f"de model/lab {ratios.min():.2f}-{ratios.max():.2f}; wrote {out / 'oedometer_kfs.csv'}"
          f", {png}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
