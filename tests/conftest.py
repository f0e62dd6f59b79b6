import sys
import tempfile
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).parent))
torch.set_num_threads(min(2, torch.get_num_threads()))

try:  # hypothesis keeps caches in ./.hypothesis; tests write only to temporary folders
    from hypothesis.configuration import set_hypothesis_home_dir

    set_hypothesis_home_dir(tempfile.mkdtemp(prefix="tgo-hypothesis-"))
except ImportError:
    pass
