"""Renewal ``turnover`` in the FE solve: the homogeneous specimen is the
material point step for step, and 1 rank = 2 ranks, as for the published law."""

import numpy as np
import pytest
from conftest import (
    assert_specimen_is_material_point,
    assert_triaxial_histories_agree,
    require,
)

dolfinx = require("dolfinx")

from mpi4py import MPI  # noqa: E402

from h3d_fenicsx.fem.triaxial import TriaxialSettings, run_triaxial  # noqa: E402
from h3d_fenicsx.law.h3d import H3DMaterial  # noqa: E402
from h3d_fenicsx.law.parameters import H3DParameters  # noqa: E402
from h3d_fenicsx.point import laboratory  # noqa: E402

P0 = 100e3
R_G = 3.0e-4
#: The prototype's KFS fit (prototypes/critical_state/README.md), a loose-medium state,
#: a small set: the renewal regains weight at every step from about 1 % on.
PARAMS = H3DParameters(kn=1.858e8 * R_G, kt_over_kn=0.893, phi_g=29.12, e0=0.85, r_g=R_G,
                       orientations="turned:8x8x8+sym", renewal="turnover",
                       renewal_strain=0.0367)
EPS = 0.05


def _settings(mesh, out, **kw):
    base = dict(mesh=mesh, confining_pressure=P0, final_axial_strain=EPS, axial_step=1e-3,
                step_growth=1.0, degree=1, quadrature_degree=1, output=out, write_every=0)
    base.update(kw)
    return TriaxialSettings(**base)


@pytest.fixture(scope="module")
def material_point():
    return laboratory.isotropic_then_drained(H3DMaterial(PARAMS), P0, EPS, 1e-3, axis="x3",
                                             n_iso=20)


def test_homogeneous_specimen_with_renewal_equals_material_point(comm, small_mesh, shared_tmp,
                                                                 material_point):
    mp = material_point
    mat = H3DMaterial(PARAMS)
    fe, spec, stepper = run_triaxial(comm, _settings(small_mesh, shared_tmp), mat,
                                     initial_state=mp.initial_state, write_fields=False)
    n_points = comm.allreduce(spec.operator.n_owned_points)
    assert_specimen_is_material_point(fe, mp, n_points, stepper)
    # the renewal did regain: the weights are no longer the set's (by more than 1 %)
    k = mat.orientations.size
    state = spec.operator.state0[: spec.operator.n_owned_points]
    w = state[:, mat._wofs:mat._wofs + k]
    assert np.ptp(w / mat.orientations.weights, axis=1).min() > 0.01
    ref = mat.canonical_state(mp.state)  # the fields of buckled meso-structures are dead
    np.testing.assert_allclose(mat.canonical_state(state), np.broadcast_to(ref, state.shape),
                               rtol=0, atol=1e-6 * np.abs(ref).max())


@pytest.mark.skipif(MPI.COMM_WORLD.size == 1, reason="mpi: compares 1 rank with the MPI run")
def test_renewal_one_rank_and_two_ranks_agree(comm, small_mesh, shared_tmp, material_point):
    mp = material_point
    kw = dict(final_axial_strain=0.03)
    par, _, _ = run_triaxial(comm, _settings(small_mesh, shared_tmp / "par", **kw),
                             H3DMaterial(PARAMS), initial_state=mp.initial_state,
                             write_fields=False)
    ser, _, _ = run_triaxial(MPI.COMM_SELF, _settings(small_mesh, shared_tmp / f"s{comm.rank}",
                                                      **kw),
                             H3DMaterial(PARAMS), initial_state=mp.initial_state,
                             write_fields=False)
    assert_triaxial_histories_agree(par, ser, P0)


def test_renewal_run_interrupted_and_restarted_equals_the_uninterrupted_one(comm, small_mesh,
                                                                           shared_tmp,
                                                                           material_point):
    """The renewal block (weights, strain of the last renewal) goes through the
    checkpoint: the continued run is the uninterrupted one, every column as written; the
    published law refuses that checkpoint (another state layout)."""
    import csv

    from h3d_fenicsx.fem.triaxial import RunInterrupted

    kw = dict(final_axial_strain=0.012, write_every=0)
    pre = material_point.initial_state
    full = shared_tmp / "r_full"
    run_triaxial(comm, _settings(small_mesh, full, **kw), H3DMaterial(PARAMS),
                 initial_state=pre, write_fields=False)
    out = shared_tmp / "r_cut"
    with pytest.raises(RunInterrupted):
        run_triaxial(comm, _settings(small_mesh, out, **kw), H3DMaterial(PARAMS),
                     initial_state=pre, interrupt_at_step=5, write_fields=False)
    run_triaxial(comm, _settings(small_mesh, out, **kw), H3DMaterial(PARAMS), restart=out,
                 write_fields=False)
    comm.barrier()
    rows = [list(csv.DictReader((d / "history.csv").open())) for d in (full, out)]
    assert len(rows[0]) == len(rows[1]) == 13
    for a, b in zip(*rows, strict=True):
        assert {k: v for k, v in a.items() if k != "wall_s"} == {
            k: v for k, v in b.items() if k != "wall_s"}
    with pytest.raises(Exception, match=r"another material \(renewal\): \"turnover\""):
        run_triaxial(comm, _settings(small_mesh, out, **kw),
                     H3DMaterial(PARAMS.with_overrides(renewal="none")), restart=out,
                     write_fields=False)
