"""``python -m pkm_control.tools.send``: the same as the ``pkm-send`` console script."""

import sys

from pkm_control.tools.send.cli import main

if __name__ == '__main__':  # not when a tool walks the package's modules
    sys.exit(main())
