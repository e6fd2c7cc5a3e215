"""What the CLI tests share: running a command in-process and checking how it ended."""

from __future__ import annotations

import json

from click.testing import CliRunner, Result

from uavmission.cli.main import cli


def invoke(*args) -> Result:
    """``uavmission ARGS…`` in this process (arguments turned into strings)."""
    return CliRunner().invoke(cli, [str(a) for a in args])


def as_json(r: Result) -> dict:
    assert r.stdout.strip(), f"no stdout (exit {r.exit_code}):\n{r.stderr}"
    return json.loads(r.stdout)


def assert_exit(r: Result, code: int) -> None:
    """Exit ``code`` on purpose: no exception escaped, no traceback."""
    assert r.exit_code == code, f"exit {r.exit_code}, expected {code}\nstdout:\n{r.stdout}\nstderr:\n{r.stderr}"
    assert isinstance(r.exception, SystemExit) or (code == 0 and r.exception is None), repr(r.exception)
    assert "Traceback" not in r.stderr
