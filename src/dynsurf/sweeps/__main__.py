"""``python -m dynsurf.sweeps SPEC [--out DIR] …``: the same as ``dynsurf sweep``."""

import sys

from dynsurf.sweeps.cli import main

if __name__ == "__main__":
    sys.exit(main())
