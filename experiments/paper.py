"""Reproduce both examples of the paper into one folder with one combined metrics table.

Same as ``afc-mj run paper``.

    python experiments/paper.py --out results [--duration 20] [--no-plots]
"""

import sys

from afc_mj.cli import main

if __name__ == "__main__":
    sys.exit(main(["run", "paper", *sys.argv[1:]]))
