import os
import sys

import torch

# Tests import small local helpers (parity_weights, _helpers_io, ...) by module name.
sys.path.insert(0, os.path.dirname(__file__))
torch.set_num_threads(min(2, os.cpu_count() or 1))
