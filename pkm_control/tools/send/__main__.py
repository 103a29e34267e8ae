"""``python -m pkm_control.tools.send``: the same as the ``pkm-send`` console script."""

import sys

from pkm_control.tools.send.cli import main

sys.exit(main())
