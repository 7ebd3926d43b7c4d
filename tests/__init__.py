"""wipcart test suite."""
