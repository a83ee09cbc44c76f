import os
import sys

import torch

# Tests import their shared helpers as the package _support (tests/_support).
sys.path.insert(0, os.path.dirname(__file__))
# The cores shared among pytest-xdist's workers (scripts/test.sh runs two): more threads than cores make
# OpenMP's waiting threads spin on cores another worker needs.
torch.set_num_threads(max(1, min(2, os.cpu_count() or 1) // int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1"))))

# Every test on an empty machine state of its own, the user's folders checked untouched, --order.
from _support.hermetic import (  # noqa: E402,F401
    empty_machine_state,
    pytest_addoption,
    pytest_collection_modifyitems,
    pytest_configure,
    pytest_configure_node,
    pytest_report_header,
    pytest_sessionfinish,
    pytest_unconfigure,
)
