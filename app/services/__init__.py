"""The use cases, one package per domain, each importing only the packages below it
(docs/architecture.md; tests/test_layers.py lists the directions). They own the transactions and
know no HTTP; the web and the CLI import a package's exported names.

A package exports its submodules' public names through ``lazy_exports``: a name is imported when
first asked for, so that a command needing one module does not import the others, and with them
their libraries (torch, SciPy, matplotlib, httpx) for seconds of nothing.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Mapping
from importlib import import_module
from typing import Any


def lazy_exports(
    package: str, exports: Mapping[str, tuple[str, ...]], source_names: Mapping[str, str] | None = None
) -> Callable[[str], Any]:
    """The module ``__getattr__`` of ``package`` for ``exports`` (each submodule and the names it
    gives the package); ``source_names``: an exported name's name in its submodule, where the
    package exports it under one that says what it does."""
    homes = {name: module for module, names in exports.items() for name in names}
    renamed = dict(source_names or {})
    namespace = sys.modules[package].__dict__

    def __getattr__(name: str) -> Any:
        home = homes.get(name)
        if home is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(import_module(f"{package}.{home}"), renamed.get(name, name))
        namespace[name] = value  # found directly from now on
        return value

    return __getattr__
