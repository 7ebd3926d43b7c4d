"""Statistics of paired episodes (``paired``) and across training seeds (``seeds``)."""
