"""What every ``uavmission`` command shares: logging setup and the error → exit-code mapping.

Exit codes: 0 success, 1 runtime failure (including "no feasible plan"),
2 bad input (scenario, terrain, options).  A user mistake never shows a
traceback; ``-v`` adds detail, ``UAVMISSION_DEBUG=1`` re-raises.

The command modules import from here, not from :mod:`uavmission.cli.main`
(which imports them all to register them): no import cycle.
"""

from __future__ import annotations

import functools
import logging
import math
import os
import signal
import sys
import threading
import warnings

import click

from ..errors import InputError, UavMissionError

EXIT_RUNTIME = 1
EXIT_INPUT = 2
EXIT_INTERRUPTED = 130  # 128 + SIGINT
EXIT_TERMINATED = 143  # 128 + SIGTERM


class _Terminated(KeyboardInterrupt):
    """SIGTERM, raised where the process is, so that it unwinds like Ctrl-C
    (staging directories are removed on the way out)."""


def _on_sigterm(signum, frame):
    raise _Terminated()


def setup_logging(verbose: int, quiet: bool) -> None:
    level = logging.ERROR if quiet else logging.INFO if verbose == 1 else logging.DEBUG if verbose > 1 else logging.WARNING
    root = logging.getLogger("uavmission")
    root.handlers.clear()
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("uavmission: %(levelname)s: %(message)s"))
    root.addHandler(handler)
    root.setLevel(level)
    root.propagate = False
    logging.captureWarnings(True)
    pw = logging.getLogger("py.warnings")
    pw.handlers.clear()
    pw.addHandler(handler)
    pw.setLevel(logging.ERROR if quiet else logging.WARNING)
    pw.propagate = False
    warnings.simplefilter("default")


def handle_errors(func):
    """Map uavmission errors to messages and exit codes."""

    @functools.wraps(func)
    def wrapper(*args, **kwargs):
        previous = None
        if threading.current_thread() is threading.main_thread():
            previous = signal.signal(signal.SIGTERM, _on_sigterm)
        try:
            return func(*args, **kwargs)
        except InputError as exc:
            if os.environ.get("UAVMISSION_DEBUG"):
                raise
            click.echo(f"uavmission: error: {exc}", err=True)
            sys.exit(EXIT_INPUT)
        except UavMissionError as exc:
            if os.environ.get("UAVMISSION_DEBUG"):
                raise
            click.echo(f"uavmission: error: {exc}", err=True)
            sys.exit(EXIT_RUNTIME)
        except _Terminated:
            click.echo("uavmission: terminated", err=True)
            sys.exit(EXIT_TERMINATED)
        except KeyboardInterrupt:
            click.echo("uavmission: interrupted", err=True)
            sys.exit(EXIT_INTERRUPTED)
        finally:
            if previous is not None:
                signal.signal(signal.SIGTERM, previous)

    return wrapper


class FiniteFloat(click.FloatRange):
    """A float option that is finite and inside ``[min, max]``: NaN fails
    every comparison, so ``click.FloatRange`` alone would let it through."""

    name = "finite float"

    def __init__(self, min: float | None = None, max: float = 1e6, *, min_open: bool = False,
                 max_open: bool = False) -> None:
        super().__init__(min=min, max=max, min_open=min_open, max_open=max_open)

    def convert(self, value, param, ctx):
        number = click.FLOAT.convert(value, param, ctx)
        if not math.isfinite(number):
            self.fail(f"{value!r} is not a finite number; allowed: {self._describe_range()}", param, ctx)
        return super().convert(number, param, ctx)


def output_options(*, json_help: str, quiet_help: str, verbose_help: str = "More log output (-vv for debug)."):
    """The ``--json``, ``-v/--verbose`` and ``-q/--quiet`` options every
    command has (parameters ``as_json``, ``verbose``, ``quiet``)."""

    def decorate(func):
        func = click.option("-q", "--quiet", is_flag=True, help=quiet_help)(func)
        func = click.option("-v", "--verbose", count=True, help=verbose_help)(func)
        return click.option("--json", "as_json", is_flag=True, help=json_help)(func)

    return decorate


def parse_instant(text: str, option: str) -> float:
    """An instant given as Unix seconds or ISO 8601 (without a zone: UTC, as everywhere in
    MAVLink, not the machine's local time) → Unix seconds; an InputError naming ``option``."""
    import math
    from datetime import datetime, timezone

    from ..errors import InputError

    try:
        value = float(text)
    except ValueError:
        try:
            when = datetime.fromisoformat(text)
        except ValueError:
            raise InputError(f"{option} {text!r}: expected seconds since the Unix epoch or an ISO 8601 time, "
                             "e.g. 2026-12-15T19:30:00+00:00") from None
        value = (when if when.tzinfo is not None else when.replace(tzinfo=timezone.utc)).timestamp()
    if not math.isfinite(value):
        raise InputError(f"{option} {text!r}: expected a finite time")
    return value


#: Set by a command whose work is complete and written when it returns, with no thread or child
#: left that must finish: the console script (:func:`uavmission.cli.main.main`) then ends the
#: process at once instead of tearing the interpreter down (a fifth of a second after a plan).
#: The BLAS libraries' thread settings (OpenBLAS, MKL, Accelerate).
BLAS_THREAD_VARS = ("OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "VECLIB_MAXIMUM_THREADS")


def one_blas_thread() -> None:
    """One BLAS thread for this process and its children, unless the user set one: the
    planner's linear algebra is a few small matrices, and OpenBLAS's idle threads spin on the
    CPU the image worker draws on (``plan`` with images: 1.6 s -> 1.3 s here).  It also keeps a
    plan independent of the machine's core count.  Effective only before numpy is imported."""
    if "numpy" in sys.modules:
        return
    for var in BLAS_THREAD_VARS:
        os.environ.setdefault(var, "1")


FAST_EXIT = {"ok": False}


def done_fast_exit() -> None:
    FAST_EXIT["ok"] = True
