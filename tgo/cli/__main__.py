"""``python -m tgo.cli``: the ``tgo`` command."""

import sys

from . import main

sys.exit(main())
