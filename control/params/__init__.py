"""One source of defaults: every physical constant, geometry value and gain.

Each submodule owns one domain and states the unit and the source of every value:

- :mod:`control.params.physical`: air, atmosphere, gravity, supply pressure.
- :mod:`control.params.geometry`: Appendix B points, cylinders, workspace, RBF grid.
- :mod:`control.params.gains`: estimator, position-law and force-law gains.

The simulated rig keeps its own plant parameters in :mod:`control.rig.sim.params`,
because a controller must never read the plant's true values.
"""
