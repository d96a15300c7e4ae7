"""Optional loggers (fitjax.runs.loggers): TensorBoard event files read back, W&B through a stand-in,
clear errors when a package is missing, and train.py --logger end to end."""

import glob
import json
import math
import os
import struct
import subprocess
import sys
import types

import pytest

from fitjax import cli, runs
from fitjax.runs import loggers

SMALL = ["--env", "toy_env:PointMass", "--preset", "smoke", "--env-option", "horizon=8", "--eval-every", "2", "--quiet"]


def _events(run_dir):
    """Every event in the run folder's TensorBoard files, as ``(file, Event)``, in order."""
    from tensorboardX.proto import event_pb2

    out = []
    for path in sorted(glob.glob(os.path.join(run_dir, "events.out.tfevents.*"))):
        with open(path, "rb") as f:
            data = f.read()
        pos = 0
        while pos < len(data):  # TFRecord: length, crc, payload, crc
            (n,) = struct.unpack("<Q", data[pos : pos + 8])
            event = event_pb2.Event()
            event.ParseFromString(data[pos + 12 : pos + 12 + n])
            out.append((path, event))
            pos += 12 + n + 4
    return out


def _scalars(run_dir):
    """``{tag: {step: value}}`` of every scalar summary in ``run_dir``."""
    got = {}
    for _, event in _events(run_dir):
        for v in event.summary.value:
            if v.WhichOneof("value") == "simple_value":
                got.setdefault(v.tag, {})[event.step] = v.simple_value
    return got


def _png(path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(2, 1.5), dpi=50)
    ax.plot([0, 1], [1, 0])
    fig.savefig(path)
    plt.close(fig)
    return path


def test_scalars_keeps_finite_numbers_and_means_lists():
    row = {
        "iteration": 3,
        "learner_return": -12.5,
        "supervisor_return": None,
        "nonfinite": False,
        "per_episode": [1.0, None, 3.0],
        "empty": [None],
        "nan": float("nan"),
        "name": "x",
    }
    assert loggers.scalars(row) == {"iteration": 3.0, "learner_return": -12.5, "nonfinite": 0.0, "per_episode": 2.0}


def test_none_logger_does_nothing(tmp_path):
    logger = loggers.make_logger("none", str(tmp_path), {"seed": 0})
    logger.log_metrics(1, {"a": 1.0})
    logger.log_image("returns", "does-not-exist.png", 1)
    logger.close()
    assert os.listdir(tmp_path) == []


def test_unknown_and_missing_loggers_are_clear_errors(tmp_path, monkeypatch):
    with pytest.raises(ValueError, match="unknown logger 'csv'"):
        loggers.make_logger("csv", str(tmp_path), {})
    monkeypatch.setitem(sys.modules, "tensorboardX", None)  # as if not installed
    monkeypatch.setitem(sys.modules, "wandb", None)
    with pytest.raises(
        loggers.LoggerUnavailable,
        match=r"needs the tensorboardX package, which is not installed: "
        r"pip install 'fitjax\[tensorboard\]'",
    ):
        loggers.make_logger("tensorboard", str(tmp_path), {})
    with pytest.raises(loggers.LoggerUnavailable, match=r"pip install 'fitjax\[wandb\]'"):
        loggers.require("wandb")


def test_train_with_missing_logger_fails_before_any_work(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "tensorboardX", None)
    out = tmp_path / "run"
    argv = SMALL + ["--iterations", "1", "--out", str(out), "--logger", "tensorboard"]
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert "pip install 'fitjax[tensorboard]'" in err and "Traceback" not in err
    assert not out.exists()  # nothing written, so the same command works once installed


def test_importing_fitjax_never_imports_the_logger_packages():
    code = (
        "import sys; import fitjax, fitjax.runs.loggers, fitjax.cli; fitjax.cli.build_parser(); "
        "print(sorted(m for m in ('tensorboardX', 'wandb') if m in sys.modules))"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.strip().splitlines()[-1] == "[]"


def test_tensorboard_writes_scalars_config_and_image(tmp_path):
    pytest.importorskip("tensorboardX")
    run = str(tmp_path / "run")
    os.makedirs(run)
    config = {"config": {"env": "cartpole", "iterations": 2}, "seed": 7}
    logger = loggers.make_logger("tensorboard", run, config)
    logger.log_metrics(
        1,
        {
            "iteration": 1,
            "learner_return": -10.0,
            "model/train_loss": 0.5,
            "supervisor_return": None,
            "returns": [1.0, 3.0],
        },
    )
    logger.log_metrics(2, {"iteration": 2, "learner_return": -4.0, "model/train_loss": 0.25})
    logger.log_image("returns", _png(str(tmp_path / "returns.png")), 2)
    logger.close()

    scalars = _scalars(run)
    assert scalars["learner_return"] == {1: -10.0, 2: -4.0}
    assert scalars["model/train_loss"] == {1: 0.5, 2: 0.25}
    assert scalars["returns"] == {1: 2.0}
    assert "supervisor_return" not in scalars
    texts = [(e.step, v) for _, e in _events(run) for v in e.summary.value if v.tag.startswith("config")]
    assert len(texts) == 1
    assert '"seed": 7' in texts[0][1].tensor.string_val[0].decode()
    images = [
        (v.tag, e.step, v.image) for _, e in _events(run) for v in e.summary.value if v.WhichOneof("value") == "image"
    ]
    assert [(tag, step) for tag, step, _ in images] == [("returns", 2)]
    image = images[0][2]
    assert image.encoded_image_string.startswith(b"\x89PNG")
    assert (image.height, image.width) == (75, 100)

    # resuming from iteration 1: TensorBoard is told to drop the old events after it, and the
    # config is not written twice
    before = set(glob.glob(os.path.join(run, "events.out.tfevents.*")))
    logger = loggers.make_logger("tensorboard", run, config, resume_step=1)
    logger.log_metrics(2, {"learner_return": -3.0})
    logger.close()
    new = set(glob.glob(os.path.join(run, "events.out.tfevents.*"))) - before
    assert len(new) == 1
    events = [e for path, e in _events(run) if path in new]
    # the purge marker: a session start at iteration 2 (TensorBoard hides older steps >= 2)
    assert [e.step for e in events if e.HasField("session_log")] == [2]
    assert [v.simple_value for e in events for v in e.summary.value] == [-3.0]


def test_wandb_logger_runs_offline(tmp_path, monkeypatch):
    calls = []

    class Run:
        def log(self, data, step):
            calls.append(("log", data, step))

        def finish(self):
            calls.append(("finish",))

    fake = types.ModuleType("wandb")
    fake.init = lambda **kw: calls.append(("init", kw)) or Run()
    fake.Image = lambda path: ("image", path)
    monkeypatch.setitem(sys.modules, "wandb", fake)
    logger = loggers.make_logger("wandb", str(tmp_path / "run-a"), {"seed": 1}, resume_step=4)
    logger.log_metrics(5, {"learner_return": -2.0, "supervisor_return": None})
    logger.log_image("returns", "returns.png", 5)
    logger.close()
    assert calls[0] == (
        "init",
        {"mode": "offline", "dir": str(tmp_path / "run-a"), "name": "run-a-resumed-4", "config": {"seed": 1}},
    )
    assert calls[1:] == [
        ("log", {"learner_return": -2.0}, 5),
        ("log", {"returns": ("image", "returns.png")}, 5),
        ("finish",),
    ]


def test_train_logs_every_iteration_to_tensorboard(tmp_path):
    pytest.importorskip("tensorboardX")
    out = str(tmp_path / "run")
    # 4 iterations: the step test_cli's runs compile (the persistent compilation cache has it)
    assert cli.main(SMALL + ["--iterations", "4", "--out", out, "--logger", "tensorboard"]) == 0
    rows = runs.read_metrics(out)
    scalars = _scalars(out)
    assert len(rows) == 4
    for row in rows:  # every finite number of every metrics.jsonl row, at its iteration
        for key, value in row.items():
            if isinstance(value, (int, float)) and math.isfinite(value):
                assert scalars[key][row["iteration"]] == pytest.approx(float(value)), key
    assert sorted(scalars["seconds"]) == [1, 2, 3, 4] and scalars["learner_return"]
    assert any(v.tag == "returns" for _, e in _events(out) for v in e.summary.value)
    texts = [v for _, e in _events(out) for v in e.summary.value if v.tag.startswith("config")]
    with open(os.path.join(out, runs.CONFIG_FILE)) as f:
        saved = json.load(f)
    assert len(texts) == 1 and f'"seed": {saved["seed"]}' in texts[0].tensor.string_val[0].decode()
