"""Atomic writes: every output appears whole or not at all.

:func:`write_files_atomically` renders every file into a staging directory
next to the output directory, then moves them in place: a new output
directory appears whole (one rename), an existing one has each file replaced
atomically (``os.replace``).  Nothing half-written is left behind.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path
from typing import Callable

from .errors import OutputError


def write_files_atomically(out_dir: Path, writers: dict[str, Callable[[Path], None]]) -> list[Path]:
    """Render every file into a staging directory, then move them into ``out_dir``."""
    out_dir = Path(out_dir)
    parent = out_dir.parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
        if out_dir.exists() and not out_dir.is_dir():
            raise OutputError(f"{out_dir}: exists and is not a directory")
        stage = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.", suffix=".tmp", dir=parent))
    except OutputError:
        raise
    except OSError as exc:
        raise OutputError(f"{out_dir}: cannot create the output directory: {exc}") from None
    try:
        for name, write in writers.items():
            write(stage / name)
        if not out_dir.exists():
            os.rename(stage, out_dir)  # the whole directory appears at once
        else:
            for name in writers:
                os.replace(stage / name, out_dir / name)
            shutil.rmtree(stage, ignore_errors=True)
    except OSError as exc:
        shutil.rmtree(stage, ignore_errors=True)
        raise OutputError(f"{out_dir}: cannot write outputs: {exc}") from None
    except BaseException:
        shutil.rmtree(stage, ignore_errors=True)
        raise
    return [out_dir / name for name in writers]
