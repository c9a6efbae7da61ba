"""``python -m uvms_cosim``: the ``uvms-cosim`` command line."""

import sys

from .cli import main

sys.exit(main())
