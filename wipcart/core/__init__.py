"""Floor 0 of wipcart's import stairs: shared names and helpers that import nothing else of wipcart.

- :mod:`~wipcart.core.quantities`: gravity and the quantities derived from the robot's parameters;
- :mod:`~wipcart.core.observation`: the observation vector's names and indices;
- :mod:`~wipcart.core.checks`: ``check_choice`` and the one ``KEY=VALUE`` parser;
- :mod:`~wipcart.core.errors`: :class:`UsageError` (exit code 2 on the command line);
- :mod:`~wipcart.core.validation`: the config files' pydantic field types and their messages;
- :mod:`~wipcart.core.files`: atomic writes and JSON of numpy values;
- :mod:`~wipcart.core.progress`: the progress bar of every long job;
- :mod:`~wipcart.core.tables`: the Markdown tables of every report, the CLI's listings.

See docs/design.md, "Architecture", for what each floor may import.
"""
