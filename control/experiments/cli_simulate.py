"""``pneuwrex simulate SCENARIO.toml [--json] [--out DIR]``: run one scenario.

Prints a JSON object ``{"scenario": ..., "metrics": ..., "events": n, "wall_s": ...}``
(indented, or on one line with ``--json``). With ``--out DIR`` also writes
``metrics.json``, ``series.npz`` (every recorded array) and ``overview.png``.
The scenario is validated in full before anything runs; a bad file exits with 2 and
a message naming the key.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

__all__ = ["add_arguments", "main"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``pneuwrex simulate``."""
    parser.add_argument("scenario", type=Path, help="scenario TOML file (docs/scenarios.md)")
    parser.add_argument("--json", action="store_true", help="print the result on one line")
    parser.add_argument("--out", type=Path, default=None,
                        help="directory for metrics.json, series.npz and overview.png")
    parser.add_argument("--progress", action="store_true", help="progress bar on stderr")


def main(args: argparse.Namespace) -> int:
    """Run ``pneuwrex simulate``; 0 on success, 2 on a bad scenario."""
    from control.experiments.report import jsonable
    from control.experiments.scenario import ScenarioError, load_scenario

    try:
        scenario = load_scenario(args.scenario)
    except (OSError, ScenarioError) as exc:
        print(f"pneuwrex simulate: {exc}", file=sys.stderr)
        return 2
    from control.experiments.runner import run_scenario

    result = run_scenario(scenario, progress=args.progress)
    out = {
        "scenario": scenario.as_dict(),
        "metrics": result.metrics,
        "events": len(result.events),
        "wall_s": result.wall_s,
    }
    if args.out is not None:
        from control.experiments.figures import plot_run

        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "metrics.json").write_text(json.dumps(jsonable(out), indent=2) + "\n",
                                               encoding="utf-8")
        np.savez_compressed(args.out / "series.npz", **result.series)
        plot_run(result, args.out / "overview.png")
        out["out"] = str(args.out)
    print(json.dumps(jsonable(out), indent=None if args.json else 2))
    return 0
