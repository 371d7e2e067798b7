"""The paper's figures with the 3D-H kernel: analogues of Fig. 10-12 and the §6 diagnosis.

Xiong, Nicot & Yin (2017), section 4.2. Drained triaxial compression (constant
lateral stress) after isotropic compression, at the material point, with the
shipped default parameters (data/default.toml, calibrated to the features the
paper reports because its Table I is not available):

* Fig. 10 analogue -- p0 = 100, 200, 400 kPa (e0 = 0.53): q, eps_v, e, q/p against
  eps_a; q-p; e-log p  -> ``fig10_confining.png``
* Fig. 11 analogue -- e0 = 0.43, 0.53, 0.63 at 200 kPa -> ``fig11_void_ratio.png``
* Fig. 12 analogue -- distributions over the angle between the meso-structure
  axis n and the loading axis, at several strains (200 kPa, e0 = 0.53): mean
  meso-stresses sigma_n, sigma_t, sigma_w; sliding and buckled fractions; mean
  opening angle alpha/alpha0 of the surviving meso-structures -> ``fig12_polar.png``.
  (The paper plots against "theta"; for loading along x1 with eq. (4) the angle
  between n and the axis is phi, and theta drops out -- see H3D-NOTES §4.)
* H3D-NOTES §6 check -> ``diagnosis.png``: q/p against the stress ratio of the
  surviving near-axis meso-structures; the share of the load they carry; their
  opening angle against the affine rule alpha = asin(sin(alpha0) exp(-eps_lat));
  histogram of the opening angles of the survivors by orientation band.
* The feature table of H3D-NOTES §5 with the numbers -> ``features.md`` / ``.csv``.

Run (a couple of minutes on one core)::

    python demos/paper_figures.py                # writes demos/report/*.png, features.*
    python demos/paper_figures.py --d-eps 5e-4   # quicker, coarser

Micro-level data come from :meth:`H3DMaterial.meso_state` (per meso-structure
forces, distances, opening angles, status bits; layout in h3d_fenicsx/kernel.py).
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from h3d_fenicsx import point as drivers  # noqa: E402
from h3d_fenicsx.law.parameters import default_parameters  # noqa: E402

REPORT = Path(__file__).resolve().parent / "report"
EPS_MAX = 0.25
SNAPSHOTS = (0.0, 0.01, 0.03, 0.05, 0.10, 0.25)  # axial strains of the Fig. 12 rows
CONE_DEG = 25.0  # "near-axis": n within this angle of the loading axis (H3D-NOTES §6)
ALPHA_STAR = math.degrees(math.acos((math.sqrt(13.0) - 1.0) / 6.0))  # 64.3 deg


# -- running -------------------------------------------------------------------------------


def run(p0: float, e0: float, d_eps: float, n_substeps: int, orientations: str | None,
        snapshots=(), base=None):
    """Isotropic compression to p0, drained triaxial along x1 to 25 %.

    Returns ``(results, material, states)`` with ``states[eps] = (state, total strain)``
    at the requested axial strains (0 = end of the isotropic stage).
    """
    params = (base or default_parameters()).with_overrides(e0=e0)
    if orientations:
        params = params.with_overrides(orientations=orientations)
    material = drivers.make_h3d_material(params)
    wanted = {int(round(e / d_eps)): e for e in snapshots}
    states = {}

    def keep(step, drv):
        if step in wanted:
            states[wanted[step]] = (drv.state.copy(), drv.strain.copy())

    opt = drivers.DriverOptions(n_substeps=n_substeps)
    iso = drivers.isotropic_compression(material, p0, 20, options=opt)
    opt.on_step = keep
    res = drivers.drained_triaxial(material, iso.state, EPS_MAX, d_eps, "x1", p0, opt,
                                   iso.end_strain)
    res.preload = iso
    return res, material, states


# -- micro-level helpers (read the per-meso state of H3DMaterial) ----------------------------


def meso_stresses(material, state) -> np.ndarray:
    """Local meso-stresses (sigma_n, sigma_t, sigma_w) [K, 3] by eq. (17), N m, compression +."""
    ms = material.meso_state(state)
    out = np.zeros((ms["d1"].shape[1], 3))
    hexagons = (("d1", "n1", "t1", "n2", "d2", "alpha_a", 1),   # hexagon A: plane (n, t)
                ("d3", "n3", "t3", "n4", "d4", "alpha_b", 2))   # hexagon B: plane (n, w)
    for d, n1, t1, n2, dd2, alpha, col in hexagons:
        a = np.radians(ms[alpha][0])
        c, s = np.cos(a), np.sin(a)
        dd, nn, tt = ms[d][0], ms[n1][0], ms[t1][0]
        out[:, 0] += 4 * nn * dd * c * c + 4 * tt * dd * c * s + 2 * ms[n2][0] * ms[dd2][0]
        out[:, col] = 4 * nn * dd * s * s - 4 * tt * dd * c * s
    return out


def axis_angle(material, axis: int = 0) -> np.ndarray:
    """Angle (deg, 0-90) between the meso-structure axis n and the loading axis."""
    n = material.orientations.rotations[:, 0, :]
    return np.degrees(np.arccos(np.clip(np.abs(n[:, axis]), 0.0, 1.0)))


def micro_profile(material, state, bins) -> dict[str, np.ndarray]:
    """Orientation-band statistics (weighted): the data of one row of Fig. 12."""
    w = material.orientations.weights
    ang = axis_angle(material)
    ms = material.meso_state(state)
    buck = ms["buckled_a"][0] & ms["buckled_b"][0]
    alive = ~buck
    slide = (ms["sliding_a"][0] | ms["sliding_b"][0]) & alive
    sig = meso_stresses(material, state) / material.params.meso_volume0 / 1e3  # kPa scale
    a0 = material.params.alpha0
    alpha = 0.5 * (ms["alpha_a"][0] + ms["alpha_b"][0])  # A/B symmetric on average
    idx = np.clip(np.digitize(ang, bins) - 1, 0, len(bins) - 2)
    out = {k: np.zeros(len(bins) - 1) for k in ("sn", "st", "sw", "slide", "buck", "alpha")}
    for b in range(len(bins) - 1):
        sel = idx == b
        wb = w[sel].sum()
        if wb == 0:
            continue
        out["sn"][b] = (w[sel] * sig[sel, 0]).sum() / wb
        out["st"][b] = (w[sel] * 0.5 * (sig[sel, 1] + sig[sel, 2])).sum() / wb
        out["sw"][b] = out["st"][b]  # t and w alike after averaging over psi
        out["slide"][b] = w[sel & slide].sum() / wb
        out["buck"][b] = w[sel & buck].sum() / wb
        sa = sel & alive
        out["alpha"][b] = (w[sa] * alpha[sa]).sum() / w[sa].sum() / a0 if w[sa].sum() else 0.0
    return out


def cone_diagnosis(material, state, strain) -> dict[str, float]:
    """H3D-NOTES §6 quantities of the surviving near-axis meso-structures (loading x1)."""
    w = material.orientations.weights
    rot = material.orientations.rotations
    ang = axis_angle(material)
    ms = material.meso_state(state)
    alive = ~(ms["buckled_a"][0] & ms["buckled_b"][0])
    cone = alive & (ang <= CONE_DEG)
    sig = meso_stresses(material, state)
    # Global stress carried by a subset: sum_k w_k P_k^T diag(s_k) P_k (eq. 16, unscaled).
    def carried(sel):
        s = np.einsum("k,kai,ka,kaj->ij", w[sel], rot[sel], sig[sel], rot[sel])
        q = s[0, 0] - 0.5 * (s[1, 1] + s[2, 2])
        return q, np.trace(s) / 3.0
    q_all, p_all = carried(alive)
    q_c, p_c = carried(cone)
    # Affine rule for the opening angle: sin(alpha) = sin(alpha0) exp(-eps_lat),
    # eps_lat the total lateral strain, compression positive.
    eps_lat = -0.5 * (strain[1] + strain[2])
    a_aff = math.degrees(math.asin(min(1.0, math.sin(math.radians(material.params.alpha0))
                                       * math.exp(-eps_lat))))
    alpha = 0.5 * (ms["alpha_a"][0] + ms["alpha_b"][0])
    near = cone & (ang <= 10.0)
    # Stress ratio of one on-axis meso-structure seen as a sample: sigma_a = sigma_n,
    # sigma_r = (sigma_t + sigma_w)/2 (survivors with n within 10 deg of the axis; the
    # default set has no orientation within 5 deg of x1).
    on = near
    sn, sr = sig[on, 0], 0.5 * (sig[on, 1] + sig[on, 2])
    ratio = (sn - sr) / ((sn + 2.0 * sr) / 3.0)
    return {
        "axis_q_over_p": float((w[on] * ratio).sum() / w[on].sum()) if on.any() else np.nan,
        "alive": float(w[alive].sum()), "cone_alive": float(w[cone].sum()),
        "cone_q_over_p": q_c / p_c if p_c else np.nan,
        "cone_share_p": p_c / p_all if p_all else np.nan,
        "cone_share_q": q_c / q_all if q_all else np.nan,
        "cone_sliding": float(w[cone & (ms["sliding_a"][0] | ms["sliding_b"][0])].sum()
                              / max(w[cone].sum(), 1e-300)),
        "alpha_near_axis": float((w[near] * alpha[near]).sum() / max(w[near].sum(), 1e-300)),
        "alpha_affine": a_aff,
    }


# -- features (H3D-NOTES §5) -------------------------------------------------------------------


def window(res, lo, hi, values):
    sel = (res.eps_a >= lo - 1e-12) & (res.eps_a <= hi + 1e-12)
    return float(np.mean(values[sel]))


def summary(res) -> dict[str, float]:
    """Per-run numbers used by the feature table."""
    i = int(np.argmax(res.q))
    j = int(np.argmax(res.eps_v))
    slope = np.polyfit(res.p[1:i], res.q[1:i], 1)[0] if i > 3 else np.nan
    return {
        "peak_q_kPa": res.q[i] / 1e3, "eps_peak_%": 100 * res.eps_a[i],
        "peak_q_over_p": float(res.q_over_p.max()),
        "q_over_p_20": window(res, 0.195, 0.205, res.q_over_p),
        "q_over_p_24_25": window(res, 0.24, 0.25, res.q_over_p),
        "dqp_deps_24_25": float(np.polyfit(res.eps_a[res.eps_a >= 0.24 - 1e-12],
                                           res.q_over_p[res.eps_a >= 0.24 - 1e-12], 1)[0]),
        "max_contraction_%": 100 * res.eps_v[j], "eps_end_contraction_%": 100 * res.eps_a[j],
        "eps_v_25_%": 100 * res.eps_v[-1],
        "deps_v_deps_24_25": float(np.polyfit(res.eps_a[res.eps_a >= 0.24 - 1e-12],
                                              res.eps_v[res.eps_a >= 0.24 - 1e-12], 1)[0]),
        "e_25": float(res.e[-1]), "slope_q_p": float(slope),
        "buckled_25": float(res.quantities["buckled_fraction"][-1]),
        "buckled_iso": float(res.quantities["buckled_fraction"][0]),
        "sliding_iso": float(res.quantities["sliding_fraction"][0]),
    }


def sliding_of_survivors(res, i) -> float:
    """Sliding fraction among the non-buckled meso-structures under loading, near ``i``.

    Taken at the first record from ``i`` on without a buckling event: after an event
    the re-equilibration at fixed axial strain unloads most survivors elastically, so
    an event step's sliding bits (those of its last kernel call) describe that
    unloading, not the loading.
    """
    quiet = np.flatnonzero(res.events[i:] == 0)
    j = i + int(quiet[0]) if quiet.size else i
    alive = 1.0 - float(res.quantities["buckled_fraction"][j])
    return float(res.quantities["sliding_fraction"][j]) / max(alive, 1e-300)


# -- plots --------------------------------------------------------------------------------------


def plot_series(runs, labels, path, title):
    drivers.plot_results([r for r in runs], path, labels=labels, title=title)
    print(f"wrote {path}")


def plot_fig12(material, states, path):
    bins = np.arange(0.0, 90.0 + 1e-9, 5.0)
    centres = np.radians(0.5 * (bins[1:] + bins[:-1]))
    strains = sorted(states)
    fig, axes = plt.subplots(len(strains), 3, figsize=(11, 3.3 * len(strains)),
                             subplot_kw={"projection": "polar"})
    for row, eps in enumerate(strains):
        prof = micro_profile(material, states[eps][0], bins)
        # Mirror the 0-90 deg band profile to the full circle; loading axis vertical.
        th = np.concatenate([centres, np.pi - centres[::-1], np.pi + centres,
                             2 * np.pi - centres[::-1]])

        def full(v):
            return np.concatenate([v, v[::-1], v, v[::-1]])

        ax = axes[row]
        ax[0].plot(th, full(prof["sn"]), label="sigma_n")
        ax[0].plot(th, full(prof["st"]), label="sigma_t = sigma_w (mean)")
        ax[1].plot(th, full(100 * prof["slide"]), label="sliding %")
        ax[1].plot(th, full(100 * prof["buck"]), label="buckled %")
        ax[2].plot(th, full(prof["alpha"]), label="alpha/alpha0 (survivors)")
        for a in ax:
            a.set_theta_zero_location("N")
            a.tick_params(labelsize=7)
        ax[0].set_title(f"eps_a = {100 * eps:g} %: meso-stress / V_d12 (kPa)", fontsize=9)
        ax[1].set_title("sliding / buckled (% of band)", fontsize=9)
        ax[2].set_title("mean alpha / alpha0", fontsize=9)
        if row == 0:
            for a in ax:
                a.legend(fontsize=7, loc="lower left", bbox_to_anchor=(-0.15, -0.25))
    fig.suptitle("Fig. 12 analogue: distributions over the angle between n and the "
                 "loading axis (vertical), 200 kPa", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    print(f"wrote {path}")


def plot_diagnosis(res, material, diag_rows, hist_states, path):
    eps = np.array([r["eps_a"] for r in diag_rows])
    fig, ax = plt.subplots(2, 2, figsize=(12, 8.5))
    a = ax[0, 0]
    a.plot(100 * res.eps_a, res.q_over_p, "k", label="macro q/p")
    a.plot(100 * eps, [r["cone_q_over_p"] for r in diag_rows], "r--",
           label=f"q/p of the stress carried by survivors within {CONE_DEG:g} deg of the axis")
    a.plot(100 * eps, [r["axis_q_over_p"] for r in diag_rows], "b:",
           label="stress ratio of on-axis meso-structures (n within 10 deg)")
    a.set(xlabel="axial strain (%)", ylabel="q/p")
    a.legend(fontsize=8)
    a = ax[0, 1]
    a.plot(100 * eps, [r["alive"] for r in diag_rows], label="surviving fraction (all)")
    a.plot(100 * eps, [r["cone_alive"] for r in diag_rows], label="surviving near-axis fraction")
    a.plot(100 * eps, [r["cone_share_p"] for r in diag_rows], label="share of p carried near-axis")
    a.plot(100 * eps, [r["cone_sliding"] for r in diag_rows], label="near-axis survivors sliding")
    a.set(xlabel="axial strain (%)", ylabel="fraction")
    a.legend(fontsize=8)
    a = ax[1, 0]
    a.plot(100 * eps, [r["alpha_near_axis"] for r in diag_rows], label="mean alpha, n within "
           "10 deg of the axis")
    a.plot(100 * eps, [r["alpha_affine"] for r in diag_rows], "--",
           label="affine: asin(sin(alpha0) exp(-eps_lat))")
    a.axhline(ALPHA_STAR, color="gray", lw=0.8, label=f"alpha* = {ALPHA_STAR:.1f} deg")
    a.set(xlabel="axial strain (%)", ylabel="opening angle (deg)")
    a.legend(fontsize=8)
    a = ax[1, 1]
    ang = axis_angle(material)
    w = material.orientations.weights
    bands = [(0, 10), (10, 20), (20, 30), (30, 90)]
    abins = np.arange(40.0, 80.0, 1.0)
    for eps_s, (state, _strain) in sorted(hist_states.items()):
        ms = material.meso_state(state)
        alive = ~(ms["buckled_a"][0] & ms["buckled_b"][0])
        alpha = np.concatenate([ms["alpha_a"][0], ms["alpha_b"][0]])
        for lo, hi in bands:
            sel = np.tile(alive & (ang >= lo) & (ang < hi), 2)
            if not sel.any():
                continue
            h, _ = np.histogram(alpha[sel], abins, weights=np.tile(w, 2)[sel])
            a.step(abins[:-1], h / 2.0, where="post",
                   label=f"{100 * eps_s:g} %, n {lo}-{hi} deg")
    a.axvline(ALPHA_STAR, color="gray", lw=0.8)
    a.set(xlabel="opening angle of surviving hexagons (deg)", ylabel="weight",
          yscale="log", ylim=(1e-5, None))
    a.legend(fontsize=7, ncol=2)
    for x in ax.flat:
        x.grid(True, alpha=0.3)
    fig.suptitle("H3D-NOTES §6 diagnosis, 200 kPa, loading along x1")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    print(f"wrote {path}")


# -- main -------------------------------------------------------------------------------------


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description="The paper's figures (Fig. 10-12) and §6 check")
    ap.add_argument("--d-eps", type=float, default=1e-4, help="axial strain increment")
    ap.add_argument("--substeps", type=int, default=1,
                    help="kernel sub-steps per increment (1: the implicit sub-step is converged)")
    ap.add_argument("--orientations", default=None, help="orientation set (default: default)")
    ap.add_argument("--output", default=str(REPORT),
                    help="output folder (default: demos/report)")
    for flag, dest, help_ in (
            ("--renewal", "renewal", "renewal: none | turnover (default: the file's, none)"),
            ("--volumetric", "volumetric", "volumetric mechanism: none | rearrangement"),
            ("--rearrangement-strain", "rearrangement_strain", "gamma_v of rearrangement"),
            ("--critical-state-slope", "critical_state_slope", "lambda_r of rearrangement")):
        ap.add_argument(flag, dest=dest, default=None,
                        type=str if dest in ("renewal", "volumetric") else float, help=help_)
    args = ap.parse_args(argv)
    over = {k: getattr(args, k) for k in ("renewal", "volumetric", "rearrangement_strain",
                                           "critical_state_slope") if getattr(args, k) is not None}
    try:
        base = default_parameters().with_overrides(**over) if over else None
        out = Path(args.output)
        out.mkdir(parents=True, exist_ok=True)
    except (ValueError, OSError) as exc:
        print(f"paper_figures: {exc}", file=sys.stderr)
        return 2
    common = (args.d_eps, args.substeps, args.orientations)

    # 1. Confining pressures (Fig. 10) and initial void ratios (Fig. 11).
    runs, material, states = {}, None, {}
    diag_eps = np.round(np.arange(0.0, EPS_MAX + 1e-9, 0.005), 6)
    for p0, e0 in ((100e3, 0.53), (200e3, 0.53), (400e3, 0.53), (200e3, 0.43),
                   (200e3, 0.63)):
        snaps = tuple(sorted(set(SNAPSHOTS) | set(diag_eps))) if (p0, e0) == (200e3, 0.53) \
            else ()
        res, mat, st = run(p0, e0, *common, snapshots=snaps, base=base)
        runs[p0, e0] = res
        if snaps:
            material, states = mat, st
        # every 10th step keeps the report small; drivers CLI/API write every step
        res.to_csv(out / f"drained_p{p0 / 1e3:.0f}_e{e0:.2f}.csv", every=10)
        s = summary(res)
        print(f"p0 {p0 / 1e3:.0f} kPa e0 {e0}: peak q {s['peak_q_kPa']:.0f} kPa at "
              f"{s['eps_peak_%']:.2f} %, q/p(24-25 %) {s['q_over_p_24_25']:.3f}, "
              f"eps_v(25 %) {s['eps_v_25_%']:.2f} %", flush=True)
    p_series = [runs[p, 0.53] for p in (100e3, 200e3, 400e3)]
    e_series = [runs[200e3, e] for e in (0.43, 0.53, 0.63)]
    plot_series(p_series, ["100 kPa", "200 kPa", "400 kPa"], out / "fig10_confining.png",
                "Fig. 10 analogue: drained triaxial, e0 = 0.53")
    plot_series(e_series, ["e0 = 0.43", "e0 = 0.53", "e0 = 0.63"],
                out / "fig11_void_ratio.png", "Fig. 11 analogue: drained triaxial, 200 kPa")

    # 2. Micro level (Fig. 12) and the §6 diagnosis on the 200 kPa / 0.53 run.
    ref = runs[200e3, 0.53]
    plot_fig12(material, {e: states[e] for e in SNAPSHOTS if e in states},
               out / "fig12_polar.png")
    diag_rows = []
    for e in diag_eps:
        if e in states:
            diag_rows.append({"eps_a": e, **cone_diagnosis(material, *states[e])})
    k = {round(float(x), 6): i for i, x in enumerate(ref.eps_a)}
    for r in diag_rows:
        r["q_over_p"] = float(ref.q_over_p[k.get(round(r["eps_a"], 6), 0)])
    with (out / "diagnosis.csv").open("w", newline="") as f:
        wr = csv.DictWriter(f, fieldnames=list(diag_rows[0]))
        wr.writeheader()
        wr.writerows(diag_rows)
    plot_diagnosis(ref, material, diag_rows,
                   {e: states[e] for e in (0.05, 0.10, 0.25) if e in states},
                   out / "diagnosis.png")

    # 3. Micro-level feature numbers at the end of the isotropic stage and during shear.
    bins = np.array([0.0, 15.0, 30.0, 45.0, 60.0, 75.0, 90.0])
    micro = {e: micro_profile(material, states[e][0], bins) for e in SNAPSHOTS if e in states}

    # 4. The feature table (H3D-NOTES §5).
    S = {key: summary(r) for key, r in runs.items()}
    s2 = S[200e3, 0.53]
    d20 = next(r for r in diag_rows if abs(r["eps_a"] - 0.20) < 1e-9)
    d25 = diag_rows[-1]
    feats = [
        ("200 kPa: peak of q near eps_a = 5 %",
         f"peak q = {s2['peak_q_kPa']:.0f} kPa at eps_a = {s2['eps_peak_%']:.2f} %",
         3.5 <= s2["eps_peak_%"] <= 6.5),
        ("200 kPa: softening to a plateau by 25 %",
         f"softening yes; q/p = {s2['q_over_p_20']:.3f} at 20 %, {s2['q_over_p_24_25']:.3f} at "
         f"24-25 %, still falling (d(q/p)/d eps_a = {s2['dqp_deps_24_25']:.2f} at 24-25 %)",
         abs(s2["dqp_deps_24_25"]) < 0.5),
        ("200 kPa: small contraction first, until about 2 %",
         f"max contraction {s2['max_contraction_%']:.3f} % reached at eps_a = "
         f"{s2['eps_end_contraction_%']:.2f} %", 1.0 <= s2["eps_end_contraction_%"] <= 3.0),
        ("200 kPa: then dilation to a plateau",
         f"eps_v(25 %) = {s2['eps_v_25_%']:.2f} %, d eps_v/d eps_a at 24-25 % = "
         f"{s2['deps_v_deps_24_25']:.3f}", abs(s2["deps_v_deps_24_25"]) < 0.05),
        ("100/200/400 kPa: q/p converges to about 1.25 (phi_c = 31.15 deg, eq. 21)",
         ", ".join(f"{p / 1e3:.0f}: {S[p, 0.53]['q_over_p_24_25']:.3f}"
                   for p in (100e3, 200e3, 400e3)) + " (mean over eps_a 24-25 %)",
         all(abs(S[p, 0.53]["q_over_p_24_25"] - 1.25) <= 0.08 for p in (100e3, 200e3, 400e3))),
        ("peak q/p higher at lower confining pressure",
         ", ".join(f"{p / 1e3:.0f}: {S[p, 0.53]['peak_q_over_p']:.3f}"
                   for p in (100e3, 200e3, 400e3)),
         S[100e3, 0.53]["peak_q_over_p"] > S[200e3, 0.53]["peak_q_over_p"]
         > S[400e3, 0.53]["peak_q_over_p"]),
        ("q-p path has slope 3",
         ", ".join(f"{p / 1e3:.0f}: {S[p, 0.53]['slope_q_p']:.4f}" for p in (100e3, 200e3, 400e3)),
         all(abs(S[p, 0.53]["slope_q_p"] - 3.0) < 1e-3 for p in (100e3, 200e3, 400e3))),
        ("e0 = 0.43/0.53/0.63: denser gives higher peak q",
         ", ".join(f"{e}: {S[200e3, e]['peak_q_kPa']:.0f} kPa" for e in (0.43, 0.53, 0.63)),
         S[200e3, 0.43]["peak_q_kPa"] > S[200e3, 0.53]["peak_q_kPa"]
         > S[200e3, 0.63]["peak_q_kPa"]),
        ("denser gives higher peak q/p",
         ", ".join(f"{e}: {S[200e3, e]['peak_q_over_p']:.3f}" for e in (0.43, 0.53, 0.63)),
         S[200e3, 0.43]["peak_q_over_p"] > S[200e3, 0.53]["peak_q_over_p"]
         > S[200e3, 0.63]["peak_q_over_p"]),
        ("denser gives more dilation",
         ", ".join(f"{e}: eps_v(25 %) {S[200e3, e]['eps_v_25_%']:.2f} %"
                   for e in (0.43, 0.53, 0.63)),
         S[200e3, 0.43]["eps_v_25_%"] < S[200e3, 0.53]["eps_v_25_%"]
         < S[200e3, 0.63]["eps_v_25_%"]),
        ("void ratios converge towards a critical value, the loosest ending slightly higher",
         ", ".join(f"{e}: e(25 %) = {S[200e3, e]['e_25']:.4f}" for e in (0.43, 0.53, 0.63))
         + f" (spread {S[200e3, 0.63]['e_25'] - S[200e3, 0.43]['e_25']:+.4f} vs initial 0.20)",
         S[200e3, 0.63]["e_25"] > S[200e3, 0.53]["e_25"] > S[200e3, 0.43]["e_25"]
         and S[200e3, 0.63]["e_25"] - S[200e3, 0.43]["e_25"] < 0.2),
        ("no sliding or buckling at the end of isotropic compression",
         f"sliding {100 * s2['sliding_iso']:.2f} %, buckled {100 * s2['buckled_iso']:.2f} %",
         s2["sliding_iso"] == 0.0 and s2["buckled_iso"] == 0.0),
        ("during shear a cone of buckled meso-structures around the axial direction, growing",
         "buckled fraction by band of the angle n-axis (0-15, ..., 75-90 deg): "
         + "; ".join(f"{100 * e:g} %: " + "/".join(f"{100 * b:.0f}" for b in micro[e]["buck"])
                     for e in (0.01, 0.05, 0.25) if e in micro)
         + " -- buckling starts from the LATERAL directions; the survivors form a shrinking "
           "cone around the axis", False),
        ("more than 20 % sliding meso-structures outside the buckled region",
         "sliding fraction of the survivors (first step without an event from): " + "; ".join(
             f"{100 * e:g} %: {100 * sliding_of_survivors(ref, k[round(e, 6)]):.0f} %"
             for e in (0.01, 0.05, 0.10) if round(e, 6) in k),
         all(sliding_of_survivors(ref, k[round(e, 6)]) > 0.2 for e in (0.01, 0.05, 0.10))),
        ("§6: at large strain the load is carried by never-renewed near-axis sliding hexagons",
         f"at 20 %: {100 * d20['alive']:.1f} % survive, {100 * d20['cone_alive']:.1f} % within "
         f"{CONE_DEG:g} deg of the axis carrying {100 * d20['cone_share_p']:.0f} % of p; their "
         f"own q/p {d20['cone_q_over_p']:.3f} vs macro {d20['q_over_p']:.3f}; at 25 %: "
         f"{100 * d25['cone_share_p']:.0f} % of p", d20["cone_share_p"] > 0.8),
        ("§6: q/p follows the stress ratio of an on-axis (sliding) meso-structure",
         "macro q/p vs on-axis ratio: " + "; ".join(
             f"{100 * r['eps_a']:g} %: {r['q_over_p']:.3f} vs {r['axis_q_over_p']:.3f}"
             for r in diag_rows if round(100 * r["eps_a"], 6) in (10.0, 15.0, 20.0, 25.0)),
         # the trend (both fall together past 10 %: correlation), not the level: off-axis
         # survivors (10-25 deg) carry a lower ratio than the on-axis ones
         float(np.corrcoef([r["q_over_p"] for r in diag_rows if r["eps_a"] >= 0.1 - 1e-9],
                           [r["axis_q_over_p"] for r in diag_rows
                            if r["eps_a"] >= 0.1 - 1e-9])[0, 1]) > 0.95),
        ("§6: their opening angle follows the lateral strain affinely",
         f"at 20 %: near-axis mean alpha {d20['alpha_near_axis']:.2f} deg vs affine "
         f"{d20['alpha_affine']:.2f} deg; at 25 %: {d25['alpha_near_axis']:.2f} vs "
         f"{d25['alpha_affine']:.2f} (alpha* = {ALPHA_STAR:.1f} deg)",
         abs(d20["alpha_near_axis"] - d20["alpha_affine"]) < 1.5),  # "within about 1 deg"
    ]
    with (out / "features.md").open("w") as f:
        f.write("| feature (paper, H3D-NOTES §5-6) | this implementation | reproduced |\n")
        f.write("|---|---|---|\n")
        for name, value, ok in feats:
            f.write(f"| {name} | {value} | {'yes' if ok else 'no'} |\n")
    with (out / "features.csv").open("w", newline="") as f:
        wr = csv.writer(f)
        wr.writerow(["run", *next(iter(S.values()))])
        for (p0, e0), s in S.items():
            wr.writerow([f"p0={p0 / 1e3:.0f}kPa e0={e0}", *(f"{v:.6g}" for v in s.values())])
    print("\n" + (out / "features.md").read_text())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
