"""Orientation-set and step-size study for the 3D-H law at the material point.

Question: which orientation set (and which axial strain increment) keeps the
material-point response of a drained triaxial test at 200 kPa to 25 % axial
strain converged and smooth, at the lowest cost, whatever the loading axis?

For every candidate set and for loading along x1 and along x3 we run
isotropic compression to 200 kPa then drained triaxial compression with the
material-point driver (the same event loop as the FE) and measure, against a
fine reference run:

* ``err_q``   -- max over the curve of |q - q_ref| / peak(q_ref)      (target < 2 %)
* ``err_ev``  -- max over the curve of |eps_v - eps_v_ref| (absolute, in %)
* ``drop``    -- largest one-step drop of q / peak(q)                 (target < 1 %)

Symmetric copies of a meso-structure buckle in the same increment; on a product
grid aligned with the loading axis whole classes go at once and q jumps. The
``turned`` sets (a product grid turned by a fixed generic rotation) keep exact
isotropy and align no class with x1, x2 or x3 (see h3d_fenicsx.law.orientations).

The step-size study then runs the chosen set with increments from 2e-3 to 1e-5
and compares each with the 1e-5 run.

Run (about 5 minutes on one core; ``--quick`` for a smoke run)::

    python demos/orientation_study.py            # writes demos/report/orientation_*.{csv,png}

Outputs: a table on stdout, ``demos/report/orientation_study[_nsubN].csv`` and ``.png``
(``--substeps N``), ``step_study_<set>.csv`` and ``.png``. The report
(demos/report/README.md) was made with::

    python demos/orientation_study.py --skip-steps                  # sets, 1 sub-step
    python demos/orientation_study.py --skip-sets --chosen default
    python demos/orientation_study.py --skip-sets --chosen turned:32x32x32+sym
    python demos/orientation_study.py --fidelity turned:24x24x24+sym,turned:32x32x32+sym,default
"""

from __future__ import annotations

import argparse
import csv
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from h3d_fenicsx import point as drivers  # noqa: E402
from h3d_fenicsx.law.orientations import orientation_set  # noqa: E402
from h3d_fenicsx.law.parameters import default_parameters  # noqa: E402

REPORT = Path(__file__).resolve().parent / "report"
P0 = 200e3          # confining pressure (Pa)
EPS_MAX = 0.25      # final axial strain
TARGET_ERR_Q = 0.02  # error of q against the fine reference, fraction of the peak
TARGET_DROP = 0.01   # largest one-step drop of q, fraction of the peak

# Candidate sets, cheapest first within each family. "+sym" keeps one entry per class
# of the exact 8-element symmetry group (normal projection): same answer, 8x cheaper.
CANDIDATES = [
    "product:8x8x8",          # the paper-style grid (512 entries, no reduction)
    "product:16x16x16+sym",
    "product:24x24x24+sym",
    "turned:8x8x8+sym",
    "turned:12x12x12+sym",
    "turned:16x16x16+sym",    # the kernel's initial default
    "turned:20x20x20+sym",
    "turned:24x24x24+sym",
    "turned:32x32x32+sym",
    "turned:40x40x40+sym",
]
REFERENCE = "turned:48x48x48+sym"    # 13824 entries (110592 orientations)
QUICK = (["product:8x8x8+sym", "turned:8x8x8+sym", "turned:12x12x12+sym"],
         "turned:16x16x16+sym")


def run(orientations: str, axis: str, d_eps: float, n_substeps: int = 1,
        progress: int | None = None):
    """Isotropic compression to P0 then drained triaxial to EPS_MAX; returns results."""
    params = default_parameters().with_overrides(orientations=orientations)
    material = drivers.make_h3d_material(params)
    opt = drivers.DriverOptions(progress_every=progress, n_substeps=n_substeps,
                                stop_on_failure=True)
    t0 = time.perf_counter()
    res = drivers.isotropic_then_drained(material, P0, EPS_MAX, d_eps, axis=axis, options=opt)
    res.meta["wall"] = time.perf_counter() - t0
    return res


def compare(res, ref) -> dict:
    """Error measures of ``res`` against ``ref`` (on the coarser of the two grids).

    ``err_q`` is over the whole curve; ``err_q_5`` / ``err_q_10`` only up to 5 % / 10 %
    axial strain (the large-strain part converges much more slowly, see the report).
    """
    q_ref = np.interp(res.eps_a, ref.eps_a, ref.q)
    ev_ref = np.interp(res.eps_a, ref.eps_a, ref.eps_v)
    peak_ref = float(ref.q.max())
    dq = np.abs(res.q - q_ref) / peak_ref
    sel = res.eps_a >= 0.24 - 1e-12
    collapsed = "failed" in res.meta  # the run stopped early: the point lost all its load
    beyond = ref.q[ref.eps_a > res.eps_a[-1]]
    err_q = max(float(np.max(dq)), float(beyond.max()) / peak_ref if collapsed else 0.0)
    return {
        "collapsed_at": float(res.eps_a[-1]) if collapsed else np.nan,
        "err_q": err_q,
        "err_q_5": float(np.max(dq[res.eps_a <= 0.05 + 1e-12])),
        "err_q_10": float(np.max(dq[res.eps_a <= 0.10 + 1e-12])),
        "err_ev": float(np.max(np.abs(res.eps_v - ev_ref))),
        "drop": 1.0 if collapsed else largest_drop(res),
        "q_over_p_24_25": float(np.mean(res.q_over_p[sel])) if sel.any() else np.nan,
    }


def largest_drop(res) -> float:
    """Largest one-step drop of q, as a fraction of the peak of q."""
    return float(max(0.0, np.max(-np.diff(res.q))) / res.q.max())


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--d-eps", type=float, default=1e-4, help="axial increment of the set study")
    ap.add_argument("--substeps", type=int, default=1,
                    help="kernel sub-steps per increment in the set study (all runs)")
    ap.add_argument("--quick", action="store_true", help="a small smoke run")
    ap.add_argument("--skip-steps", action="store_true", help="skip the step-size study")
    ap.add_argument("--chosen", default=None, help="set for the step-size study (default: pick)")
    ap.add_argument("--skip-sets", action="store_true",
                    help="only the step-size study (of --chosen), no set study")
    ap.add_argument("--fidelity", default=None, metavar="SET[,SET...]",
                    help="only the fidelity study: these sets at increments 1e-4 to 1e-3 "
                         "against the fine reference at 1e-4 (the FE demo's choice)")
    args = ap.parse_args(argv)
    REPORT.mkdir(parents=True, exist_ok=True)
    candidates, reference = (QUICK if args.quick else (CANDIDATES, REFERENCE))
    axes = ("x1", "x3")
    tag = "" if args.substeps == 1 else f"_nsub{args.substeps}"  # output file suffix
    nsub = args.substeps

    if args.fidelity:
        return fidelity_study(args.fidelity.split(","), reference, axes)
    if args.skip_sets:
        chosen = args.chosen or "default"
    else:
        # 1. The fine reference, for each axis (same increment as the candidates, so that
        #    the difference measures the orientation quadrature only).
        refs = {}
        for axis in axes:
            refs[axis] = run(reference, axis, args.d_eps, nsub)
            r = refs[axis]
            print(f"reference {reference} axis {axis}: peak q {r.q.max() / 1e3:.1f} kPa at "
                  f"{100 * r.eps_a[np.argmax(r.q)]:.2f} %, q/p(24-25 %) "
                  f"{np.mean(r.q_over_p[r.eps_a >= 0.24 - 1e-12]):.3f} ({r.meta['wall']:.0f} s)",
                  flush=True)
            r.to_csv(REPORT / f"orientation_reference_{axis}{tag}.csv", every=10)

        # 2. The candidates.
        rows, curves = [], {}
        print(f"\n{'set':24s} {'n':>5s} {'axis':>4s} {'err_q %':>8s} {'<=5%':>6s} {'<=10%':>6s} "
              f"{'err_ev %':>9s} {'drop %':>7s} {'q/p 25':>7s} {'events':>7s} {'time s':>7s}")
        for name in candidates:
            n = orientation_set(name).size
            for axis in axes:
                res = run(name, axis, args.d_eps, nsub)
                m = compare(res, refs[axis])
                curves[name, axis] = res
                rows.append({"set": name, "n": n, "axis": axis, **m,
                             "events": int(res.events.sum()), "time_s": res.meta["wall"]})
                print(f"{name:24s} {n:5d} {axis:>4s} {100 * m['err_q']:8.2f} "
                      f"{100 * m['err_q_5']:6.2f} {100 * m['err_q_10']:6.2f} "
                      f"{100 * m['err_ev']:9.3f} {100 * m['drop']:7.2f} {m['q_over_p_24_25']:7.3f} "
                      f"{rows[-1]['events']:7d} {res.meta['wall']:7.1f}", flush=True)
        _write_csv(REPORT / f"orientation_study{tag}.csv", rows)

        # 3. Pick: the cheapest set meeting both targets for both axes.
        ok = {}
        for r in rows:
            good = r["err_q"] < TARGET_ERR_Q and r["drop"] < TARGET_DROP
            ok[r["set"]] = ok.get(r["set"], True) and good
        passing = sorted((orientation_set(s).size, s) for s, g in ok.items() if g)
        # Fallback if none passes over the whole curve: the cheapest set that passes the
        # drop criterion and the q criterion up to 10 % axial strain.
        ok10 = {}
        for r in rows:
            good = r["err_q_10"] < TARGET_ERR_Q and r["drop"] < TARGET_DROP
            ok10[r["set"]] = ok10.get(r["set"], True) and good
        passing10 = sorted((orientation_set(s).size, s) for s, g in ok10.items() if g)
        print(f"sets meeting them up to 10 % axial strain: "
              f"{', '.join(s for _, s in passing10) or 'none'}")
        chosen = args.chosen or (passing[0][1] if passing else
                                 passing10[0][1] if passing10 else "default")
        print(f"\nsets meeting err_q < {100 * TARGET_ERR_Q:g} % and drop < {100 * TARGET_DROP:g} % "
              f"on both axes: {', '.join(s for _, s in passing) or 'none'}")
        print(f"chosen default set: {chosen} ({orientation_set(chosen).size} entries)")
        _plot_sets(rows, curves, refs, REPORT / f"orientation_study{tag}.png")

    # 4. Step-size study with the chosen set (both axes), against its own finest run.
    if not args.skip_steps:
        # (axial increment, kernel sub-steps per increment); the last one is the finest.
        # Sub-steps refine the kernel integration within an increment only; smaller
        # increments also refine the event detection and the Newton/event loop.
        configs = [(2e-3, 1), (1e-3, 1), (5e-4, 1), (2e-4, 1), (1e-4, 1), (1e-4, 5),
                   (5e-5, 1), (2e-5, 1), (1e-5, 1)]
        if args.quick:
            configs = [(1e-3, 1), (2e-4, 1), (1e-4, 1), (1e-4, 4), (5e-5, 1)]
        srows, scurves = [], {}
        print(f"\nstep study, set {chosen} (errors against its finest run)\n"
              f"{'d_eps':>8s} {'nsub':>4s} {'axis':>4s} {'err_q %':>8s} {'<=10%':>6s} "
              f"{'err_ev %':>9s} {'drop %':>7s} {'q/p 24-25%':>10s} {'time s':>7s}")
        for axis in axes:
            for d, ns in configs:
                scurves[d, ns, axis] = run(chosen, axis, d, ns)
            finest = scurves[(*configs[-1], axis)]
            for d, ns in configs:
                res = scurves[d, ns, axis]
                m = compare(res, finest)
                srows.append({"d_eps": d, "n_substeps": ns, "axis": axis, **m,
                              "time_s": res.meta["wall"]})
                print(f"{d:8.0e} {ns:4d} {axis:>4s} {100 * m['err_q']:8.2f} "
                      f"{100 * m['err_q_10']:6.2f} {100 * m['err_ev']:9.3f} "
                      f"{100 * m['drop']:7.2f} {m['q_over_p_24_25']:10.4f} "
                      f"{res.meta['wall']:7.1f}", flush=True)
        stag = chosen.replace(":", "_").replace("+", "_")  # file-name friendly set name
        _write_csv(REPORT / f"step_study_{stag}.csv", srows)
        _plot_steps(srows, scurves, chosen, REPORT / f"step_study_{stag}.png")
    return 0


def fidelity_study(sets, reference, axes,
                   increments=(1e-4, 2e-4, 5e-4, 1e-3)) -> int:
    """Each set at each increment (one sub-step) against the reference at 1e-4.

    Answers "which set and which increment keep the material point within 2 % of the
    fine reference"; writes ``fidelity_study.csv``.
    """
    rows = []
    print(f"{'set':24s} {'d_eps':>7s} {'axis':>4s} {'err_q %':>8s} {'<=5%':>6s} "
          f"{'err_ev %':>9s} {'drop %':>7s} {'time s':>7s}")
    for axis in axes:
        ref = run(reference, axis, 1e-4)
        for name in sets:
            for d in increments:
                res = run(name, axis, d)
                m = compare(res, ref)
                rows.append({"set": name, "d_eps": d, "axis": axis, **m,
                             "time_s": res.meta["wall"]})
                print(f"{name:24s} {d:7.0e} {axis:>4s} {100 * m['err_q']:8.2f} "
                      f"{100 * m['err_q_5']:6.2f} {100 * m['err_ev']:9.3f} "
                      f"{100 * m['drop']:7.2f} {res.meta['wall']:7.1f}", flush=True)
    _write_csv(REPORT / "fidelity_study.csv", rows)
    return 0


def _write_csv(path: Path, rows: list[dict]) -> None:
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    print(f"wrote {path}")


def _plot_sets(rows, curves, refs, path: Path) -> None:
    fig, ax = plt.subplots(2, 2, figsize=(12, 8))
    for axis, mk in (("x1", "o"), ("x3", "s")):
        for fam, ls in (("product", "--"), ("turned", "-")):
            sel = [r for r in rows if r["axis"] == axis and r["set"].startswith(fam)
                   and r["set"].endswith("+sym")]
            n = [r["n"] for r in sel]
            ax[0, 0].loglog(n, [100 * r["err_q"] for r in sel], ls, marker=mk,
                            label=f"{fam}, axis {axis}")
            ax[0, 1].loglog(n, [max(100 * r["drop"], 1e-3) for r in sel], ls, marker=mk,
                            label=f"{fam}, axis {axis}")
    ax[0, 0].axhline(100 * TARGET_ERR_Q, color="k", lw=0.8)
    ax[0, 1].axhline(100 * TARGET_DROP, color="k", lw=0.8)
    ax[0, 0].set(xlabel="orientations (after symmetry reduction)",
                 ylabel="max |q - q_ref| / peak (%)")
    ax[0, 1].set(xlabel="orientations (after symmetry reduction)",
                 ylabel="largest one-step drop of q / peak (%)")
    ax[0, 0].legend(fontsize=8)
    for j, axis in enumerate(("x1", "x3")):
        a = ax[1, j]
        a.plot(100 * refs[axis].eps_a, refs[axis].q / 1e3, "k", lw=2, label="reference")
        for (name, ax_), res in curves.items():
            if ax_ == axis and name in ("product:8x8x8", "turned:8x8x8+sym",
                                        "turned:16x16x16+sym"):
                a.plot(100 * res.eps_a, res.q / 1e3, lw=0.9, label=name)
        a.set(xlabel="axial strain (%)", ylabel="q (kPa)", title=f"loading along {axis}")
        a.legend(fontsize=8)
    for a in ax.flat:
        a.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    print(f"wrote {path}")


def _plot_steps(srows, scurves, chosen, path: Path) -> None:
    fig, ax = plt.subplots(1, 2, figsize=(12, 4.5))
    for axis, mk in (("x1", "o"), ("x3", "s")):
        # the finest run (error 0 by construction) is left out
        sel = [r for r in srows if r["axis"] == axis and r["n_substeps"] == 1]
        # effective integration increment = d_eps / n_substeps
        ax[0].loglog([r["d_eps"] for r in sel], [100 * r["err_q"] for r in sel],
                     marker=mk, label=f"axis {axis}, 1 sub-step")
        sub = [r for r in srows if r["axis"] == axis and r["n_substeps"] > 1
               and r["err_q"] > 0.0]
        ax[0].loglog([r["d_eps"] / r["n_substeps"] for r in sub],
                     [100 * r["err_q"] for r in sub], mk, mfc="none",
                     label=f"axis {axis}, 1e-4 with sub-steps (plotted at 1e-4/nsub)")
    ax[0].axhline(100 * TARGET_ERR_Q, color="k", lw=0.8)
    ax[0].set(xlabel="axial strain increment (per sub-step)",
              ylabel="max |q - q(finest)| / peak (%)",
              title=chosen)
    ax[0].legend()
    for (d, ns, axis), res in scurves.items():
        if axis == "x1":
            ax[1].plot(100 * res.eps_a, res.q_over_p, lw=0.9, label=f"{d:.0e} x{ns}")
    ax[1].set(xlabel="axial strain (%)", ylabel="q/p", title="axis x1")
    ax[1].legend(fontsize=8)
    for a in ax:
        a.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    print(f"wrote {path}")


if __name__ == "__main__":
    raise SystemExit(main())
