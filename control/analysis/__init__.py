"""Offline analysis of recorded movements (pure NumPy): reach metrics."""

from control.analysis.reaching import ReachMetrics, ldlj, reach_metrics, sparc

__all__ = ["ReachMetrics", "ldlj", "reach_metrics", "sparc"]
