"""Lazy public surfaces for the subpackages (PEP 562).

Each package names its public objects once, with the module that defines them; the module
is imported on first use, so `import lftools.render` does not load numba, and a package's
`__init__` adds no import edge that could close a cycle.
"""
from __future__ import annotations

from importlib import import_module


def lazy_exports(package: str, exports: dict[str, str]):
    """(__getattr__, __all__) for `package`: name → submodule (relative to the package)."""
    def __getattr__(name: str):
        try:
            module = exports[name]
        except KeyError:
            raise AttributeError(f"module {package!r} has no attribute {name!r}") from None
        return getattr(import_module(f"{package}.{module}"), name)

    return __getattr__, sorted(exports)
