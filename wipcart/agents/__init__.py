"""Learned controllers: residual composition, SB3 training, loading saved policies."""
