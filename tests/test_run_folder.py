"""Run folders that survive their users: the writer's lock, metrics cut short by a crash,
unreadable configurations and run folders that cannot be created."""

import ast
import errno
import importlib.util
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

import fitjax
from fitjax import runs


def _load_folder():
    """fitjax.runs.folder, loaded from its file: it needs nothing of JAX, and so these tests
    (and the lock-holding process below) need neither the rest of fitjax.runs nor its imports."""
    path = os.path.join(os.path.dirname(fitjax.__file__), "runs", "folder.py")
    spec = importlib.util.spec_from_file_location("run_folder_under_test", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


folder = _load_folder()
RunFolderError = folder.RunFolderError
append_metrics = folder.append_metrics
lock_run = folder.lock_run
prepare_run_dir = folder.prepare_run_dir
read_metrics = folder.read_metrics
read_run_config = folder.read_run_config
repair_metrics = folder.repair_metrics
truncate_metrics = folder.truncate_metrics
write_json_atomic = folder.write_json_atomic

# A process that takes the lock on a run folder, says so by creating READY, and holds it
# until RELEASE exists. It loads folder.py from its file: no JAX to import, so it starts fast.
HOLDER = textwrap.dedent(
    """
    import importlib.util, os, sys, time
    spec = importlib.util.spec_from_file_location("run_folder_under_test", sys.argv[1])
    folder = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(folder)
    run_dir, ready, release = sys.argv[2:5]
    with folder.lock_run(run_dir):
        open(ready, "w").close()
        deadline = time.monotonic() + 60
        while not os.path.exists(release) and time.monotonic() < deadline:
            time.sleep(0.02)
    """
)


def _start_holder(run_dir, tmp_path):
    ready, release = tmp_path / "ready", tmp_path / "release"
    proc = subprocess.Popen([sys.executable, "-c", HOLDER, folder.__file__, str(run_dir), str(ready), str(release)])
    deadline = time.monotonic() + 30
    while not ready.exists():
        if proc.poll() is not None or time.monotonic() > deadline:
            proc.kill()
            pytest.fail(f"the lock-holding process did not start (exit status {proc.poll()})")
        time.sleep(0.02)
    return proc, release


def _rows(n, start=1):
    return [{"iteration": i, "learner_return": float(i)} for i in range(start, start + n)]


def _metrics_path(run_dir):
    return os.path.join(run_dir, folder.METRICS_FILE)


# --- the lock ---------------------------------------------------------------------------


def test_lock_held_by_another_process_is_refused_at_once(tmp_path):
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    proc, release = _start_holder(run_dir, tmp_path)
    try:
        started = time.monotonic()
        with pytest.raises(RunFolderError) as err:
            with lock_run(str(run_dir)):
                pass
        assert time.monotonic() - started < 1.0  # refused, not waited for
        message = str(err.value)
        assert message.startswith(f"{str(run_dir)!r} is being written by another process (pid {proc.pid}")
        assert message.endswith("; wait for it to finish or use another --out")
        assert "\n" not in message
    finally:
        release.touch()
        proc.wait(timeout=30)
    assert proc.returncode == 0
    with lock_run(str(run_dir)):  # released when the holder finished
        pass


def test_lock_of_a_killed_process_does_not_block(tmp_path):
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    proc, release = _start_holder(run_dir, tmp_path)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)
    lock_file = run_dir / folder.LOCK_FILE
    assert lock_file.read_text().split()[0] == str(proc.pid)  # the dead holder's note is still there
    with lock_run(str(run_dir)) as path:
        assert path == str(lock_file)
        assert lock_file.read_text().split()[0] == str(os.getpid())


def test_second_lock_in_the_same_process_is_refused(tmp_path):
    with lock_run(str(tmp_path)):
        with pytest.raises(RunFolderError, match=rf"\(pid {os.getpid()}\b.*use another --out$"):
            with lock_run(str(tmp_path)):
                pass
    with lock_run(str(tmp_path)):  # and the first was released on leaving
        pass


def test_lock_is_released_on_an_exception(tmp_path):
    with pytest.raises(KeyError):
        with lock_run(str(tmp_path)):
            raise KeyError("boom")
    with lock_run(str(tmp_path)):
        pass
    assert (tmp_path / folder.LOCK_FILE).read_text() == ""  # the holder's note is cleared on release


def test_lock_of_a_missing_folder(tmp_path):
    missing = str(tmp_path / "nope")
    with pytest.raises(RunFolderError, match=re.escape(f"cannot lock run folder {missing!r}: no such folder")):
        with lock_run(missing):
            pass
    assert not os.path.exists(missing)


# --- metrics cut short ------------------------------------------------------------------


def _with_partial_fifth_row(run_dir):
    append_metrics(run_dir, _rows(4))
    partial = b'{"iteration": 5, "learner_ret'
    with open(_metrics_path(run_dir), "ab") as f:
        f.write(partial)
    return len(partial)


def test_partial_last_line_reads_as_never_written(tmp_path):
    run_dir = str(tmp_path)
    _with_partial_fifth_row(run_dir)
    assert read_metrics(run_dir) == _rows(4)


def test_repair_then_append_gives_valid_rows(tmp_path):
    run_dir = str(tmp_path)
    dropped = _with_partial_fifth_row(run_dir)
    assert repair_metrics(run_dir) == dropped
    assert repair_metrics(run_dir) == 0
    append_metrics(run_dir, _rows(1, start=5))
    with open(_metrics_path(run_dir)) as f:
        lines = f.read().splitlines()
    assert [json.loads(line) for line in lines] == _rows(5)
    assert read_metrics(run_dir) == _rows(5)


def test_append_after_a_crash_never_glues_onto_the_partial_line(tmp_path):
    run_dir = str(tmp_path)
    _with_partial_fifth_row(run_dir)
    append_metrics(run_dir, _rows(2, start=5))  # no explicit repair
    assert read_metrics(run_dir) == _rows(6)


def test_whole_last_row_without_newline_is_kept(tmp_path):
    run_dir = str(tmp_path)
    with open(_metrics_path(run_dir), "w") as f:
        f.write("\n".join(json.dumps(r) for r in _rows(3)))
    assert read_metrics(run_dir) == _rows(3)
    assert repair_metrics(run_dir) == 0
    append_metrics(run_dir, _rows(1, start=4))
    assert read_metrics(run_dir) == _rows(4)


def test_corrupt_middle_line_still_raises_naming_file_and_line(tmp_path):
    run_dir = str(tmp_path)
    append_metrics(run_dir, _rows(2))
    with open(_metrics_path(run_dir), "a") as f:
        f.write('{"iteration": 3, "lea\n')
    append_metrics(run_dir, _rows(2, start=4))
    with pytest.raises(RunFolderError, match="^" + re.escape(_metrics_path(run_dir)) + ":3: corrupt metrics line"):
        read_metrics(run_dir)
    assert repair_metrics(run_dir) == 0  # only a partial last line is repaired
    with pytest.raises(RunFolderError, match=":3: corrupt"):
        truncate_metrics(run_dir, 2)


def test_complete_last_line_that_is_not_json_raises(tmp_path):
    run_dir = str(tmp_path)
    append_metrics(run_dir, _rows(2))
    with open(_metrics_path(run_dir), "a") as f:
        f.write("not json\n")
    with pytest.raises(RunFolderError, match=":3: corrupt metrics line") as err:
        read_metrics(run_dir)
    assert isinstance(err.value, ValueError)


def test_a_line_that_is_json_but_not_a_row_raises(tmp_path):
    run_dir = str(tmp_path)
    with open(_metrics_path(run_dir), "w") as f:
        f.write('{"iteration": 1}\n[1, 2]\n')
    with pytest.raises(RunFolderError, match=r":2: corrupt metrics line \(a JSON list, not an object\)"):
        read_metrics(run_dir)


def test_missing_metrics_file(tmp_path):
    with pytest.raises(FileNotFoundError, match="no metrics.jsonl"):
        read_metrics(str(tmp_path))
    assert repair_metrics(str(tmp_path)) == 0


def test_truncate_metrics_reads_past_a_partial_line(tmp_path):
    run_dir = str(tmp_path)
    _with_partial_fifth_row(run_dir)
    truncate_metrics(run_dir, 2)
    with open(_metrics_path(run_dir)) as f:
        assert f.read() == "".join(json.dumps(r) + "\n" for r in _rows(2))
    assert sorted(os.listdir(run_dir)) == [folder.METRICS_FILE]  # no temporary file left


def test_append_is_one_synced_write(tmp_path, monkeypatch):
    run_dir = str(tmp_path)
    append_metrics(run_dir, _rows(1))
    calls = []
    real_write, real_fsync = os.write, os.fsync
    monkeypatch.setattr(os, "write", lambda fd, data: calls.append("write") or real_write(fd, data))
    monkeypatch.setattr(os, "fsync", lambda fd: calls.append("fsync") or real_fsync(fd))
    append_metrics(run_dir, _rows(3, start=2))
    monkeypatch.undo()
    assert calls == ["write", "fsync"]
    assert read_metrics(run_dir) == _rows(4)


def test_append_of_an_unserializable_row_writes_nothing(tmp_path):
    run_dir = str(tmp_path)
    append_metrics(run_dir, _rows(1))
    with pytest.raises(TypeError):
        append_metrics(run_dir, [*_rows(1, start=2), {"iteration": 3, "bad": object()}])
    assert read_metrics(run_dir) == _rows(1)


# --- the run's configuration ------------------------------------------------------------


def _write_config(run_dir, text):
    with open(os.path.join(run_dir, folder.CONFIG_FILE), "w") as f:
        f.write(text)
    return os.path.join(run_dir, folder.CONFIG_FILE)


def test_read_run_config(tmp_path):
    record = {"config": {"env": "reacher", "iterations": 3}, "seed": 7, "extended_from": [2]}
    _write_config(tmp_path, json.dumps(record))
    assert read_run_config(str(tmp_path)) == record


def test_missing_config_is_not_a_run_folder(tmp_path):
    run_dir = str(tmp_path)
    with pytest.raises(RunFolderError) as err:
        read_run_config(run_dir)
    assert str(err.value) == f"{run_dir!r} is not a run folder (missing config.json)"


def test_garbage_config_names_the_file(tmp_path):
    path = _write_config(tmp_path, '{"config": {"env": "reacher"},\n  "seed": 0,, }')
    with pytest.raises(RunFolderError) as err:
        read_run_config(str(tmp_path))
    message = str(err.value)
    assert message.startswith(f"{path}: not valid JSON (line 2, column 13): ")
    assert message.endswith("; the run's configuration is unreadable")
    assert "\n" not in message


def test_config_without_its_keys(tmp_path):
    path = _write_config(tmp_path, '{"env": "reacher"}')
    with pytest.raises(RunFolderError, match="^" + re.escape(f"{path}: missing 'config' and 'seed'")):
        read_run_config(str(tmp_path))
    _write_config(tmp_path, '{"config": {}}')
    with pytest.raises(RunFolderError, match="^" + re.escape(f"{path}: missing 'seed'")):
        read_run_config(str(tmp_path))
    _write_config(tmp_path, "[1, 2]")
    with pytest.raises(RunFolderError, match="^" + re.escape(f"{path}: a JSON list, not an object")):
        read_run_config(str(tmp_path))
    _write_config(tmp_path, '{"config": {}, "seed": "7"}')
    with pytest.raises(RunFolderError, match="^" + re.escape(f"{path}: 'seed' is '7', not an integer")):
        read_run_config(str(tmp_path))


def test_write_json_atomic(tmp_path):
    path = str(tmp_path / "summary.json")
    write_json_atomic(path, {"b": 1, "a": [1, 2]})
    write_json_atomic(path, {"b": 2, "a": 1}, sort_keys=True)
    with open(path) as f:
        text = f.read()
    assert json.loads(text) == {"a": 1, "b": 2}
    assert text.index('"a"') < text.index('"b"')
    with pytest.raises(TypeError):  # not JSON: the old file stays whole
        write_json_atomic(path, {"bad": object()})
    with open(path) as f:
        assert json.load(f) == {"a": 1, "b": 2}
    assert os.listdir(tmp_path) == ["summary.json"]


# --- creating a run folder ----------------------------------------------------------------


def test_prepare_run_dir_creates_parents(tmp_path):
    path = str(tmp_path / "a" / "b" / "run")
    assert prepare_run_dir(path) == path
    assert os.path.isdir(path)
    assert prepare_run_dir(path) == path  # already there: fine


def test_prepare_run_dir_under_a_regular_file(tmp_path):
    somefile = tmp_path / "somefile"
    somefile.write_text("not a folder")
    path = str(somefile / "deeper" / "run")
    with pytest.raises(RunFolderError) as err:
        prepare_run_dir(path)
    assert str(err.value) == f"cannot create run folder {path!r}: {str(somefile)!r} is a file"
    with pytest.raises(RunFolderError) as err:
        prepare_run_dir(str(somefile))
    assert str(err.value) == f"cannot create run folder {str(somefile)!r}: {str(somefile)!r} is a file"


def test_prepare_run_dir_without_permission(tmp_path, monkeypatch):
    path = str(tmp_path / "locked" / "run")

    def refuse(name, *args, **kwargs):
        raise PermissionError(errno.EACCES, "Permission denied", name)

    monkeypatch.setattr(os, "makedirs", refuse)  # running as root, a chmod would not refuse
    with pytest.raises(RunFolderError) as err:
        prepare_run_dir(path)
    assert str(err.value) == f"cannot create run folder {path!r}: permission denied in {str(tmp_path / 'locked')!r}"


def test_fitjax_runs_exports_them():
    with open(os.path.join(os.path.dirname(fitjax.__file__), "runs", "__init__.py")) as f:
        tree = ast.parse(f.read())
    assigns = [n for n in tree.body if isinstance(n, ast.Assign) and isinstance(n.targets[0], ast.Name)]
    (exported,) = [n.value for n in assigns if n.targets[0].id == "__all__"]
    names = set(ast.literal_eval(exported))
    new = {"RunFolderError", "LOCK_FILE", "lock_run", "prepare_run_dir", "read_run_config", "repair_metrics"}
    assert new | {"write_json_atomic"} <= names
    elsewhere = {"restore_run", "frozen_from_run", "train", "TrainError", "seed_folders", "ProgramCache"}
    assert all(hasattr(folder, name) for name in names - elsewhere)


# ---------------------------------------------------------------- run-folder records and plots


def test_a_resume_is_recorded_and_never_mixes_algorithm_versions(tmp_path):
    run = str(tmp_path)
    started = {**runs.versions(), "jax": "0.0.1"}
    with open(os.path.join(run, "versions.json"), "w") as f:
        json.dump(started, f)
    entry = runs.record_resume(run, 30)
    assert entry["at_iteration"] == 30 and entry["jax"] == runs.versions()["jax"]  # what changed
    entry = runs.record_resume(run, 60)
    with open(os.path.join(run, "versions.json")) as f:
        saved = json.load(f)
    assert saved["jax"] == "0.0.1"  # the top level stays what the run started with
    assert [r["at_iteration"] for r in saved["resumed"]] == [30, 60]
    with open(os.path.join(run, "versions.json"), "w") as f:
        json.dump({**started, "fitjax-algorithm": "1"}, f)
    with pytest.raises(ValueError, match="algorithm version 1"):
        runs.record_resume(run, 90)


def test_summarize_returns():
    rows = [
        {"iteration": 1, "learner_return": -150.0, "supervisor_return": None},
        {"iteration": 2, "learner_return": -90.0, "supervisor_return": -60.0},
        {"iteration": 3, "learner_return": -100.0, "supervisor_return": float("nan")},
    ]
    assert runs.summarize_returns(rows, "learner_return", last=2) == (
        "learner_return: iteration 1 -150.0 -> mean of the last 2 evaluated -95.0 (best -90.0 at iteration 2)"
    )
    assert runs.summarize_returns(rows, "supervisor_return").startswith("supervisor_return: iteration 2 -60.0")
    assert runs.summarize_returns(rows, "pets_return") is None


def test_return_on_first_episodes_is_the_learner_on_mpcs_goals():
    row = {"learner_episode_returns": [-10.0, -20.0, -30.0, -1.0, -1.0], "pets_episode_returns": [-5.0, None]}
    assert runs.return_on_first_episodes(row, "learner", 3) == -20.0
    assert runs.return_on_first_episodes(row, "learner", 6) is None  # fewer episodes than asked
    assert runs.return_on_first_episodes(row, "pets", 2) is None  # a missing (NaN) episode
    assert runs.return_on_first_episodes(row, "supervisor", 1) is None  # not evaluated


def test_plot_axis_ignores_rare_blowups():
    from fitjax.runs.plotting import robust_lower_limit

    returns = [-150.0, -120.0, -4000.0] + [-60.0 + 5 * np.sin(i) for i in range(30)]
    floor = robust_lower_limit(returns)
    assert floor is not None and -4000.0 < floor < -150.0
    assert robust_lower_limit([-60.0 + i for i in range(30)]) is None  # nothing far out
    assert robust_lower_limit([-1.0, -4000.0]) is None  # too few points to judge


def _git(cwd, *argv):
    import subprocess

    return subprocess.run(
        ["git", "-c", "user.name=t", "-c", "user.email=t@t", *argv], cwd=cwd, check=True, capture_output=True, text=True
    ).stdout.strip()


def test_versions_record_the_cpu(tmp_path):
    """Wall-clock from two CPUs does not compare: every run records its CPU model and the
    features XLA/oneDNN can use, from /proc/cpuinfo (unknown where there is none)."""
    from fitjax.runs.folder import cpu_identity

    info = tmp_path / "cpuinfo"
    info.write_text(
        "processor\t: 0\nmodel name\t: Intel(R) Xeon(R) Processor @ 2.60GHz\n"
        "flags\t\t: fpu avx2 avx512f amx_tile amx_bf16\n"
        "\nprocessor\t: 1\nmodel name\t: other\nflags\t\t: fpu\n"
    )
    assert cpu_identity(str(info)) == {
        "cpu_model": "Intel(R) Xeon(R) Processor @ 2.60GHz",
        "cpu_features": "avx2 avx512f amx_tile amx_bf16",
    }
    info.write_text("model name\t: Old\nflags\t\t: fpu sse2\n")
    assert cpu_identity(str(info))["cpu_features"].startswith("none of avx2")
    assert cpu_identity(str(tmp_path / "missing")) == {"cpu_model": "unknown", "cpu_features": "unknown"}
    assert {"cpu_model", "cpu_features"} <= set(runs.versions())


def test_versions_record_the_git_commit_and_never_fail(tmp_path, monkeypatch):
    import subprocess

    got = runs.versions()
    assert "jax" in got and got["fitjax-tree"] in ("clean", "dirty", "unknown")
    if shutil.which("git") is None:
        pytest.skip("git is not installed")
    here = subprocess.run(
        ["git", "-C", os.path.dirname(runs.__file__), "rev-parse", "HEAD"], capture_output=True, text=True
    )
    if here.returncode == 0:
        assert got["fitjax-commit"] == here.stdout.strip()

    pkg = tmp_path / "repo" / "fitjax"
    pkg.mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    _git(pkg, "init", "-q")
    _git(pkg, "add", "__init__.py")
    _git(pkg, "commit", "-q", "-m", "x")
    sha = _git(pkg, "rev-parse", "HEAD")
    assert runs.git_state(str(pkg)) == {"fitjax-commit": sha, "fitjax-tree": "clean"}
    (pkg / "results.json").write_text("{}")  # untracked: what a study writes as it runs
    assert runs.git_state(str(pkg)) == {"fitjax-commit": sha, "fitjax-tree": "clean"}
    (pkg / "__init__.py").write_text("x = 1\n")
    assert runs.git_state(str(pkg)) == {"fitjax-commit": sha, "fitjax-tree": "dirty"}

    unknown = {"fitjax-commit": "unknown", "fitjax-tree": "unknown"}
    plain = tmp_path / "plain"  # not a checkout
    plain.mkdir()
    (plain / "__init__.py").write_text("")
    assert runs.git_state(str(plain)) == unknown
    inside = pkg.parent / "venv" / "fitjax"  # an installed copy, untracked, inside a checkout
    inside.mkdir(parents=True)
    (inside / "__init__.py").write_text("")
    assert runs.git_state(str(inside)) == unknown
    monkeypatch.setenv("PATH", str(tmp_path / "no-bin"))  # git missing
    assert runs.git_state(str(pkg)) == unknown
    assert runs.versions()["fitjax-commit"] == "unknown"
