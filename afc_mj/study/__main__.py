"""``python -m afc_mj.study STUDY.toml --out DIR ...``: the ``afc-mj study`` command."""

import sys

from .cli_study import main

sys.exit(main())
