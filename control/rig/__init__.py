"""Rigs: the only package that knows what a rig is.

:mod:`control.rig.base` defines the interface (``Rig``, ``Reading``, ``Command``) and a
``MockRig`` that mirrors commands; ``control.rig.sim`` is the simulated Pneu-WREX and its
benches; ``control.rig.udp`` drives a real rig through a hardware bridge.
"""

from control.rig.base import Command, MockRig, Reading, Rig, RigInfo, RigLostError, RigState

__all__ = ["Command", "MockRig", "Reading", "Rig", "RigInfo", "RigLostError", "RigState"]
