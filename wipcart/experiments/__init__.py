"""Evaluation harness: running controllers over episodes and comparing their metrics."""
