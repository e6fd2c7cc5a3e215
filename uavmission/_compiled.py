"""The compiled entry points the planner and the flight model call, loaded once per process.

The entry points of :mod:`.planner._kernels` that the planner calls from Python
(``population_terms``, ``retime_population``, ``population_spread``,
``decode_one``, ``segments_free``, ``grid_dijkstra``), ArduPlane's L1 flight of
:mod:`.flight._l1_kernel` (``fly_l1_steps``) and the DEM's sub-cell peaks of
:mod:`._terrain_kernels` (``cell_peaks_lattice``) are built ahead of time with ``numba.pycc`` into one plain
extension module: loading it takes about a millisecond and needs neither numba
nor LLVM, where numba's own cache first initialises numba's compiler
(0.2-0.3 s per process) and then loads each dispatcher.  The module is built
on first use (about 20 s, once per version of the kernels' source, in a child
process) into the package's ``__pycache__`` beside numba's cache, or the
user's cache directory where the package is read-only; its name carries a hash
of the kernels' source, the signatures and the numpy and numba installations,
so an edit or an upgrade builds it again.  Where it cannot be built (no C
compiler) the planner uses numba's JIT dispatchers (``cache=True``) as before,
and says so once in the log.  ``UAVMISSION_KERNELS=jit`` forces the JIT.

Both are the same numba compilation of the same source without fast-math, so
the plans are bit for bit the same (``tests/test_compiled.py``).
"""

from __future__ import annotations

import hashlib
import importlib.machinery
import importlib.util
import logging
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from types import SimpleNamespace

log = logging.getLogger(__name__)

_A1, _A2, _A3 = "f8[::1]", "f8[:,::1]", "f8[:,:,::1]"
#: Entry point → its one signature (the types :mod:`.cost` passes: C-contiguous float64 arrays,
#: int64 counts, a uint8 mask stack).
SIGNATURES = {
    "population_terms": f"void({_A2},{_A2},{_A1},{_A1},{_A1},i8,u1[:,:,::1],f8,f8,f8,f8,f8,f8,f8,f8,f8,f8,f8,{_A2})",
    "retime_population": f"void({_A2},{_A2},{_A1},{_A1},{_A1},i8,{_A1},{_A1},i8,f8,f8,{_A2})",
    "population_spread": f"void({_A2},{_A2},{_A1},{_A1},{_A1},i8,f8,f8,{_A1})",
    "decode_one": f"void({_A1},{_A2},{_A1},{_A1},{_A1},i8,{_A3},{_A2})",
    "segments_free": f"void(u1[:,::1],f8,f8,f8,{_A2},{_A2},{_A1},u1[::1])",
    "fly_l1_steps": f"void({_A2},{_A1},{_A1},f8,f8,f8,f8,f8,f8,f8,f8,f8,{_A1},{_A1})",
    "cell_peaks_lattice": f"void({_A2},{_A2},{_A2},{_A2},{_A2},{_A2},{_A2},{_A1},{_A2})",
    "grid_dijkstra": f"void(u1[:,::1],f8,i8,{_A1},i8[::1])",
}
BUILD_FORMAT = 3  # bump when the build recipe changes
#: Entry points defined outside :mod:`.planner._kernels`, by module (of this package).
_OTHER_MODULES = {"segments_free": "planner._grid_kernels", "grid_dijkstra": "planner._grid_kernels",
                  "fly_l1_steps": "flight._l1_kernel",
                  "cell_peaks_lattice": "_terrain_kernels"}
_SOURCES = ("planner/_kernels.py", "planner/_grid_kernels.py", "flight/_l1_kernel.py", "_terrain_kernels.py")


def _source_module(entry: str):
    """The module defining the JIT entry point ``entry``."""
    return importlib.import_module(f"{__package__}.{_OTHER_MODULES.get(entry, 'planner._kernels')}")


_HERE = Path(__file__).resolve().parent

_kernels: SimpleNamespace | _Jit | None = None
_load_s = 0.0


def kernels() -> SimpleNamespace | _Jit:
    """The entry points (``population_terms``, ... as attributes; ``kind``:
    ``"aot"`` or ``"jit"``), loaded on the first call."""
    if _kernels is None:
        ensure_loaded()
    assert _kernels is not None
    return _kernels


def ensure_loaded() -> float:
    """Load the entry points if they are not yet; returns the seconds this
    call spent on it (0 once loaded)."""
    global _kernels, _load_s
    if _kernels is not None:
        return 0.0
    t0 = time.perf_counter()
    mode = os.environ.get("UAVMISSION_KERNELS", "aot").strip().lower()
    module = _aot_module() if mode != "jit" else None
    _kernels = _from_aot(module) if module is not None else _from_jit()
    spent = time.perf_counter() - t0
    _load_s += spent
    log.debug("compiled kernels (%s) loaded in %.3f s", _kernels.kind, spent)
    return spent


def needs_build() -> bool:
    """Whether loading the kernels would first build them (about 20 s): none is loaded, the JIT is
    not forced, and no built module (nor a record of a failed build) is in the cache."""
    if _kernels is not None or os.environ.get("UAVMISSION_KERNELS", "aot").strip().lower() == "jit":
        return False
    name = module_name()
    file = name + importlib.machinery.EXTENSION_SUFFIXES[0]
    return not any((d / file).is_file() or (d / (name + ".failed")).exists() for d in _cache_dirs())


def load_seconds() -> float:
    """Seconds this process has spent loading the kernels (building included)."""
    return _load_s


def _from_aot(module) -> SimpleNamespace:
    return SimpleNamespace(kind="aot", **{name: getattr(module, name) for name in SIGNATURES})


class _Jit:
    """numba's dispatchers, each imported from its own source module on first use and made
    ready for its argument types then (numba's initialisation and its cache load), not at its
    first real call: the flight model's fallback loads the flight kernel, not the planner's."""

    kind = "jit"

    def __getattr__(self, name: str):
        if name not in SIGNATURES:
            raise AttributeError(name)
        global _load_s
        t0 = time.perf_counter()
        fn = getattr(_source_module(name), name)
        _warm(name, fn)
        setattr(self, name, fn)
        _load_s += time.perf_counter() - t0  # counted as loading, as the ahead-of-time module's is
        return fn


def _warm(name: str, fn) -> None:
    import numpy as np

    f8 = np.float64
    X, two, one = np.empty((0, 3)), np.empty((0, 2)), np.empty(2)
    args = {
        "population_terms": (X, two, one, one, one, 1, np.zeros((1, 1, 1), np.uint8), f8(0), f8(0), f8(1), f8(1),
                             f8(0), f8(0), f8(1), f8(0), f8(1), f8(0), f8(0), np.empty((0, 5))),
        "retime_population": (X, two, one, one, one, 1, one, one, 1, f8(0), f8(0), np.empty((0, 3))),
        "population_spread": (X, two, one, one, one, 1, f8(0), f8(0), np.empty(0)),
        "decode_one": (np.empty(0), two, one, np.empty(0), np.empty(0), 1, np.empty((0, 3, 2)), np.empty((0, 3))),
        "segments_free": (np.zeros((1, 1), np.uint8), f8(0), f8(0), f8(1), two, two, np.empty(0),
                          np.empty(0, np.uint8)),
        "fly_l1_steps": (np.zeros((2, 2)), np.ones(1), np.zeros(2), f8(0), f8(0), f8(0), f8(0.7), f8(1), f8(0.1),
                         f8(17), f8(0.75), f8(0.1), np.empty(1), np.empty(1)),
        "cell_peaks_lattice": (*(np.zeros((1, 1)) for _ in range(7)), np.zeros(1), np.empty((1, 1))),
        "grid_dijkstra": (np.ones((1, 1), np.uint8), f8(1), 0, np.empty(1), np.empty(1, np.int64)),
    }
    fn(*args[name])


def _from_jit() -> _Jit:
    return _Jit()


def module_name() -> str:
    """The extension's module name: the hash of what it is built from."""
    import numpy as np

    h = hashlib.sha256()
    for src in _SOURCES:
        h.update((_HERE / src).read_bytes())
    numba_spec = importlib.util.find_spec("numba")
    numba_init = Path(numba_spec.origin) if numba_spec is not None and numba_spec.origin else None
    stamp = "" if numba_init is None else f"{numba_init}:{numba_init.stat().st_mtime_ns}:{numba_init.stat().st_size}"
    h.update(repr((sorted(SIGNATURES.items()), BUILD_FORMAT, np.__version__, stamp, sys.version)).encode())
    return "_kernels_aot_" + h.hexdigest()[:20]


def _cache_dirs() -> list[Path]:
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return [_HERE / "__pycache__", Path(base) / "uavmission"]


def _aot_module():
    """The built extension module (building it first if needed), or None."""
    name = module_name()
    file = name + importlib.machinery.EXTENSION_SUFFIXES[0]
    for d in _cache_dirs():
        if (d / file).is_file():
            return _import(name, d / file)
    for d in _cache_dirs():
        if (d / (name + ".failed")).exists():
            return None  # a build here failed before: the JIT, without trying again
    for d in _cache_dirs():
        try:
            d.mkdir(parents=True, exist_ok=True)
        except OSError:
            continue
        if os.access(d, os.W_OK):
            return _build(name, d, file)
    return None


def _import(name: str, path: Path):
    try:
        spec = importlib.util.spec_from_file_location(name, path)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        return module
    except (ImportError, OSError) as exc:  # damaged or foreign: build again next time
        log.info("compiled kernels %s unusable (%s); using numba's JIT", path, exc)
        path.unlink(missing_ok=True)
        return None


def _build(name: str, directory: Path, file: str):
    log.info("compiling the planner's kernels ahead of time into %s (once per version, about 20 s)", directory)
    env = dict(os.environ)  # the child imports this very package
    paths = [str(_HERE.parent)] + [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p]
    env["PYTHONPATH"] = os.pathsep.join(paths)
    code = f"import sys, pathlib; from {__name__} import build; print(build(sys.argv[1], pathlib.Path(sys.argv[2])))"
    proc = subprocess.run([sys.executable, "-c", code, name, str(directory)], env=env,
                          stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    if proc.returncode != 0 or not (directory / file).is_file():
        tail = "\n".join(proc.stdout.strip().splitlines()[-5:])
        log.info("the ahead-of-time build failed (exit %s), using numba's JIT from now on:\n%s", proc.returncode, tail)
        (directory / (name + ".failed")).write_text(proc.stdout, encoding="utf-8")
        return None
    return _import(name, directory / file)


def build(name: str, directory: Path) -> Path:
    """Build the extension ``name`` into ``directory`` (atomically: a temporary
    directory beside it, then a rename) and return its path."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # numba.pycc's pending deprecation
        from numba.pycc import CC

        cc = CC(name, source_module=_source_module("population_terms"))
        cc.target_cpu = ""  # the generic CPU of the platform: the file may be shared between machines
        for entry, signature in SIGNATURES.items():
            cc.export(entry, signature)(getattr(_source_module(entry), entry).py_func)
        with tempfile.TemporaryDirectory(dir=directory, prefix=f".{name}-") as tmp:
            cc.output_dir = tmp
            cc.compile()
            final = directory / cc.output_file
            os.replace(Path(tmp) / cc.output_file, final)
    return final
