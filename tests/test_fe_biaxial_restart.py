"""Checkpoint and restart of the biaxial run (the mesh study continues
its long runs): a continued run equals the uninterrupted one, with the plain and the
mixed second-gradient formulation. Runs serially and under ``mpirun -n 2``.

Bit for bit on one rank, and with the plain formulation on two. The mixed formulation
on two ranks does not repeat itself bit for bit even without a restart: two fresh runs
differ by about 1e-14 relative from the second step on (measured: the platen force,
8.5e-15 at most), which we attribute to MUMPS' parallel factorisation of the saddle
point (delayed pivots, dynamically scheduled); there the comparison allows 1e-10.
"""

import numpy as np
import pytest
from conftest import require

dolfinx = require("dolfinx")
require("adios4dolfinx")

from h3d_fenicsx.fem import checkpoint as ckpt  # noqa: E402
from h3d_fenicsx.fem.biaxial import BiaxialSettings, run_biaxial  # noqa: E402
from h3d_fenicsx.fem.initial_state import preloaded_states  # noqa: E402
from h3d_fenicsx.fem.run_control import RunInterrupted  # noqa: E402
from h3d_fenicsx.law.h3d import H3DMaterial  # noqa: E402
from h3d_fenicsx.law.parameters import default_parameters  # noqa: E402

P0 = 200e3


def _material():
    return H3DMaterial(default_parameters().with_overrides(orientations="turned:8x8x8+sym",
                                                           substeps=1))


def _settings(D, **kw):
    # Growing increments and buckling events: the controller's state and the predictor
    # matter for the continuation.
    base = dict(nx=2, ny=4, D=D, final_axial_strain=0.025, axial_step=1e-3,
                max_axial_step=2e-3, step_growth=1.5, min_axial_step=1e-5)
    return BiaxialSettings(**(base | kw))


def _looser_centre(spec):
    """A looser disc at the centre: the specimen is not homogeneous."""
    e0 = spec.operator.material.params.e0

    def field(x):
        return e0 + 0.05 * ((x[:, 0] - 0.025) ** 2 + (x[:, 1] - 0.05) ** 2 <= 0.02 ** 2)

    return preloaded_states(spec.operator, field, P0, 20, axis="x2")


def _run(comm, settings, **kw):
    return run_biaxial(comm, settings, _material(), _looser_centre, **kw)


#: History columns that count (exactly equal in any case).
COUNTS = ("step", "newton_iterations", "attempts", "event_rounds", "events",
          "reequilibration_cuts")


def _assert_same(a: dict, b: dict, exact: bool) -> None:
    assert len(a["q"]) == len(b["q"]) > 5
    for key in a:
        if key in COUNTS or (exact and key != "wall_s"):
            np.testing.assert_array_equal(a[key], b[key], err_msg=key)
        elif key != "wall_s":  # stresses to 1e-10 of p0 (the shear stress is ~ 0)
            floor = P0 if key.startswith(("sigma", "tau", "q", "p")) else np.abs(a[key]).max()
            np.testing.assert_allclose(a[key], b[key], rtol=1e-10, atol=1e-10 * floor,
                                       err_msg=key)


@pytest.mark.parametrize("D", [0.0, 100.0])
def test_interrupted_and_restarted_biaxial_equals_the_uninterrupted_one(comm, shared_tmp, D):
    full, full_spec, _ = _run(comm, _settings(D))
    assert full["events"].sum() > 0 and len(set(full["d_eps_a"][1:])) > 1  # events, growth
    out = shared_tmp / "cut"
    with pytest.raises(RunInterrupted) as stop:
        _run(comm, _settings(D), checkpoints=out, interrupt_at_step=5)
    assert stop.value.step == 5 and stop.value.checkpoint == out / "checkpoint"
    assert len(stop.value.history["q"]) == 6  # rows 0..5
    cont, spec, _ = _run(comm, _settings(D), checkpoints=out, restart=out)
    exact = comm.size == 1 or D == 0
    _assert_same(full, cont, exact)
    # the end state itself, unknowns (all parts of a mixed one) and material state
    canonical = spec.operator.material.canonical_state  # dead fields: whatever a buffer held
    for x, y in [(spec.w.x.array, full_spec.w.x.array),
                 (canonical(spec.operator.state0), canonical(full_spec.operator.state0))]:
        if exact:
            np.testing.assert_array_equal(x, y)
        else:
            np.testing.assert_allclose(x, y, rtol=1e-8, atol=1e-8 * np.abs(y).max())


def test_biaxial_checkpoint_of_another_run_is_refused(comm, shared_tmp):
    out = shared_tmp / "run"
    with pytest.raises(RunInterrupted):
        _run(comm, _settings(100.0), checkpoints=out, interrupt_at_step=2)
    with pytest.raises(ckpt.CheckpointError, match=r"another settings \(D\): 100.0 in the "
                                                   r"checkpoint, 50.0 in this run"):
        _run(comm, _settings(50.0), restart=out)
    with pytest.raises(ckpt.CheckpointError, match="another initial"):
        run_biaxial(comm, _settings(100.0), _material(), _looser_centre, restart=out,
                    key_extra={"e0_field": "uniform:0.6"})
    with pytest.raises(ckpt.CheckpointError, match="holds no complete checkpoint"):
        _run(comm, _settings(100.0), restart=shared_tmp)
    # a larger final strain is a continuation, not another run
    more, _, _ = _run(comm, _settings(100.0, final_axial_strain=0.01), restart=out)
    assert np.isclose(more["eps_a"][-1], 0.01) and more["step"][-1] > 2
