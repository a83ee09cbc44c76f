"""``python -m monsterpp``: the same as the ``monsterpp`` console script."""

import sys

from .cli import main

sys.exit(main())
