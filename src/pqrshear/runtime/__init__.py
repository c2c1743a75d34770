"""The run layer shared by ``pqrshear run`` and ``pqrshear measure``.

:mod:`.executors` (in this process, local processes, Dask), :mod:`.driver` (the one loop:
submit, collect, checkpoint, Ctrl-C), :mod:`.workdir` (lock, manifest, verified done
set) and :mod:`.progress` (a bar on a terminal, plain lines in logs).  The science code
never imports this package; campaigns and measurements do.
"""

from .driver import drive
from .executors import (
    ALLOWED_CLUSTERS,
    DaskExecutor,
    ProcessExecutor,
    SerialExecutor,
    default_workers,
    make_executor,
)
from .progress import Progress
from .workdir import WorkDir

__all__ = ["drive", "make_executor", "SerialExecutor", "ProcessExecutor", "DaskExecutor",
           "default_workers", "ALLOWED_CLUSTERS", "Progress", "WorkDir"]
