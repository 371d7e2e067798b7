"""h3d-fenicsx: the 3D-H micromechanical model of granular soils in FEniCSx.

The package is layered:

* :mod:`h3d_fenicsx.law` -- the constitutive law: parameters, orientation sets,
  the Numba kernel, its NumPy reference and the batched material interface
  (NumPy and Numba only);
* :mod:`h3d_fenicsx.point` -- material-point drivers, laboratory tests on one
  point (NumPy and Numba only);
* :mod:`h3d_fenicsx.stepping` -- the one load-step controller (cut-back, growth,
  event loop) that the drivers and the FE solve share;
* :mod:`h3d_fenicsx.fem` -- the finite element side: external operator, SNES
  solve, specimens, meshes, output (needs DOLFINx, imported explicitly).

The command-line helpers shared by ``h3d-point``, ``h3d-calibrate`` and the demos are
in :mod:`h3d_fenicsx.cli`. The flat module names of earlier versions
(``h3d_fenicsx.drivers``, ``h3d_fenicsx.mesh``, ...) still import for one release, as
modules that warn (``DeprecationWarning``) and give the new module.
"""

__version__ = "0.1.0"
