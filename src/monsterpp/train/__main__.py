"""``python -m monsterpp.train`` / ``torchrun --nproc_per_node N -m monsterpp.train --config ...``: an entry
point into the command line (:func:`monsterpp.cli.train.main`)."""

import sys

if __name__ == "__main__":
    from monsterpp.cli.train import main

    sys.exit(main())
