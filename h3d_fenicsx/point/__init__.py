"""Material-point runs: laboratory tests on one point through the batched interface.

The driver core (:mod:`~h3d_fenicsx.point.driver`, with the triaxial step controls in
:mod:`~h3d_fenicsx.point.controls`), the laboratory tests
(:mod:`~h3d_fenicsx.point.laboratory`), the oedometer controlled by the vertical stress
(:mod:`~h3d_fenicsx.point.oedometer`), staged and cyclic programmes
(:mod:`~h3d_fenicsx.point.paths`), plane strain (:mod:`~h3d_fenicsx.point.plane_strain`),
many points at once (:mod:`~h3d_fenicsx.point.batch`) and the ``h3d-point`` command line
(:mod:`~h3d_fenicsx.point.cli`, ``python -m h3d_fenicsx.point``). The calibration
(:mod:`h3d_fenicsx.point.calibrate`) is imported on its own. The public names below
import from their modules on first use.
"""

from h3d_fenicsx._lazy import exports

__all__, __getattr__, __dir__ = exports(__name__, globals(), {
    "h3d_fenicsx.point.driver": ("ConvergenceError", "DriverError", "DriverOptions",
                                 "PointDriver", "PointResults", "StepControl",
                                 "component_control", "plot_results", "read_csv"),
    "h3d_fenicsx.point.laboratory": ("PathSegment", "drained_triaxial",
                                     "isotropic_compression", "isotropic_then_drained",
                                     "make_h3d_material", "mixed_path",
                                     "oedometric_compression", "undrained_triaxial"),
    "h3d_fenicsx.point.oedometer": ("OedometerResults", "oedometric_sigma_v"),
    "h3d_fenicsx.point.paths": ("Stage", "cyclic_stages", "load_programme", "run_programme"),
    "h3d_fenicsx.point.plane_strain": ("plane_strain_biaxial", "presheared_state"),
    "h3d_fenicsx.point.batch": ("isotropic_states",),
})
