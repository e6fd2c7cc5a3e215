"""The ``uavmission`` command group (the error → exit-code mapping is in
:mod:`uavmission.cli.common`, re-exported here).

Exit codes: 0 success, 1 runtime failure (including "no feasible plan"),
2 bad input (scenario, terrain, options).  A user mistake never shows a
traceback; ``-v`` adds detail, ``UAVMISSION_DEBUG=1`` re-raises.
"""

from __future__ import annotations

import click

from .. import __version__
from .common import EXIT_INPUT, EXIT_RUNTIME, handle_errors, setup_logging  # noqa: F401  (re-exported)


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="uavmission")
def cli() -> None:
    """Coordinated multi-UAV missions planned with Differential Evolution."""


def _register() -> None:
    from .coordinate import coordinate_cmd
    from .download import download_cmd
    from .export import export_cmd
    from .plan import plan_cmd
    from .preflight import preflight_cmd
    from .start import start_cmd
    from .upload import upload_cmd
    from .validate import validate_cmd

    for cmd in (plan_cmd, export_cmd, upload_cmd, download_cmd, start_cmd, validate_cmd, preflight_cmd,
                coordinate_cmd):
        cli.add_command(cmd)

_register()

if __name__ == "__main__":  # pragma: no cover
    cli()
