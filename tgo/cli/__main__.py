"""``python -m tgo.cli``: the ``tgo`` command."""

import sys

from tgo.cli import main

sys.exit(main())
