"""Shared fixtures and helpers.

* ``case1_text`` / ``write_scenario``: the built-in paper-case1 scenario text
  and modified copies of it;
* ``paper_plans``: the paper's four cases planned once per session (full
  200-generation runs; every test that uses it is marked ``slow``);
* ``shared_data``: files of ``../shared/data`` beside the checkout (a skip
  when they are missing, a failure under ``CI=true``).

Paths are relative to the repository root, never the working directory.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Iterator, Mapping
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING, Callable, NamedTuple

import pytest

from uavmission.pipeline import write_plan_dir
from uavmission.planner.run import plan
from uavmission.terrain import build_terrain
from uavmission.scenario import load_scenario, resolve

if TYPE_CHECKING:
    from uavmission.planner.run import Plan
    from uavmission.scenario import ResolvedScenario
    from uavmission.terrain import Terrain

ROOT = Path(__file__).resolve().parents[1]  # the repository root
MISSIONS = ROOT / "missions"
SHARED_DATA = ROOT.parent / "shared" / "data"
PAPER_CASES = (1, 2, 3, 4)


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


# --------------------------------------------------------------------------
# ../shared/data


def in_ci() -> bool:
    """``CI=true`` (CI always sets it): missing shared data is then an error."""
    return os.environ.get("CI", "").strip().lower() in ("true", "1", "yes")


def find_shared_data(*parts: str) -> Path:
    """``SHARED_DATA / parts``, if it exists; otherwise skip the test, or
    fail it under ``CI=true``."""
    path = SHARED_DATA.joinpath(*parts)
    if not path.exists():
        message = f"shared data not found: {path}"
        if in_ci():
            pytest.fail(f"{message} (CI=true: the shared data must be there)", pytrace=False)
        pytest.skip(message)
    return path


@pytest.fixture(scope="session")
def shared_data() -> Callable[..., Path]:
    """``shared_data("logs", "flight.tlog")`` → the path under ``../shared/data``
    (see :func:`find_shared_data`)."""
    return find_shared_data


# --------------------------------------------------------------------------
# The paper's cases, planned once per session


class PaperPlan(NamedTuple):
    plan: Plan
    dir: Path  # written by write_plan_dir (missions, no images); do not edit, copy it first


class PaperPlans(Mapping[int, PaperPlan]):
    """The paper's cases ``missions/paper-case{1..4}.toml``, each planned at
    most once per session and per seed, on first use.

    ``paper_plans[case]`` is the plan at the scenario's own ``[de]`` settings
    (seed 0, 200 generations) with its plan directory; ``paper_plans.plan(case,
    seed)`` the plan of another seed (cached by ``(case, seed)``).
    """

    def __init__(self, tmp_path_factory: pytest.TempPathFactory):
        self._tmp = tmp_path_factory
        self._scenarios: dict[int, tuple[ResolvedScenario, Terrain]] = {}
        self._plans: dict[tuple[int, int], Plan] = {}
        self._dirs: dict[int, Path] = {}

    def scenario(self, case: int) -> tuple[ResolvedScenario, Terrain]:
        if case not in self._scenarios:
            sc = resolve(load_scenario(MISSIONS / f"paper-case{case}.toml"))
            self._scenarios[case] = (sc, build_terrain(sc))
        return self._scenarios[case]

    def plan(self, case: int, seed: int | None = None) -> Plan:
        sc, terrain = self.scenario(case)
        key = (case, sc.doc.de.seed if seed is None else seed)
        if key not in self._plans:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                self._plans[key] = plan(sc, seed=key[1], terrain=terrain)
        return self._plans[key]

    def __getitem__(self, case: int) -> PaperPlan:
        if case not in PAPER_CASES:
            raise KeyError(case)
        p = self.plan(case)
        if case not in self._dirs:
            d = self._tmp.mktemp(f"paper-case{case}") / "plan"
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                write_plan_dir(p, d, images=False)
            self._dirs[case] = d
        return PaperPlan(p, self._dirs[case])

    def __iter__(self) -> Iterator[int]:
        return iter(PAPER_CASES)

    def __len__(self) -> int:
        return len(PAPER_CASES)


@pytest.fixture(scope="session")
def paper_plans(tmp_path_factory: pytest.TempPathFactory) -> PaperPlans:
    """The paper's plans, shared by every module (see :class:`PaperPlans`)."""
    return PaperPlans(tmp_path_factory)


@pytest.hookimpl(tryfirst=True)  # before ``-m`` deselects
def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """A test that uses ``paper_plans`` runs full 200-generation plans: slow."""
    for item in items:
        if "paper_plans" in getattr(item, "fixturenames", ()):
            item.add_marker(pytest.mark.slow)


def quick_plan_dir(tmp_path_factory: pytest.TempPathFactory, scenario: str, tag: str) -> Path:
    """``missions/<scenario>`` planned with 5 generations (a second, not the full run), no images,
    into a new plan directory: its missions are real."""
    import warnings

    from uavmission.pipeline import write_plan_dir
    from uavmission.planner.run import plan
    from uavmission.scenario import load_scenario, resolve

    sc = resolve(load_scenario(Path(__file__).resolve().parent.parent / "missions" / scenario))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        p = plan(sc, generations=5)
    d = tmp_path_factory.mktemp(tag) / "plan"
    write_plan_dir(p, d, images=False)
    return d


@pytest.fixture(scope="session")
def quick_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """paper-case1 planned with 5 generations, no images (:func:`quick_plan_dir`)."""
    return quick_plan_dir(tmp_path_factory, "paper-case1.toml", "quick")


def pytest_sessionstart(session) -> None:
    """Build (or load) the planner's ahead-of-time kernels once, before any
    test: on a fresh machine the first build takes 20-40 s, which would
    otherwise land inside whichever test plans first (and its time limits)."""
    from uavmission import _compiled

    _compiled.ensure_loaded()
