"""The Meta-World grid's parts, run by ``benchmarks/metaworld_grid.py`` and reported by ``budget_grid.py``:
``variants`` (what a method name means), ``cells`` (one cell's run), ``plan`` (the queue file), ``budgets`` (each
task's budget), ``report`` and ``calibration`` (the 65k grid's)."""
