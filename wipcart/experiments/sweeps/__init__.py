"""Sweeps of trainings and benchmarks on Ray, their leaderboard and shipped models."""
