"""Floor 3: what needs the simulator to make a controller, handed to the controllers as arrays.

- :mod:`~wipcart.calibration.identify`: the paper's identification of ``D`` by
  experiment, run in the simulator (``wipcart identify``);
- :mod:`~wipcart.calibration.factory`: :func:`controller` builds a named baseline for an
  env, from the shipped calibration when it matches the env's robot, else by
  identifying anew.
"""
