"""h3d-fenicsx: the 3D-H micromechanical model of granular soils in FEniCSx.

The constitutive kernel, its parameters and the material-point drivers need
only NumPy and Numba; the finite element parts (:mod:`h3d_fenicsx.operator`,
:mod:`h3d_fenicsx.solver`, ...) need DOLFINx and are imported explicitly.
"""

__version__ = "0.1.0"
