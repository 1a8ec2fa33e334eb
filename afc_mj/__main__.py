"""``python -m afc_mj ...`` is ``afc-mj ...`` (the same parser, the same exit statuses)."""

import sys

from .cli import main

if __name__ == "__main__":
    sys.exit(main())
