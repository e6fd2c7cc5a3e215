"""Atomic writes: every output appears whole or not at all.

:func:`write_files_atomically` renders every file into a staging directory,
then moves them in place:

* a new output directory is staged beside it and appears whole (one rename);
* an existing one is staged *inside* itself, so every move stays on its
  filesystem even when the directory is a mount point (no EXDEV), and the set
  of files is replaced as a whole: if one file cannot be replaced, the ones
  already moved are put back, so a directory never mixes two runs.

Staging directories are made with the process's umask (not ``mkdtemp``'s
0700) and are removed on every way out, Ctrl-C and SIGTERM included (the CLI
turns SIGTERM into an exception for that).
"""

from __future__ import annotations

import os
import secrets
import shutil
from pathlib import Path
from typing import Callable

from .errors import OutputError

__all__ = ["write_files_atomically"]


def _make_stage(home: Path, label: str) -> Path:
    for _ in range(100):
        stage = home / f".{label}.{secrets.token_hex(4)}.tmp"
        try:
            os.mkdir(stage)  # mode 0o777 less the umask, like any directory the user makes
            return stage
        except FileExistsError:
            continue
    raise OutputError(f"{home}: cannot make a staging directory")


def write_files_atomically(out_dir: Path, writers: dict[str, Callable[[Path], None]]) -> list[Path]:
    """Render every file into a staging directory, then move them into ``out_dir``."""
    out_dir = Path(out_dir)
    for name in writers:
        if not name or "/" in name or "\\" in name or name in (".", ".."):
            raise ValueError(f"{name!r}: an output is a plain file name in {out_dir}")  # a programming error
    try:
        if out_dir.exists() and not out_dir.is_dir():
            raise OutputError(f"{out_dir}: exists and is not a directory")
        new = not out_dir.exists()
        if new:
            out_dir.parent.mkdir(parents=True, exist_ok=True)
        stage = _make_stage(out_dir.parent if new else out_dir, out_dir.name if new else "uavmission-staging")
    except OutputError:
        raise
    except OSError as exc:
        raise OutputError(f"{out_dir}: cannot create the output directory: {exc}") from None
    try:
        for name, write in writers.items():
            write(stage / name)
        if new:
            os.rename(stage, out_dir)  # the whole directory appears at once
        else:
            _swap_in(stage, out_dir, list(writers))
    except OSError as exc:
        shutil.rmtree(stage, ignore_errors=True)
        raise OutputError(f"{out_dir}: cannot write outputs: {exc}") from None
    except BaseException:
        shutil.rmtree(stage, ignore_errors=True)
        raise
    shutil.rmtree(stage, ignore_errors=True)
    return [out_dir / name for name in writers]


def _keep_copy(src: Path, dst: Path) -> None:
    try:
        os.link(src, dst)  # same filesystem: instant, and the original stays in place
    except OSError:
        shutil.copy2(src, dst)


def _swap_in(stage: Path, out_dir: Path, names: list[str]) -> None:
    """Move ``stage/name`` over ``out_dir/name`` for every name, all or none."""
    previous = stage / ".previous"
    previous.mkdir()
    done: list[tuple[str, bool]] = []  # (name, it existed before)
    try:
        for name in names:
            target = out_dir / name
            existed = target.exists()
            if existed:
                _keep_copy(target, previous / name)
            os.replace(stage / name, target)
            done.append((name, existed))
    except BaseException:
        for name, existed in reversed(done):  # put the earlier run back
            try:
                if existed:
                    os.replace(previous / name, out_dir / name)
                else:
                    (out_dir / name).unlink()
            except OSError:
                pass
        raise
