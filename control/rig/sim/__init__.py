"""The simulated Pneu-WREX: pneumatics, mechanics, patient, sensors, and the two benches.

Public API::

    SimConfig                      every plant parameter (params.py)
    CylinderBench(clock, config, seed)   kind "cylinder"
    ValveBench(clock, config, seed)      kind "valve_bench"
    bench_cases()                  timing cases for ``pneuwrex bench``

All three rigs implement :class:`control.rig.base.Rig`. See ``docs/simulated-rig.md``.
"""

from control.rig.sim.benches import CylinderBench, ValveBench
from control.rig.sim.params import SimConfig, parameter_table
from control.rig.sim.perf import bench_cases

__all__ = ["CylinderBench", "SimConfig", "ValveBench", "bench_cases", "parameter_table"]
