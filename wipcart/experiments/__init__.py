"""Experiments on the envs and controllers, one subpackage per concept, in the order data
flows (each imports only those above it):

- :mod:`.stats`: statistics of paired episodes (``paired``) and across training seeds
  (``seeds``);
- :mod:`.benchmark`: controller specs, the paired harness, its result files, summary,
  figures, ``evaluate`` and the robustness grid;
- :mod:`.paper`: the paper's reproduction and its report;
- :mod:`.sweeps`: sweeps on Ray, their leaderboard and the shipping of a sweep's models;
- :mod:`.throughput`: env steps per second against a bare MuJoCo loop;
- :mod:`.physics`: the physics convergence study (its settings' figures and rates).
"""
