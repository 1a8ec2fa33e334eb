"""Studies: sweeps and Monte Carlo over the specs, run in chunks, resumable, on local
processes or a Dask cluster (README.md, "Studies").

* :mod:`~afc_mj.study.spec`: the study file and its expansion into runs;
* :mod:`~afc_mj.study.runner`: chunks (pure functions of specs, ids and seeds) and executors;
* :mod:`~afc_mj.study.results`: the folder, the table (atomic writes, resume);
* :mod:`~afc_mj.study.summary`: statistics per group and figures;
* :mod:`~afc_mj.study.cli_study`: ``afc-mj study`` (:func:`add_study_parser`, :func:`study_command`).
"""

from .cli_study import add_study_parser, bundled_studies, study_command
from .execute import StudyResult, run_study
from .spec import Study, StudyRun, expand, load_study, select

__all__ = ["Study", "StudyResult", "StudyRun", "add_study_parser", "bundled_studies", "expand",
           "load_study", "run_study", "select", "study_command"]
