"""The paper's control laws: pure functions, NumPy in, NumPy out.

Nothing in this package reads a clock, starts a thread, touches a rig or does I/O.
"""
