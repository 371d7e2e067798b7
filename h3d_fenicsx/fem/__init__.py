"""The finite element side (DOLFINx): external operator, SNES solve, specimens, meshes, output.

Importing the package imports nothing of DOLFINx: the public names below import from
their modules on first use, and :mod:`h3d_fenicsx.fem.run_control` (imported by the
demos to check their options before DOLFINx starts) needs neither DOLFINx nor MPI.
"""

from h3d_fenicsx._lazy import exports

__all__, __getattr__, __dir__ = exports(__name__, globals(), {
    "h3d_fenicsx.fem.operator": ("MaterialOperator", "mandel_strain"),
    "h3d_fenicsx.fem.solver": ("LoadStepper", "SpecimenStep", "StepSolver"),
    "h3d_fenicsx.fem.triaxial": ("TriaxialSettings", "TriaxialSpecimen", "run_triaxial"),
    "h3d_fenicsx.fem.biaxial": ("BiaxialSettings", "BiaxialSpecimen", "run_biaxial"),
    "h3d_fenicsx.fem.footing": ("FootingModel", "FootingSettings", "run_footing"),
    "h3d_fenicsx.fem.mesh": ("generate_cylinder", "read_specimen"),
    "h3d_fenicsx.fem.output": ("FieldWriter", "HistoryWriter", "read_history"),
    "h3d_fenicsx.fem.checkpoint": ("CheckpointError",),
    "h3d_fenicsx.fem.run_control": ("RunInterrupted", "StopRequest"),
    "h3d_fenicsx.fem.initial_state": ("preloaded_states",),
})
