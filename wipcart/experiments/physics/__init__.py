"""The physics convergence study (``wipcart physics-check``)."""
