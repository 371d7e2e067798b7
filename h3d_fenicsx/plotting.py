"""The one plot of a triaxial-type response, for the drivers and the FE runs (matplotlib).

Panels: q, volumetric strain, q/p and the void ratio against the axial strain; the
stress path q-p; e against log p. Signs as in the laboratory (compression positive);
strains in %, stresses in kPa.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np


def plot_triaxial(path, curves: Sequence[Mapping[str, np.ndarray]],
                  labels: Sequence[str] | None = None, title: str | None = None) -> Path:
    """Save the six panels of one or more curves as a PNG.

    Args:
        path: The PNG to write (folders are created).
        curves: One mapping per curve with ``eps_a``, ``q`` (Pa), ``p`` (Pa), ``eps_v``
            (fractions, contraction positive) and optionally ``e`` (void ratio; its
            panels stay empty without it).
        labels: Legend entries, one per curve (default: none).
        title: Figure title.

    Returns:
        The path written.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(2, 3, figsize=(13, 7.5))
    labels = list(labels) if labels is not None else [None] * len(curves)
    for c, lab in zip(curves, labels, strict=True):
        ea = 100.0 * np.asarray(c["eps_a"])
        q, p = np.asarray(c["q"]), np.asarray(c["p"])
        with np.errstate(divide="ignore", invalid="ignore"):
            qp = np.where(p != 0.0, q / np.where(p != 0.0, p, 1.0), np.nan)
        ax[0, 0].plot(ea, q / 1e3, label=lab)
        ax[0, 1].plot(ea, 100.0 * np.asarray(c["eps_v"]), label=lab)
        ax[0, 2].plot(ea, qp, label=lab)
        ax[1, 0].plot(p / 1e3, q / 1e3, label=lab)
        e = c.get("e")
        if e is not None and np.any(np.isfinite(e)):
            ax[1, 1].plot(ea, e, label=lab)
            ax[1, 2].semilogx(p / 1e3, e, label=lab)
    ax[0, 0].set(xlabel="axial strain (%)", ylabel="q (kPa)")
    ax[0, 1].set(xlabel="axial strain (%)", ylabel="volumetric strain (%) [contraction +]")
    ax[0, 1].invert_yaxis()  # contraction down, dilation up, as usual in soil mechanics
    ax[0, 2].set(xlabel="axial strain (%)", ylabel="q/p")
    ax[1, 0].set(xlabel="p (kPa)", ylabel="q (kPa)")
    ax[1, 1].set(xlabel="axial strain (%)", ylabel="void ratio e")
    ax[1, 2].set(xlabel="p (kPa)", ylabel="void ratio e")
    if any(lab is not None for lab in labels):
        ax[0, 0].legend(fontsize=8)
    return _finish(fig, ax.flat, path, title)


def plot_cycles(path, eps_a: np.ndarray, q: np.ndarray, p: np.ndarray, eps_v: np.ndarray,
                cycle: np.ndarray, drained: bool, title: str | None = None) -> Path:
    """Save the panels of a cyclic test: q-eps_a loops, the q-p path, and (undrained)
    the mean stress or (drained) the volumetric strain at the end of each cycle.

    Args:
        path: The PNG to write.
        eps_a, q, p, eps_v: Per row (fractions, Pa, compression positive).
        cycle: Cycle number of each row (0 before the first cycle).
        drained: Which accumulation to show.
        title: Figure title.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(1, 3, figsize=(15, 4.5))
    ax[0].plot(100 * eps_a, q / 1e3, lw=0.8)
    ax[0].set(xlabel="axial strain (%)", ylabel="q (kPa)", title="q - axial strain")
    ax[1].plot(p / 1e3, q / 1e3, lw=0.8)
    ax[1].set(xlabel="p (kPa)", ylabel="q (kPa)", title="stress path")
    numbers = [c for c in np.unique(cycle) if c > 0]
    last = [int(np.flatnonzero(cycle == c)[-1]) for c in numbers]
    if drained:
        ax[2].plot(numbers, 100 * eps_v[last], "o-")
        ax[2].set(ylabel="volumetric strain (%) [contraction +]")
    else:
        ax[2].plot(numbers, p[last] / 1e3, "o-")
        ax[2].set(ylabel="p (kPa)")
    ax[2].set(xlabel="cycle", title="at the end of each cycle")
    return _finish(fig, ax, path, title)


def _finish(fig, axes, path: Path, title: str | None) -> Path:
    """Grid, title, save (PNG, 110 dpi) and close."""
    import matplotlib.pyplot as plt

    for a in axes:
        a.grid(True, alpha=0.3)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_cell_fields(path, polygons: np.ndarray, fields: Mapping[str, np.ndarray],
                     labels: Mapping[str, str] | None = None, title: str | None = None,
                     lines: Sequence[np.ndarray] = ()) -> Path:
    """Save side-by-side maps of cell fields of a 2D mesh as a PNG.

    Args:
        path: The PNG file.
        polygons: ``[n_cells, n_vertices, 2]`` cell vertices (m; plotted in mm).
        fields: ``name -> [n_cells]`` values, one panel each, in this order.
        labels: Colour-bar labels by name (default the name).
        title: Figure title.
        lines: Polylines ``[n, 2]`` (m) drawn over every panel (e.g. a band's centre line).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import PolyCollection

    mm = 1e3 * np.asarray(polygons)
    lo, hi = mm.reshape(-1, 2).min(axis=0), mm.reshape(-1, 2).max(axis=0)
    aspect = (hi[1] - lo[1]) / max(hi[0] - lo[0], 1e-12)
    n = len(fields)
    fig, axes = plt.subplots(1, n, figsize=(2.6 * n + 0.6, min(2.6 * aspect + 1.0, 9.0)),
                             squeeze=False)
    for ax, (name, values) in zip(axes[0], fields.items(), strict=True):
        # no antialiasing: with it, the seams between cells show as a light hatch
        pc = PolyCollection(mm, array=np.asarray(values), cmap="viridis", edgecolors="face",
                            linewidths=0.3, antialiaseds=False)
        ax.add_collection(pc)
        for line in lines:
            ax.plot(1e3 * line[:, 0], 1e3 * line[:, 1], "w--", lw=0.8)
        ax.set(xlim=(lo[0], hi[0]), ylim=(lo[1], hi[1]), aspect="equal", xlabel="x1 (mm)")
        ax.set_title((labels or {}).get(name, name), fontsize=9)
        fig.colorbar(pc, ax=ax, shrink=0.8)
    axes[0][0].set_ylabel("x2 (mm)")
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)
