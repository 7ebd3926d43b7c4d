"""The paired benchmark: controller specs, the harness, its files, summary and figures."""
