"""Floor 2: one episode of a policy on an env (:mod:`~wipcart.evaluation.rollout`) and the
metrics of that episode (:mod:`~wipcart.evaluation.metrics`).

Training (learning curves), calibration (tuning) and the benchmark harness all
judge an episode with these two modules, so they judge it the same way.
"""
