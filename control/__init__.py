"""Control software for the Pneu-WREX pneumatic arm orthosis.

Subpackages
-----------
laws
    The paper's control laws as pure functions (no clock, thread or I/O).
params
    Every physical constant, geometry value and gain, with units and sources.
rig
    The only code that knows what a rig is: the Rig interface, the simulated rig,
    the UDP driver for a real rig and its emulator.
"""

__version__ = "0.1.0"
