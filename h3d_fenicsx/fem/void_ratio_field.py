"""Initial void ratio as a field: functions of the coordinates.

A field is any callable ``e0(x)`` of the physical coordinates ``x`` (``[n, 3]``, m; z = 0
in plane strain) returning ``[n]`` void ratios. Because it is a function of the
coordinates only, a field is the same on every mesh and for any number of MPI ranks;
the FE evaluates it at its quadrature points
(:meth:`h3d_fenicsx.fem.operator.MaterialOperator.point_coordinates`). Material zones
given by the cell tags of a mesh are the one exception (they belong to the mesh):
:func:`h3d_fenicsx.fem.initial_state.zone_field`.

Provided fields: :class:`Uniform`, :class:`Disc` (a looser or denser zone, the
imperfection of the biaxial test) and :class:`GaussianRandomField` (seeded, mean,
standard deviation, correlation length). Values outside the law's e0 domain are an
error naming the point and the value (:func:`check_values`), never clipped.

Imports only numpy.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np


@dataclasses.dataclass(frozen=True)
class Uniform:
    """The same e0 everywhere."""

    e0: float

    def __call__(self, x: np.ndarray) -> np.ndarray:
        return np.full(np.shape(x)[0], float(self.e0))


@dataclasses.dataclass(frozen=True)
class Disc:
    """``inside`` within ``radius`` of ``centre`` (a disc in 2D, a ball in 3D), else
    ``outside``. Coordinates in m."""

    centre: tuple[float, ...]
    radius: float
    inside: float
    outside: float

    def __call__(self, x: np.ndarray) -> np.ndarray:
        c = np.zeros(3)
        c[: len(self.centre)] = self.centre
        r = np.linalg.norm(np.asarray(x, float)[:, :3] - c, axis=1)
        return np.where(r <= self.radius, float(self.inside), float(self.outside))


@dataclasses.dataclass(frozen=True)
class GaussianRandomField:
    """A stationary Gaussian random field with the covariance
    ``std^2 exp(-|r|^2 / (2 length^2))``, defined at every point of space.

    Spectral (random Fourier) representation with ``modes`` terms,
    ``e0(x) = mean + std sqrt(2 / M) sum_m cos(k_m . x + phi_m)``, the wave vectors
    ``k_m`` drawn from the normal law of covariance ``I / length^2`` (the spectral
    density of that covariance) and the phases uniformly in [0, 2 pi), from the seed:
    the field is a fixed function of the coordinates, the same on every mesh and
    rank. Its one-point law is Gaussian to O(1/M) (a sum of M independent terms).

    Attributes:
        mean, std: Mean and standard deviation of e0.
        length: Correlation length (m): the correlation is exp(-1/2) at that distance.
        seed: Seed of numpy's default generator.
        modes: Number of Fourier modes.
    """

    mean: float
    std: float
    length: float
    seed: int = 0
    modes: int = 1024

    def __post_init__(self):
        for name, ok in (("mean", math.isfinite(self.mean)),
                         ("std", math.isfinite(self.std) and self.std >= 0),
                         ("length", math.isfinite(self.length) and self.length > 0),
                         ("modes", isinstance(self.modes, int) and self.modes >= 1)):
            if not ok:
                raise ValueError(f"random field {name} = {getattr(self, name)!r} is not "
                                 "allowed: mean finite, std >= 0, length > 0 (m), modes >= 1")

    def _modes(self):
        rng = np.random.default_rng(self.seed)
        k = rng.standard_normal((self.modes, 3)) / self.length
        phi = rng.uniform(0.0, 2.0 * math.pi, self.modes)
        return k, phi

    def __call__(self, x: np.ndarray) -> np.ndarray:
        k, phi = self._modes()
        x = np.asarray(x, float)[:, :3]
        out = np.empty(x.shape[0])
        for i in range(0, x.shape[0], 4096):  # chunks: memory O(4096 modes)
            arg = x[i:i + 4096] @ k.T + phi
            out[i:i + 4096] = np.cos(arg).sum(axis=1)
        return self.mean + self.std * math.sqrt(2.0 / self.modes) * out


def check_values(values: np.ndarray, points: np.ndarray, low: float, high: float,
                 what: str = "e0") -> None:
    """Raise ValueError naming the first point whose value is outside [low, high] (or not
    finite): its coordinates (mm) and the value."""
    values = np.asarray(values, float)
    bad = ~np.isfinite(values) | (values < low) | (values > high)
    if np.any(bad):
        i = int(np.flatnonzero(bad)[0])
        where = ", ".join(f"{1e3 * c:.3g}" for c in np.asarray(points)[i])
        raise ValueError(f"{what} = {float(values[i])!r} at the point ({where}) mm is not "
                         f"allowed: it must be in [{low:.5f}, {high:.5f}] (eq. 20); "
                         f"{int(bad.sum())} point(s) are outside")


def parse_field(text: str, default_e0: float, unit: float = 1e-3):
    """A field from a command-line text (lengths in ``unit`` m, default mm).

    ``uniform`` (the parameters' e0); ``uniform:E0``; ``disc:X,Y,R,E0`` (a zone of
    ``E0`` in the disc, ``default_e0`` outside); ``random:MEAN,STD,LENGTH[,SEED]``.

    Raises:
        ValueError: a malformed text, naming it and the accepted forms.
    """
    forms = "'uniform', 'uniform:E0', 'disc:X,Y,R,E0' or 'random:MEAN,STD,LENGTH[,SEED]'"
    kind, _, rest = text.strip().partition(":")
    try:
        nums = [float(v) for v in rest.split(",")] if rest else []
        if kind == "uniform" and len(nums) <= 1:
            return Uniform(nums[0] if nums else default_e0)
        if kind == "disc" and len(nums) == 4 and nums[2] > 0:
            x, y, r, e = nums
            return Disc((x * unit, y * unit), r * unit, e, default_e0)
        if kind == "random" and len(nums) in (3, 4):
            seed = int(nums[3]) if len(nums) == 4 else 0
            return GaussianRandomField(nums[0], nums[1], nums[2] * unit, seed)
    except ValueError as exc:
        if "random field" in str(exc):
            raise
    raise ValueError(f"e0 field = {text!r} is not allowed: give {forms} (lengths in mm)")
