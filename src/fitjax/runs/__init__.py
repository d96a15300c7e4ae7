"""A training run on disk: its folder (config, versions, metrics, summaries), Orbax
checkpoints, restoring (and extending) a run, optional loggers, plots of its curves, and the
driver that trains runs (:func:`train`).

The run-folder functions are re-exported here (``runs.read_metrics(run_dir)``); the rest live
in :mod:`fitjax.runs.checkpoint`, :mod:`fitjax.runs.restore`, :mod:`fitjax.runs.loggers` and
:mod:`fitjax.runs.plotting`."""

from fitjax.runs.driver import ProgramCache, TrainError, seed_folders, train
from fitjax.runs.folder import (
    CHECKPOINT_DIR,
    CONFIG_FILE,
    EVALUATED,
    LOCK_FILE,
    MACHINE_KEYS,
    METRICS_FILE,
    SUMMARY_FILE,
    VERSIONS_FILE,
    RunFolderError,
    append_metrics,
    final_evaluations,
    format_final,
    git_state,
    lock_run,
    machine_load,
    prepare_run_dir,
    read_metrics,
    read_run_config,
    record_resume,
    repair_metrics,
    return_on_first_episodes,
    run_summary,
    summarize_returns,
    to_python,
    truncate_metrics,
    versions,
    write_json_atomic,
    write_summary,
)
from fitjax.runs.restore import frozen_from_run, restore_run

__all__ = [
    "frozen_from_run",
    "ProgramCache",
    "TrainError",
    "seed_folders",
    "train",
    "CHECKPOINT_DIR",
    "CONFIG_FILE",
    "EVALUATED",
    "LOCK_FILE",
    "MACHINE_KEYS",
    "METRICS_FILE",
    "SUMMARY_FILE",
    "VERSIONS_FILE",
    "RunFolderError",
    "append_metrics",
    "final_evaluations",
    "format_final",
    "git_state",
    "lock_run",
    "machine_load",
    "prepare_run_dir",
    "read_metrics",
    "read_run_config",
    "record_resume",
    "repair_metrics",
    "restore_run",
    "return_on_first_episodes",
    "run_summary",
    "summarize_returns",
    "to_python",
    "truncate_metrics",
    "versions",
    "write_json_atomic",
    "write_summary",
]
