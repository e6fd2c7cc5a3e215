"""Standard-library modules a dependency imports at its top but calls only in functions this
package never runs, loaded on their first use instead.

scipy's docstring parser imports ``pydoc`` (for classes' docstrings, which
:mod:`._scipy` never has it parse): about 0.02 s of every ``uavmission plan``.  Until it is used, such a module is a placeholder in ``sys.modules``
with the real module's spec: ``import`` statements bind it as they would the module, and the
first other attribute read on it imports the real module, which then replaces it everywhere
(``sys.modules``, its package, and the placeholder's own namespace for whoever bound it).
(:class:`importlib.util.LazyLoader` cannot do this before Python 3.12: every ``import`` of a
lazy module reads its ``__spec__``, and that read loads it.)
"""

from __future__ import annotations

import importlib
import importlib.util
import sys
import threading
import types

__all__ = ["lazily"]

_LOCK = threading.RLock()


class _Placeholder(types.ModuleType):
    def __getattr__(self, attr: str):  # only for names not in the placeholder's own namespace
        return getattr(_load(self), attr)

    def __dir__(self):
        return dir(_load(self))


def _load(placeholder: _Placeholder) -> types.ModuleType:
    name = placeholder.__name__
    with _LOCK:
        if sys.modules.get(name) is placeholder:
            del sys.modules[name]
            try:
                module = importlib.import_module(name)
            except BaseException:
                sys.modules[name] = placeholder
                raise
            placeholder.__dict__.update(module.__dict__)
            parent, _, child = name.rpartition(".")
            if parent and parent in sys.modules:
                setattr(sys.modules[parent], child, module)
        return sys.modules[name]


def lazily(*names: str) -> None:
    """Make each of the pure-Python modules ``names`` (and their parent packages, which are
    imported) that is not imported yet a placeholder that imports it on first use."""
    with _LOCK:
        for name in names:
            if name in sys.modules:
                continue
            spec = importlib.util.find_spec(name)
            if spec is None or spec.origin is None or not spec.origin.endswith(".py"):
                continue
            placeholder = _Placeholder(name)
            placeholder.__spec__ = spec
            placeholder.__file__ = spec.origin
            if spec.submodule_search_locations is not None:
                placeholder.__path__ = list(spec.submodule_search_locations)
            sys.modules[name] = placeholder
            parent, _, child = name.rpartition(".")
            if parent:  # what ``import parent.child`` binds
                setattr(sys.modules[parent], child, placeholder)
