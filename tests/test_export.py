"""The exported policy (numpy loader, ONNX) computes what the learner's ``act`` computes."""

import dataclasses
import json
import os
import subprocess
import sys
import types

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from fitjax import export
from fitjax.algorithms.config import make_config
from fitjax.core.buffer import buffer_add, buffer_init
from fitjax.learners import LearnerConfig, make_learner

O, A = 5, 3
LOW = np.array([-1.0, -0.5, -2.0], np.float32)
HIGH = np.array([1.0, 0.5, 2.0], np.float32)
CONFIGS = {
    "linear": LearnerConfig(kind="linear"),
    "mlp": LearnerConfig(kind="mlp", hidden_sizes=(8, 6), epochs=20, batch_size=16, learning_rate=1e-2),
}


def _buffer(obs, label):
    buf = buffer_init(obs.shape[0] + 7, {"obs": jnp.zeros(O), "label": jnp.zeros(A)})
    return buffer_add(buf, {"obs": jnp.asarray(obs), "label": jnp.asarray(label)})


def _fitted(kind):
    """``(learner, params)`` fitted on small random data whose labels often leave the bounds."""
    rng = np.random.default_rng(0)
    obs = (rng.normal(size=(64, O)) * [1.0, 3.0, 0.5, 2.0, 1.0] + 0.5).astype(np.float32)
    label = (obs @ rng.normal(size=(O, A)) + [0.3, -0.2, 0.0]).astype(np.float32)
    learner = make_learner(CONFIGS[kind], O, A, LOW, HIGH)
    state, _ = jax.jit(learner.fit)(learner.init(jax.random.PRNGKey(0)), _buffer(obs, label), jax.random.PRNGKey(1))
    return learner, state.params


def _observations():
    """Observations that reach inside and beyond the action bounds (clip active)."""
    rng = np.random.default_rng(1)
    return (rng.normal(size=(200, O)) * 4.0).astype(np.float32)


def _act(learner, params, obs):
    return np.asarray(jax.vmap(lambda o: learner.act(params, o, jax.random.PRNGKey(0)))(jnp.asarray(obs)))


def _load(path):
    """``load_policy.load`` imported from the exported file."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("exported_load_policy", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.load


@pytest.fixture(scope="module", params=sorted(CONFIGS))
def exported(request, tmp_path_factory):
    """``(kind, learner, params, written paths)``, with ONNX when onnx is installed."""
    kind = request.param
    learner, params = _fitted(kind)
    has_onnx = True
    try:
        import onnx  # noqa: F401
    except ImportError:
        has_onnx = False
    out = tmp_path_factory.mktemp(f"export_{kind}")
    written = export.export_policy(CONFIGS[kind], params, LOW, HIGH, str(out), onnx=has_onnx)
    return kind, learner, params, written


def test_numpy_policy_matches_act_batched_and_unbatched(exported):
    kind, learner, params, written = exported
    obs = _observations()
    expected = _act(learner, params, obs)
    clipped = (expected == LOW) | (expected == HIGH)
    assert clipped.any() and not clipped.all(), "the observations should hit the clip only sometimes"
    policy = _load(written["loader"])(written["npz"])
    batched = policy(obs)
    assert batched.shape == (len(obs), A) and batched.dtype == np.float32
    np.testing.assert_allclose(batched, expected, atol=1e-5)
    single = policy(obs[3])
    assert single.shape == (A,)
    np.testing.assert_allclose(single, expected[3], atol=1e-5)
    np.testing.assert_allclose(policy(obs.reshape(4, 50, O)), expected.reshape(4, 50, A), atol=1e-5)
    assert policy.metadata["kind"] == kind
    assert (policy.metadata["obs_size"], policy.metadata["action_size"]) == (O, A)
    assert policy.metadata["num_layers"] == (1 if kind == "linear" else 3)


def test_npz_holds_float32_arrays_and_metadata(exported):
    kind, _, _, written = exported
    with np.load(written["npz"]) as f:
        meta = json.loads(str(f["metadata"]))
        dtypes = {name: f[name].dtype for name in f.files if name != "metadata"}
    assert set(dtypes.values()) == {np.dtype(np.float32)}
    assert meta["kind"] == kind and meta["fitjax_version"] and meta["format"] == export.FORMAT


def test_onnx_policy_matches_act(exported):
    ort = pytest.importorskip("onnxruntime")
    kind, learner, params, written = exported
    options = ort.SessionOptions()
    options.intra_op_num_threads = 1
    session = ort.InferenceSession(written["onnx"], options, providers=["CPUExecutionProvider"])
    (inp,), (out,) = session.get_inputs(), session.get_outputs()
    assert (inp.name, out.name) == ("obs", "action")
    assert isinstance(inp.shape[0], str) and inp.shape[1] == O  # dynamic batch
    obs = _observations()
    expected = _act(learner, params, obs)
    np.testing.assert_allclose(session.run(None, {"obs": obs})[0], expected, atol=1e-5)
    np.testing.assert_allclose(session.run(None, {"obs": obs[:1]})[0], expected[:1], atol=1e-5)
    props = {p.key: p.value for p in __import__("onnx").load(written["onnx"]).metadata_props}
    assert json.loads(props["metadata"])["kind"] == kind


def test_loader_runs_without_jax(exported):
    _, learner, params, written = exported
    obs = _observations()[:4]
    script = (
        "import sys, numpy as np; sys.path.insert(0, sys.argv[1]); from load_policy import load; "
        "policy = load(); print(np.asarray(policy(np.array(eval(sys.argv[2]), np.float32))).tolist()); "
        "assert 'jax' not in sys.modules and 'fitjax' not in sys.modules, sorted(sys.modules)"
    )
    proc = subprocess.run(
        [sys.executable, "-c", script, os.path.dirname(written["loader"]), repr(obs.tolist())],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=os.path.dirname(written["loader"]),
    )
    assert proc.returncode == 0, proc.stderr
    np.testing.assert_allclose(np.array(json.loads(proc.stdout)), _act(learner, params, obs), atol=1e-5)


def test_unbounded_actions_and_mismatched_params(tmp_path):
    config = LearnerConfig(kind="mlp", hidden_sizes=(4,))
    learner = make_learner(config, O, A, -np.inf, np.inf)
    params = jax.tree.map(lambda x: x + 0.3, learner.init(jax.random.PRNGKey(0)).params)  # output layer != 0
    written = export.export_policy(config, params, -np.inf, np.inf, str(tmp_path), onnx=False)
    assert set(written) == {"npz", "loader"} and not os.path.exists(tmp_path / export.ONNX_FILE)
    obs = _observations()
    np.testing.assert_allclose(_load(written["loader"])(written["npz"])(obs), _act(learner, params, obs), atol=1e-5)
    with pytest.raises(ValueError, match="hidden sizes"):
        export.export_policy(LearnerConfig(kind="mlp"), params, -1.0, 1.0, str(tmp_path), onnx=False)
    with pytest.raises(ValueError, match="linear learner params"):
        export.export_policy(LearnerConfig(kind="linear"), params, -1.0, 1.0, str(tmp_path), onnx=False)


def test_missing_onnx_is_one_clear_line(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "onnx", None)  # import onnx raises ImportError
    _, params = _fitted("linear")
    with pytest.raises(export.OnnxMissingError, match=r"pip install 'fitjax\[onnx\]'") as err:
        export.export_policy(CONFIGS["linear"], params, LOW, HIGH, str(tmp_path / "out"))
    assert "\n" not in str(err.value)
    assert not os.path.exists(tmp_path / "out")  # nothing written


def _run_folder(path, algo):
    os.makedirs(path)
    cfg = make_config(env="reacher", preset="smoke", algo=algo)
    with open(os.path.join(path, "config.json"), "w") as f:
        json.dump({"config": dataclasses.asdict(cfg), "seed": 0}, f)
    return cfg


def test_export_run_refuses_pets_and_non_run_folders(tmp_path, capsys):
    _run_folder(tmp_path / "pets", "pets")
    with pytest.raises(ValueError, match="PETS run: it has no learner"):
        export.export_run(str(tmp_path / "pets"))
    with pytest.raises(FileNotFoundError, match="not a run folder"):
        export.export_run(str(tmp_path))
    for run in (tmp_path / "pets", tmp_path):
        assert export.main([str(run), "--no-onnx"]) == 2
        err = capsys.readouterr().err
        assert err.startswith("fitjax-export: error: ") and err.count("\n") == 1


def test_export_run_without_onnx_fails_before_restoring(tmp_path, monkeypatch, capsys):
    _run_folder(tmp_path / "run", "fit")
    monkeypatch.setitem(sys.modules, "onnx", None)
    monkeypatch.setattr(export.runs, "restore_run", lambda run_dir: pytest.fail("restored"))
    assert export.main([str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("fitjax-export: error: ONNX export needs") and "fitjax[onnx]" in err
    assert err.count("\n") == 1 and not os.path.exists(tmp_path / "run" / export.EXPORT_DIR)


def test_export_run_writes_the_restored_learner(tmp_path, monkeypatch, capsys):
    cfg = _run_folder(tmp_path / "run", "fit")
    learner, params = _fitted("linear")
    env = types.SimpleNamespace(action_low=LOW, action_high=HIGH)
    state = types.SimpleNamespace(learner=types.SimpleNamespace(params=params))
    monkeypatch.setattr(export.runs, "restore_run", lambda run_dir: (cfg, env, state, 7))
    assert export.main([str(tmp_path / "run"), "--no-onnx"]) == 0
    out = tmp_path / "run" / export.EXPORT_DIR
    assert str(out / export.NPZ_FILE) in capsys.readouterr().out
    policy = _load(str(out / export.LOADER_FILE))(str(out / export.NPZ_FILE))
    assert policy.metadata["iteration"] == 7 and policy.metadata["env"] == "reacher"
    obs = _observations()
    np.testing.assert_allclose(policy(obs), _act(learner, params, obs), atol=1e-5)
