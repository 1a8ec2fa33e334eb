"""Run every controller on the two plants beyond the paper: the three-link arm on a circle
and the differential-drive robot (models/three_link_arm, models/diff_drive).

Same as ``afc-mj run --plant three_link_arm --controller all`` and the same for
``diff_drive``; writes recordings, figures and a metrics table per plant.

    python experiments/plants.py --out results [--duration 20] [--no-plots]
"""

import sys

from afc_mj.cli import main

if __name__ == "__main__":
    for plant in ("three_link_arm", "diff_drive"):
        code = main(["run", "--plant", plant, "--controller", "all", *sys.argv[1:]])
        if code:
            sys.exit(code)
