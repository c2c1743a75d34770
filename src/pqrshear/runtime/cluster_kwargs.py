"""The keyword arguments a configuration may give a cluster class: an allow-list, with types.

A configuration file is data, but many cluster arguments load or run code: ``preload``
(a file, module or URL run in the scheduler and every worker), ``plugins``,
``worker_class``, ``scheduler_kwargs`` / ``worker_kwargs`` (which carry ``preload`` too),
``security`` (files read as keys), ``scheduler_file`` (a file written), dask-jobqueue's
``job_script_prologue``, ``python``, ``shebang`` and ``job_extra_directives`` (lines of the
job script run by the shell).  Only the arguments reviewed below are accepted, each with
its type; any other is refused by name.  A string may not hold a line break or another
control character (one would start a new line of a job script).  Other clusters and
arguments remain possible through the Python API (an executor object).
"""

from __future__ import annotations

import numbers

from ..errors import ConfigError

__all__ = ["check_cluster_kwargs", "LOCAL_CLUSTER_KWARGS", "JOBQUEUE_KWARGS"]


def _is_int(v):
    return isinstance(v, numbers.Integral) and not isinstance(v, bool)


def _is_number(v):
    return isinstance(v, numbers.Real) and not isinstance(v, bool)


_INT = ("an integer", lambda v: _is_int(v) and v >= 0)
_BOOL = ("true or false", lambda v: isinstance(v, bool))
_STR = ("a string", lambda v: isinstance(v, str))
_OPT_STR = ("a string or null", lambda v: v is None or isinstance(v, str))
_SIZE = ("a size (number of bytes, or text like '4GB')",
         lambda v: (_is_number(v) and v >= 0) or isinstance(v, str))
_SECONDS = ("a duration (seconds, or text like '60s')",
            lambda v: (_is_number(v) and v >= 0) or isinstance(v, str))
_LOGS = ("a logging level (integer) or true/false",
         lambda v: isinstance(v, bool) or _is_int(v))
_PROTOCOL = ("one of 'tcp://', 'inproc://'", lambda v: v in ("tcp://", "inproc://", "tcp",
                                                            "inproc"))

#: ``distributed.LocalCluster``: argument -> (what it must be, test)
LOCAL_CLUSTER_KWARGS = {
    "n_workers": _INT, "threads_per_worker": _INT, "processes": _BOOL,
    "memory_limit": _SIZE, "dashboard_address": _OPT_STR, "host": _OPT_STR,
    "scheduler_port": _INT, "silence_logs": _LOGS, "protocol": _PROTOCOL,
    "interface": _OPT_STR, "name": _OPT_STR, "death_timeout": _SECONDS, "nanny": _BOOL,
}
#: the dask-jobqueue clusters (SLURM, PBS, SGE, LSF, HTCondor, Moab, OAR)
JOBQUEUE_KWARGS = {
    "cores": _INT, "memory": _SIZE, "processes": _INT, "n_workers": _INT,
    "queue": _OPT_STR, "account": _OPT_STR, "project": _OPT_STR, "walltime": _OPT_STR,
    "interface": _OPT_STR, "name": _OPT_STR, "job_name": _OPT_STR,
    "local_directory": _OPT_STR, "log_directory": _OPT_STR, "death_timeout": _SECONDS,
    "job_cpu": _INT, "job_mem": _OPT_STR, "resource_spec": _OPT_STR, "nanny": _BOOL,
    "silence_logs": _LOGS,
}

_REFUSED_WHY = {
    "preload": "runs a file, module or URL in the scheduler and every worker",
    "preload_argv": "arguments of a preload",
    "plugins": "objects whose code runs in the workers",
    "worker_class": "names a class to import and run",
    "scheduler_kwargs": "carries preload and other code-loading options",
    "worker_kwargs": "carries preload and other code-loading options",
    "scheduler_options": "carries preload and other code-loading options",
    "security": "reads key and certificate files",
    "scheduler_file": "writes a file",
    "job_script_prologue": "runs shell commands in every job",
    "env_extra": "runs shell commands in every job",
    "job_extra_directives": "adds lines to the job script",
    "job_extra": "adds lines to the job script",
    "job_directives_skip": "edits the job script",
    "python": "names the program every job runs",
    "shebang": "names the shell of the job script",
    "worker_extra_args": "passes options (such as --preload) to every worker",
    "extra": "passes options (such as --preload) to every worker",
    "worker_command": "names the program every job runs",
    "service_kwargs": "configures services that may load code",
    "services": "names services to import",
    "worker_services": "names services to import",
}


def _allowed_for(cls: str) -> dict:
    return LOCAL_CLUSTER_KWARGS if cls.endswith("LocalCluster") else JOBQUEUE_KWARGS


def check_cluster_kwargs(cls: str, kwargs, key: str = "run.cluster.kwargs") -> dict:
    """``kwargs`` if every argument is on the allow-list of ``cls`` with a value of its type.

    Raises
    ------
    ConfigError
        An argument not on the list (naming it, and why it is refused where it is known
        to load or run code), or a value of the wrong type or with control characters.
    """
    if kwargs is None:
        return {}
    if not isinstance(kwargs, dict):
        raise ConfigError(f"config key '{key}': must be a mapping; got {kwargs!r}",
                          value=kwargs, key=key)
    allowed = _allowed_for(cls)
    for name, value in kwargs.items():
        where = f"{key}.{name}"
        if name not in allowed:
            why = _REFUSED_WHY.get(name)
            reason = (f"it {why}, and a configuration file cannot run code" if why else
                      "it is not one of the arguments reviewed as data")
            raise ConfigError(
                f"config key '{where}': {cls} argument {name!r} is refused: {reason} "
                f"(allowed: {', '.join(sorted(allowed))}; other arguments: pass an executor "
                "through the Python API)", value=value, key=where)
        what, test = allowed[name]
        if not test(value):
            raise ConfigError(f"config key '{where}': must be {what}; got {value!r}",
                              value=value, key=where)
        if isinstance(value, str) and any(ord(c) < 32 or ord(c) == 127 for c in value):
            raise ConfigError(f"config key '{where}': must not hold line breaks or other "
                              f"control characters; got {value!r}", value=value, key=where)
    return dict(kwargs)
