"""Renewal ``turnover``, alone and with the volumetric mechanism ``rearrangement``, in
the FE solve: the homogeneous specimen is the material point step for step, 1 rank =
2 ranks, and a stopped run continues as if never stopped, as for the published law."""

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
#: With the volumetric mechanism: the KFS joint fit of its prototype
#: (prototypes/volumetric/README.md), loose-medium, where it rearranges and buckles
#: gradually, with the file's FE set. (At e0 0.95 one step of this run is cut back and
#: retried; with the 64 meso-structures of turned:8x8x8+sym the FE's Newton stops at
#: 1.8 %: one fading meso-structure is a large share of the stress, and in a trial step
#: the tangent's determinant turns negative.)
VOLUMETRIC = H3DParameters(kn=3.371e8 * R_G, kt_over_kn=1.005, phi_g=29.73, e0=0.85, r_g=R_G,
                           orientations="turned:16x16x16+sym", renewal="turnover",
                           renewal_strain=0.1122, volumetric="rearrangement",
                           rearrangement_strain=3.458, critical_state_slope=0.008)
EPS = 0.05


def _settings(mesh, out, **kw):
    base = dict(mesh=mesh, confining_pressure=P0, final_axial_strain=EPS, axial_step=1e-3,
                step_growth=1.0, degree=1, quadrature_degree=1, output=out, write_every=0)
    base.update(kw)
    return TriaxialSettings(**base)


@pytest.fixture(scope="module", params=["turnover", "rearrangement"])
def law(request):
    return PARAMS if request.param == "turnover" else VOLUMETRIC


@pytest.fixture(scope="module")
def material_point(law):
    return laboratory.isotropic_then_drained(H3DMaterial(law), P0, EPS, 1e-3, axis="x3",
                                             n_iso=20)


def test_homogeneous_specimen_with_renewal_equals_material_point(comm, small_mesh, shared_tmp,
                                                                 material_point, law):
    mp = material_point
    mat = H3DMaterial(law)
    fe, spec, stepper = run_triaxial(comm, _settings(small_mesh, shared_tmp / law.volumetric), mat,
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
def test_renewal_one_rank_and_two_ranks_agree(comm, small_mesh, shared_tmp, material_point,
                                              law):
    mp = material_point
    kw = dict(final_axial_strain=0.03)
    par, _, _ = run_triaxial(comm, _settings(small_mesh, shared_tmp / f"par-{law.volumetric}",
                                             **kw),
                             H3DMaterial(law), initial_state=mp.initial_state,
                             write_fields=False)
    ser, _, _ = run_triaxial(MPI.COMM_SELF,
                             _settings(small_mesh, shared_tmp / f"s{comm.rank}-{law.volumetric}",
                                       **kw),
                             H3DMaterial(law), initial_state=mp.initial_state,
                             write_fields=False)
    assert_triaxial_histories_agree(par, ser, P0)


def test_renewal_run_interrupted_and_restarted_equals_the_uninterrupted_one(comm, small_mesh,
                                                                           shared_tmp,
                                                                           material_point,
                                                                           law):
    """The renewal block (weights, strain of the last renewal) goes through the
    checkpoint: the continued run is the uninterrupted one, every column as written; the
    published law refuses that checkpoint (another state layout)."""
    import csv

    from h3d_fenicsx.fem.triaxial import RunInterrupted

    kw = dict(final_axial_strain=0.012, write_every=0)
    pre = material_point.initial_state
    full = shared_tmp / f"r_full-{law.volumetric}"
    run_triaxial(comm, _settings(small_mesh, full, **kw), H3DMaterial(law),
                 initial_state=pre, write_fields=False)
    out = shared_tmp / f"r_cut-{law.volumetric}"
    with pytest.raises(RunInterrupted):
        run_triaxial(comm, _settings(small_mesh, out, **kw), H3DMaterial(law),
                     initial_state=pre, interrupt_at_step=5, write_fields=False)
    run_triaxial(comm, _settings(small_mesh, out, **kw), H3DMaterial(law), restart=out,
                 write_fields=False)
    comm.barrier()
    rows = [list(csv.DictReader((d / "history.csv").open())) for d in (full, out)]
    assert len(rows[0]) == len(rows[1]) == 13
    for a, b in zip(*rows, strict=True):
        assert {k: v for k, v in a.items() if k != "wall_s"} == {
            k: v for k, v in b.items() if k != "wall_s"}
    if law.volumetric == "none":
        other, message = law.with_overrides(renewal="none"), r'\(renewal\): "turnover"'
    else:  # the first of its keys, in order, that the other law lacks
        other, message = law.with_overrides(volumetric="none"), r"\(critical_state_slope\): 0.008"
    with pytest.raises(Exception, match=r"another material " + message):
        run_triaxial(comm, _settings(small_mesh, out, **kw), H3DMaterial(other), restart=out,
                     write_fields=False)
