"""The ``uavmission`` command group (the error → exit-code mapping is in
:mod:`uavmission.cli.common`, re-exported here).

Exit codes: 0 success, 1 runtime failure (including "no feasible plan"),
2 bad input (scenario, terrain, options).  A user mistake never shows a
traceback; ``-v`` adds detail, ``UAVMISSION_DEBUG=1`` re-raises.

Each command's module is imported when that command runs (or its help is
shown), so ``uavmission --version`` and ``uavmission plan --help`` load click
and nothing of numpy, scipy, numba, pydantic or matplotlib.
"""

from __future__ import annotations

import importlib

import click

from .. import __version__
from .common import EXIT_INPUT, EXIT_RUNTIME, handle_errors, setup_logging  # noqa: F401  (re-exported)

#: Command name → (module in this package, attribute); listed in this order by ``--help``.
COMMANDS = {
    "plan": ("plan", "plan_cmd"),
    "export": ("export", "export_cmd"),
    "upload": ("upload", "upload_cmd"),
    "download": ("download", "download_cmd"),
    "start": ("start", "start_cmd"),
    "validate": ("validate", "validate_cmd"),
    "preflight": ("preflight", "preflight_cmd"),
    "coordinate": ("coordinate", "coordinate_cmd"),
    "sweep": ("sweep", "sweep_cmd"),
    "sim": ("sim", "sim_cmd"),
}


class _LazyGroup(click.Group):
    """A group whose commands are imported on first use (click's lazy-loading pattern)."""

    def list_commands(self, ctx: click.Context) -> list[str]:
        return list(COMMANDS) + [c for c in super().list_commands(ctx) if c not in COMMANDS]

    def get_command(self, ctx: click.Context, cmd_name: str) -> click.Command | None:
        if cmd_name not in self.commands and cmd_name in COMMANDS:
            module, attr = COMMANDS[cmd_name]
            self.add_command(getattr(importlib.import_module(f"{__package__}.{module}"), attr), cmd_name)
        return super().get_command(ctx, cmd_name)


@click.group(cls=_LazyGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="uavmission")
def cli() -> None:
    """Coordinated multi-UAV missions planned with Differential Evolution."""


def main() -> None:
    """The console script: :data:`cli`, then, after a command that says its work is complete
    (``plan``: every file written atomically, its image worker stopped), the process ends with
    ``os._exit`` once the output streams and the log are flushed: the interpreter's teardown of
    numpy, scipy, pydantic and the rest takes about 0.2 s and does nothing a user needs.  Any
    other command, and every error, exits the usual way."""
    import os
    import sys

    from .common import FAST_EXIT

    code = 0
    try:
        cli()
    except SystemExit as exc:
        code = exc.code
        if not FAST_EXIT["ok"] or not (code is None or code == 0):
            raise
    if not FAST_EXIT["ok"]:
        return
    import logging

    logging.shutdown()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):  # a closed pipe: nothing more to say on it
            pass
    os._exit(0)


if __name__ == "__main__":  # pragma: no cover
    main()
