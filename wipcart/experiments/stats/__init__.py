"""Statistics of paired episodes (``paired``) and across training seeds (``seeds``), their
intervals all drawn by one bootstrap engine (``resampling``, on scipy.stats.bootstrap)."""
