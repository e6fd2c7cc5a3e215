"""scipy, imported without the numpy submodules it never uses here.

Imported for its side effect before the first ``import scipy...`` of a module
(``from .. import _scipy  # noqa: F401``).  scipy 1.15 and later clone numpy's
namespace for its array-API layer (``scipy._lib.array_api_compat.numpy``):
``from numpy import *`` and ``hasattr(numpy, name)`` for every name of
``dir(numpy)``, which imports every lazily loaded numpy submodule that is not
loaded yet.  ``numpy.f2py`` alone (with ``charset_normalizer``) and
``numpy.ma``, ``numpy.testing`` (and ``unittest``) are about a tenth of a
second of every ``uavmission plan``, and nothing the planner or scipy's
functions it calls ever reads.

Here those names are hidden from ``numpy.__all__`` and ``dir(numpy)`` for the
time of that one import, and restored at once; the clone then forwards them to
numpy on first use (a module ``__getattr__``), so it answers every name it
answered before, only later.  With an older scipy, or when scipy is already
imported, this does nothing.

scipy 1.15 and later also parse the docstring of every function they mark with
their array-API capabilities (``xp_capabilities``, numpydoc's ``FunctionDoc``),
at import, to append a note to it: a tenth of a second for ``scipy.ndimage``
alone.  Here the note is appended to the docstring as it stands (:class:`_Doc`),
without parsing it.
"""

from __future__ import annotations

import inspect
import sys

__all__: list[str] = []

class _Doc:
    """What ``xp_capabilities`` uses of numpydoc's ``FunctionDoc``: ``doc["Notes"]``, a list
    the note is appended to, and ``str(doc)``: a signature line, then the docstring."""

    def __init__(self, f):
        self._doc = inspect.cleandoc(getattr(f, "__doc__", None) or "")
        self._notes: list[str] = []

    def __getitem__(self, key: str) -> list[str]:
        return self._notes if key == "Notes" else []

    def __str__(self) -> str:
        notes = "\n\n".join(str(n) for n in self._notes)
        # The decorator drops the first line (numpydoc's signature line): an empty one here.
        return f"\n{self._doc}" + (f"\n\nNotes\n-----\n{notes}" if notes else "")


_KEEP = {"typing", "fft", "linalg", "random"}  # loaded by the clone itself, or by the planner anyway
_CLONE = "scipy._lib.array_api_compat.numpy"


def _lean_import() -> None:
    if "scipy._lib._array_api" in sys.modules:
        return
    import numpy

    lazy = {n for n in set(dir(numpy)) - set(vars(numpy))
            if n not in _KEEP and f"numpy.{n}" not in sys.modules}
    all0, dir0 = getattr(numpy, "__all__", None), vars(numpy).get("__dir__")
    hide = bool(lazy) and all0 is not None and dir0 is not None
    if hide:
        numpy.__all__ = [n for n in all0 if n not in lazy]
        numpy.__dir__ = lambda: [n for n in dir0() if n not in lazy]
    from ._lazy import lazily

    lazily("pydoc")  # scipy's docstring parser's, for classes only (see _Doc)
    try:
        import scipy._lib._array_api as xp_api  # (the clone is made here)
    except ImportError:  # no array-API layer in this scipy: nothing to clone
        return
    finally:
        if hide:
            numpy.__all__, numpy.__dir__ = all0, dir0
    if hasattr(xp_api, "xp_capabilities") and isinstance(getattr(xp_api, "FunctionDoc", None), type):
        xp_api.FunctionDoc = _Doc  # the modules imported from now on append their notes unparsed
    clone = sys.modules.get(_CLONE)
    if not hide or clone is None or "__getattr__" in vars(clone):
        return

    def __getattr__(name: str):
        if name in lazy:
            value = getattr(numpy, name)
            setattr(clone, name, value)
            return value
        raise AttributeError(f"module {_CLONE!r} has no attribute {name!r}")

    clone.__getattr__ = __getattr__


_lean_import()
