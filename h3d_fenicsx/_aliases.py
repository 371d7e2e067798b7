"""The flat module names of earlier versions, kept importable.

Until version 0.1 the package was flat (``h3d_fenicsx.drivers``,
``h3d_fenicsx.mesh``, ...); the modules now live in the sub-packages
:mod:`~h3d_fenicsx.law`, :mod:`~h3d_fenicsx.point` and :mod:`~h3d_fenicsx.fem`.
A finder on ``sys.meta_path`` maps each old name to its new module, so that
``import h3d_fenicsx.drivers`` gives the very module object of
``h3d_fenicsx.point.drivers`` (not a copy: classes, monkeypatches and ``isinstance``
checks stay one), and ``python -m h3d_fenicsx.drivers`` runs the new module.
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.machinery
import importlib.util
import sys

#: Old flat name -> module it now is.
ALIASES = {
    "h3d_fenicsx.material": "h3d_fenicsx.law.material",
    "h3d_fenicsx.elastic": "h3d_fenicsx.law.elastic",
    "h3d_fenicsx.parameters": "h3d_fenicsx.law.parameters",
    "h3d_fenicsx.orientations": "h3d_fenicsx.law.orientations",
    "h3d_fenicsx.kernel": "h3d_fenicsx.law.kernel",
    "h3d_fenicsx.kernel_numpy": "h3d_fenicsx.law.kernel_numpy",
    "h3d_fenicsx.h3d": "h3d_fenicsx.law.h3d",
    "h3d_fenicsx.drivers": "h3d_fenicsx.point.drivers",
    "h3d_fenicsx.calibrate": "h3d_fenicsx.point.calibrate",
    "h3d_fenicsx.operator": "h3d_fenicsx.fem.operator",
    "h3d_fenicsx.solver": "h3d_fenicsx.fem.solver",
    "h3d_fenicsx.triaxial": "h3d_fenicsx.fem.triaxial",
    "h3d_fenicsx.mesh": "h3d_fenicsx.fem.mesh",
    "h3d_fenicsx.output": "h3d_fenicsx.fem.output",
}


class _AliasLoader(importlib.abc.Loader):
    def __init__(self, target: str):
        self.target = target

    def create_module(self, spec):
        return importlib.import_module(self.target)  # the real module, imported once

    def exec_module(self, module) -> None:
        pass  # already executed under its own name

    def get_code(self, fullname):
        """For ``python -m OLD_NAME``: runpy executes the new module's code (a package's
        ``__main__``, as ``python -m`` of the package would)."""
        spec = importlib.util.find_spec(self.target)
        if spec.submodule_search_locations is not None:
            spec = importlib.util.find_spec(self.target + ".__main__")
        return spec.loader.get_code(spec.name)


class _AliasFinder(importlib.abc.MetaPathFinder):
    def find_spec(self, fullname, path=None, target=None):
        new = ALIASES.get(fullname)
        if new is None:
            return None
        return importlib.machinery.ModuleSpec(fullname, _AliasLoader(new))


def install() -> None:
    """Put the finder on ``sys.meta_path`` (once)."""
    if not any(isinstance(f, _AliasFinder) for f in sys.meta_path):
        sys.meta_path.append(_AliasFinder())
