"""``pneuwrex reproduce [--out DIR] [--quick]``: the paper's section 4 on the simulated rig.

Runs every experiment (Figs. 10-15, leakage adaptation, valve characterization,
compliance, the impairment map, and in the full run a harsher-rig sweep), writes the
figures, ``metrics.json`` and ``report.md`` to ``--out`` and prints a one-line JSON
summary. Exits 0 when every claim held, 1 when one did not.
"""

from __future__ import annotations

from control.experiments.report import add_arguments, main

__all__ = ["add_arguments", "main"]
