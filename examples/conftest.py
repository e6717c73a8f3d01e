"""Notebooks in this folder run as tests (nbmake): with small budgets, and without touching the saved outputs.

Every notebook reads ``R2R_NOTEBOOK_SMOKE``; ``"1"`` shrinks its budgets so that it runs in well under a minute.
The kernels nbmake starts inherit this process's environment. Set ``R2R_NOTEBOOK_SMOKE=0`` to run the full
budgets under pytest. nbmake never writes the executed notebooks back (unless given ``--overwrite``), so the
outputs committed in the ``.ipynb`` files stay as they are.
"""

import os

os.environ.setdefault("R2R_NOTEBOOK_SMOKE", "1")
