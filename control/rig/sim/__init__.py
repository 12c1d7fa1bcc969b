"""The simulated Pneu-WREX: pneumatics, mechanics, patient, sensors, and the two benches.

Public API::

    SimConfig                              every plant parameter (params.py)
    SimRig(clock, config=None, seed=0)     kind "arm": 4 cylinders, 8 chambers, a patient
    CylinderBench(clock, config, seed)     kind "cylinder": rod held, load cell
    ValveBench(clock, config, seed)        kind "valve_bench": Fig. 7, exhaust flow sensor
    Patient                                the simulated patient (SimRig.patient)
    bench_cases()                          timing cases for ``pneuwrex bench``
    parameter_table()                      markdown tables of every parameter

All three rigs implement :class:`control.rig.base.Rig`. See ``docs/simulated-rig.md``.
"""

from control.rig.sim.benches import CylinderBench, ValveBench
from control.rig.sim.params import SimConfig, parameter_table
from control.rig.sim.patient import Patient
from control.rig.sim.perf import bench_cases
from control.rig.sim.rig import SimRig

__all__ = [
    "CylinderBench",
    "Patient",
    "SimConfig",
    "SimRig",
    "ValveBench",
    "bench_cases",
    "parameter_table",
]
