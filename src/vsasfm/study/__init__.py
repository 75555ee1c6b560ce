"""Studies: sets of runs over run-configuration keys whose data generate a page of findings
(``vsasfm study NAME``, study files ``configs/studies/NAME.toml``).

:mod:`~vsasfm.study.spec` (the file) < :mod:`~vsasfm.study.analysis` (numbers, tables,
figures from rows) < :mod:`~vsasfm.study.runner` (plan and execution) <
:mod:`~vsasfm.study.report` (data on disk, the page) < :mod:`~vsasfm.study.driver`.
"""

from .driver import report_only, run_study
from .spec import Study, find_study, load_study

__all__ = ["Study", "find_study", "load_study", "report_only", "run_study"]
