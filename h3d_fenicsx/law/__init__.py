"""The 3D-H law: parameters, orientation sets, kernel, material class (NumPy and Numba only)."""
