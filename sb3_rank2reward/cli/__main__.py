"""``python -m sb3_rank2reward.cli``: the ``sb3-r2r`` command."""

import sys

from sb3_rank2reward.cli import main

sys.exit(main())
