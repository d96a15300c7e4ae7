"""A training run on disk: its folder (config, versions, metrics, summaries), Orbax
checkpoints, restoring (and extending) a run, optional loggers, and plots of its curves.

The run-folder functions are re-exported here (``runs.read_metrics(run_dir)``); the rest live
in :mod:`fitjax.runs.checkpoint`, :mod:`fitjax.runs.restore`, :mod:`fitjax.runs.loggers` and
:mod:`fitjax.runs.plotting`."""

from fitjax.runs.folder import (
    CHECKPOINT_DIR,
    CONFIG_FILE,
    EVALUATED,
    MACHINE_KEYS,
    METRICS_FILE,
    SUMMARY_FILE,
    VERSIONS_FILE,
    append_metrics,
    final_evaluations,
    format_final,
    git_state,
    machine_load,
    read_metrics,
    record_resume,
    return_on_first_episodes,
    run_summary,
    summarize_returns,
    to_python,
    truncate_metrics,
    versions,
    write_summary,
)
from fitjax.runs.restore import restore_run

__all__ = [
    "CHECKPOINT_DIR",
    "CONFIG_FILE",
    "EVALUATED",
    "MACHINE_KEYS",
    "METRICS_FILE",
    "SUMMARY_FILE",
    "VERSIONS_FILE",
    "append_metrics",
    "final_evaluations",
    "format_final",
    "git_state",
    "machine_load",
    "read_metrics",
    "record_resume",
    "restore_run",
    "return_on_first_episodes",
    "run_summary",
    "summarize_returns",
    "to_python",
    "truncate_metrics",
    "versions",
    "write_summary",
]
