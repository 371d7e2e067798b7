"""The 3D-H law: parameters, orientation sets, kernel, material class (NumPy and Numba only).

The public names below import from their modules on first use (the Numba kernel only
when a law is used).
"""

from h3d_fenicsx._lazy import exports

__all__, __getattr__, __dir__ = exports(__name__, globals(), {
    "h3d_fenicsx.law.material": ("Material", "check_update_arrays", "mandel_from_tensor",
                                 "tensor_from_mandel"),
    "h3d_fenicsx.law.elastic": ("LinearElastic",),
    "h3d_fenicsx.law.h3d": ("H3DMaterial",),
    "h3d_fenicsx.law.parameters": ("H3DParameters", "default_parameters"),
    "h3d_fenicsx.law.orientations": ("OrientationSet", "orientation_set"),
})
