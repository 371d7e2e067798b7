"""The narrow, batched material interface every constitutive law implements.

A material is an object that updates ``n`` quadrature points at once from flat
float64 arrays. It knows nothing of DOLFINx: the finite element operator
(:mod:`h3d_fenicsx.fem.operator`) and the material-point drivers
(:mod:`h3d_fenicsx.point.driver`) call the same methods, so a law can be tested on
its own and the FE solve can be compared with a material-point run step for
step.

Conventions (the FE side):

* Tension positive.
* Mandel notation for symmetric tensors, order
  ``(xx, yy, zz, sqrt2*yz, sqrt2*xz, sqrt2*xy)``; with it the tangent is a plain
  6x6 matrix and ``sigma : deps = stress @ deps``.
* Strain is small strain; the strain of a step is the increment ``deps`` over
  the whole step (the total strain is the sum of the step increments).

The interface (all arrays C-contiguous float64):

``update(deps[n,6], state0[n,m], stress[n,6], tangent[n,6,6] | None, state1[n,m])``
    ``state0`` is the committed state at the start of the step and is never
    written. Writes the stress at the end of the step, its derivative with
    respect to ``deps`` (skipped when ``tangent`` is ``None``) and the trial
    state at the end of the step into ``state1``.

``state_size``
    ``m``, the number of doubles of state per point.

``initial_state(n)``
    The unloaded state, shape ``(n, m)``. Preloading (e.g. isotropic
    compression) is done by running ``update``.

``quantity_names`` / ``quantities(state)``
    Named per-point scalars read from a state, for output (void ratio,
    buckled fraction, ...): a dict ``name -> array[n]``.

``stress_of(state)``
    The stress (Mandel, tension positive) carried by a committed state.

Discontinuous events (buckling of meso-structures in the 3D-H law) are handled
by an event loop driven by the caller: ``update`` keeps the set of
event-affected sub-structures of ``state0`` frozen and only *flags* the ones
that would change; after a converged step the caller commits the state, then
calls ``commit_events(state)`` (deterministic, in place) and re-equilibrates at
the same load, until ``pending_events`` returns zero. Laws without events keep
the defaults below (no events ever).
"""

from __future__ import annotations

import numpy as np

#: Mandel weights of the six components: off-diagonal components carry sqrt(2).
MANDEL_WEIGHTS = np.array([1.0, 1.0, 1.0, np.sqrt(2.0), np.sqrt(2.0), np.sqrt(2.0)])

#: Index pairs (i, j) of the Mandel components, in order.
MANDEL_INDICES = ((0, 0), (1, 1), (2, 2), (1, 2), (0, 2), (0, 1))


def mandel_from_tensor(t: np.ndarray) -> np.ndarray:
    """Mandel vector(s) ``[..., 6]`` of symmetric tensor(s) ``[..., 3, 3]``."""
    t = np.asarray(t, dtype=np.float64)
    out = np.empty(t.shape[:-2] + (6,))
    for k, (i, j) in enumerate(MANDEL_INDICES):
        out[..., k] = MANDEL_WEIGHTS[k] * t[..., i, j]
    return out


def tensor_from_mandel(v: np.ndarray) -> np.ndarray:
    """Symmetric tensor(s) ``[..., 3, 3]`` of Mandel vector(s) ``[..., 6]``."""
    v = np.asarray(v, dtype=np.float64)
    out = np.empty(v.shape[:-1] + (3, 3))
    for k, (i, j) in enumerate(MANDEL_INDICES):
        out[..., i, j] = out[..., j, i] = v[..., k] / MANDEL_WEIGHTS[k]
    return out


class Material:
    """Base class of the batched material interface (see the module docstring).

    Subclasses set :attr:`state_size` and implement :meth:`initial_state`,
    :meth:`update` and :meth:`stress_of`; the event hooks default to a law
    without events.
    """

    #: Number of doubles of state per point.
    state_size: int = 0
    #: Names the meaning of the state's doubles; a checkpoint made with another layout
    #: is refused (change it whenever the layout changes).
    state_layout: str = "material-v1"
    #: Names accepted by :meth:`quantities`.
    quantity_names: tuple[str, ...] = ()
    #: Sub-steps per step, fixed by the caller for a whole step (laws that
    #: integrate explicitly divide ``deps`` into this many equal parts).
    n_substeps: int = 1

    def initial_state(self, n: int) -> np.ndarray:
        """The unloaded state of ``n`` points, shape ``(n, state_size)``."""
        raise NotImplementedError

    def update(
        self,
        deps: np.ndarray,
        state0: np.ndarray,
        stress: np.ndarray,
        tangent: np.ndarray | None,
        state1: np.ndarray,
    ) -> None:
        """Integrate one step; see the module docstring for the contract."""
        raise NotImplementedError

    def stress_of(self, state: np.ndarray) -> np.ndarray:
        """Stress ``[n, 6]`` (Mandel, tension positive) of a committed state."""
        raise NotImplementedError

    def quantities(self, state: np.ndarray) -> dict[str, np.ndarray]:
        """Named per-point output quantities of ``state`` (``name -> [n]``)."""
        return {}

    def pending_events(self, state: np.ndarray) -> np.ndarray:
        """Number of flagged, not yet committed events per point (int64 ``[n]``)."""
        return np.zeros(state.shape[0], dtype=np.int64)

    def commit_events(self, state: np.ndarray) -> int:
        """Commit the flagged events of ``state`` in place; return how many."""
        return 0

    #: Whether :meth:`commit_renewal` can change the state (a law with renewal).
    renews: bool = False

    def commit_renewal(self, state: np.ndarray) -> int:
        """Once per committed load step, after its events: regain what the law regains
        (in place); return the number of points changed (then re-equilibrated)."""
        return 0

    def canonical_state(self, state: np.ndarray) -> np.ndarray:
        """A copy of ``state`` in which what the law never reads is set to zero, so that
        two states of the same material state are equal bit for bit (comparisons of
        runs, checkpoints). The base class reads everything: a plain copy."""
        return np.array(state, dtype=np.float64, copy=True)

    def describe(self) -> dict:
        """Parameters of the law as a plain dict (written with the results)."""
        return {"material": type(self).__name__}


def check_update_arrays(material: Material, deps, state0, stress, tangent, state1) -> int:
    """Validate shapes/dtypes of the ``update`` arrays; return ``n``.

    Called by the Python wrappers before entering a Numba kernel, where a
    wrong shape would otherwise read or write out of bounds.
    """
    n = deps.shape[0]
    m = material.state_size
    expected = {
        "deps": (deps, (n, 6)),
        "state0": (state0, (n, m)),
        "stress": (stress, (n, 6)),
        "state1": (state1, (n, m)),
    }
    if tangent is not None:
        expected["tangent"] = (tangent, (n, 6, 6))
    for name, (a, shape) in expected.items():
        if not isinstance(a, np.ndarray) or a.dtype != np.float64:
            raise TypeError(f"{name} must be a float64 numpy array, got {type(a).__name__}")
        if a.shape != shape:
            raise ValueError(f"{name} has shape {a.shape}, expected {shape}")
        if not a.flags.c_contiguous:
            raise ValueError(f"{name} must be C-contiguous")
    return n
