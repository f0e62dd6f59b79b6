import atexit
import os
import shutil
import sys
import tempfile
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).parent))
torch.set_num_threads(min(2, torch.get_num_threads()))

# fitted body spheres are kept on disk (tgo.robot.spheres.fit_cache): in a temporary folder here
os.environ["TGO_CACHE_DIR"] = tempfile.mkdtemp(prefix="tgo-cache-")
atexit.register(shutil.rmtree, os.environ["TGO_CACHE_DIR"], ignore_errors=True)

try:  # hypothesis keeps caches in ./.hypothesis; tests write only to temporary folders
    from hypothesis.configuration import set_hypothesis_home_dir

    _home = tempfile.mkdtemp(prefix="tgo-hypothesis-")
    set_hypothesis_home_dir(_home)
    atexit.register(shutil.rmtree, _home, ignore_errors=True)  # removed when the test process ends
except ImportError:
    pass
