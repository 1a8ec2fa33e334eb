"""Reproduce Example 1 (Chang & Chen, Sec. VI): the two-link arm held on a circle.

Cases 1-5 and Case 2 on the perturbed surface; writes recordings, Fig. 5(a)-(k) and the
metrics table. Same as ``afc-mj run example1``.

    python experiments/example1.py --out results [--duration 20] [--no-plots]
"""

import sys

from afc_mj.cli import main

if __name__ == "__main__":
    sys.exit(main(["run", "example1", *sys.argv[1:]]))
