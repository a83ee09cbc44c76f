"""``python -m monsterpp.train`` / ``torchrun --nproc_per_node N -m monsterpp.train --config ...``."""

import sys

from .cli import main

if __name__ == "__main__":
    sys.exit(main())
