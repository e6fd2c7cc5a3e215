"""Shared fixtures: the built-in paper-case1 scenario text and modified copies of it."""

from __future__ import annotations

from importlib import resources
from pathlib import Path
from typing import Callable

import pytest


@pytest.fixture(scope="session")
def case1_text() -> str:
    """The text of the built-in ``paper-case1.toml``."""
    return (resources.files("uavmission") / "scenarios" / "paper-case1.toml").read_text(encoding="utf-8")


@pytest.fixture
def write_scenario(tmp_path: Path, case1_text: str) -> Callable[..., Path]:
    """Write a copy of paper-case1 into ``tmp_path``, with edits.

    ``write_scenario(name, (old, new), ...)`` replaces each ``old`` once (it
    must occur in the text, so a test cannot silently stop testing what it
    claims to); ``text=`` writes the given text instead.
    """

    def write(name: str = "scenario.toml", *replacements: tuple[str, str], text: str | None = None) -> Path:
        body = case1_text if text is None else text
        for old, new in replacements:
            assert old in body, f"{old!r} is not in the scenario text"
            body = body.replace(old, new, 1)
        path = tmp_path / name
        path.write_text(body, encoding="utf-8")
        return path

    return write
