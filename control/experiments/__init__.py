"""The paper's experiments (section 4) as scenarios, their metrics, figures and report.

Public API::

    load_scenario(path) -> Scenario      read and validate a scenario TOML (scenario.py)
    parse_scenario(mapping) -> Scenario  the same from nested mappings
    ScenarioError                        names the key at fault
    run_scenario(scenario) -> RunResult  run it on the simulated rig (runner.py)
    scenarios_dir() -> Path              the scenarios shipped with the package
    reproduce(out_dir, quick) -> dict    every experiment, figures, metrics.json, report.md

``pneuwrex simulate`` and ``pneuwrex reproduce`` are ``cli_simulate`` and
``cli_reproduce``. See ``docs/scenarios.md`` and ``docs/reproduction.md``.
"""

from __future__ import annotations

from pathlib import Path

from control.experiments.scenario import Scenario, ScenarioError, load_scenario, parse_scenario

__all__ = [
    "Scenario",
    "ScenarioError",
    "load_scenario",
    "parse_scenario",
    "reproduce",
    "run_scenario",
    "scenarios_dir",
]


def scenarios_dir() -> Path:
    """Directory of the scenario files shipped with the package."""
    return Path(__file__).resolve().parent / "scenarios"


def run_scenario(scenario: Scenario, progress: bool = False):
    """Run a scenario on the simulated rig (see :func:`control.experiments.runner.run_scenario`)."""
    from control.experiments.runner import run_scenario as _run

    return _run(scenario, progress=progress)


def reproduce(out_dir: str | Path, quick: bool = False, progress: bool = True,
              workers: int = 1) -> dict:
    """Every experiment of section 4 (see :func:`control.experiments.report.reproduce`)."""
    from control.experiments.report import reproduce as _reproduce

    return _reproduce(Path(out_dir), quick=quick, progress=progress, workers=workers)
