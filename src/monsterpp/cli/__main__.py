"""``python -m monsterpp.cli``: the same as the ``monsterpp`` console script."""

import sys

from . import main

sys.exit(main())
