"""Public names of a sub-package, imported from their modules on first use (PEP 562).

The sub-packages name their public API in ``__all__`` without importing it: importing
one of their modules (``h3d_fenicsx.law.parameters``, ``h3d_fenicsx.fem.run_control``)
must stay cheap -- no Numba kernel, no DOLFINx -- so that a command line can refuse a
bad option before the heavy start-up, and a worker process can set its thread count
before Numba is imported.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping, Sequence


def exports(package: str, namespace: dict, table: Mapping[str, Sequence[str]]
            ) -> tuple[list[str], Callable[[str], object], Callable[[], list[str]]]:
    """``__all__``, ``__getattr__`` and ``__dir__`` of ``package``.

    Args:
        package: The package's name (for the error message).
        namespace: The package's ``globals()``: a name is put there once imported.
        table: Module -> the public names it defines.
    """
    where = {name: module for module, names in table.items() for name in names}

    def __getattr__(name: str):
        module = where.get(name)
        if module is None:  # also how ``from package import submodule`` finds a module
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(module), name)
        namespace[name] = value
        return value

    def __dir__() -> list[str]:
        return sorted(set(namespace) | set(where))

    return list(where), __getattr__, __dir__
