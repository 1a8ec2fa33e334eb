"""Reproduce Example 2 (Chang & Chen, Sec. VI): the vertical wheel rolling on a plane.

Cases 6 and 7 with the adaptive fuzzy law of Corollary 4.1 and the PD-only and regressor
baselines; writes recordings, Fig. 7(a)-(h), path and slip figures and the metrics table.
Same as ``afc-mj run example2``.

    python experiments/example2.py --out results [--duration 20] [--no-plots]
"""

import sys

from afc_mj.cli import main

if __name__ == "__main__":
    sys.exit(main(["run", "example2", *sys.argv[1:]]))
