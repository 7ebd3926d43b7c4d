"""Throughput: env steps per second against a bare MuJoCo loop (``wipcart throughput``)."""
