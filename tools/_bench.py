"""Shared by the benchmarks, imported first: one core for numba and every
BLAS (set before numpy or numba are imported, so figures compare like with
like) and the comma-separated list argument."""

import argparse
import os

for _var in ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS",
             "NUMEXPR_NUM_THREADS", "VECLIB_MAXIMUM_THREADS"):
    os.environ[_var] = "1"


def int_list(text: str) -> list[int]:
    """``"0,1,2"`` → ``[0, 1, 2]`` (an argparse type)."""
    try:
        vals = [int(t) for t in text.split(",") if t.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected comma-separated integers, e.g. 1,4") from None
    if not vals:
        raise argparse.ArgumentTypeError("empty list")
    return vals


def uavmission_command() -> list[str]:
    """The console script beside this interpreter (what ``pip install`` makes; not a version
    manager's shim in front of it), else ``python -m uavmission.cli.main``."""
    import sys
    from pathlib import Path

    script = Path(sys.executable).parent / "uavmission"
    return [str(script)] if script.is_file() else [sys.executable, "-m", "uavmission.cli.main"]
