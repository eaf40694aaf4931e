"""Names a package exports but imports from their modules only when first used (PEP 562).

A package whose ``__init__`` imports every module it re-exports makes each of its users pay
for all of them: ``from wam_mic.sim import gl`` would load the policies, the GP, numba and
SciPy. A package lists its names instead, and :func:`lazy_exports` gives it the module-level
``__getattr__`` and ``__dir__`` that import each name's module on first access and keep the
value in the package's namespace (later accesses are plain attribute lookups)::

    __getattr__, __dir__ = lazy_exports(__name__, {"GaussianProcess": "wam_mic.learning.gp"})

The package states the same names under ``if TYPE_CHECKING:`` for type checkers and editors.
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Callable, Mapping
from typing import Any


def lazy_exports(
    package: str, names: Mapping[str, str]
) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """The ``__getattr__`` and ``__dir__`` of ``package`` (its ``__name__``), where ``names``
    maps each public name to the absolute name of the module that defines it.

    ``__getattr__(name)`` imports ``names[name]``'s module, stores the value in the package's
    namespace and returns it; any other name raises :class:`AttributeError` as a module
    does. ``__dir__`` lists the package's namespace and every lazy name.
    """
    table = dict(names)

    def __getattr__(name: str) -> Any:
        try:
            module = table[name]
        except KeyError:
            raise AttributeError(f"module {package!r} has no attribute {name!r}") from None
        value = getattr(importlib.import_module(module), name)
        setattr(sys.modules[package], name, value)
        return value

    def __dir__() -> list[str]:
        return sorted({*vars(sys.modules[package]), *table})

    return __getattr__, __dir__
