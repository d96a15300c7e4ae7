"""Deploy a trained learner as a standalone policy: numpy arrays, a numpy-only loader and ONNX.

``fitjax-export RUN [--out DIR] [--no-onnx]`` (or ``python -m fitjax.export``) restores a FIT
run folder's newest checkpoint and writes, into ``DIR`` (default ``RUN/export/``):

* ``policy.npz``: the learner's arrays as float32 and a JSON ``metadata`` string (kind, sizes,
  layer count, fitjax version);
* ``load_policy.py``: a loader that needs numpy only (no fitjax, no JAX):
  ``load("policy.npz")`` returns ``policy(obs[..., O]) -> action[..., A]``;
* ``policy.onnx`` (unless ``--no-onnx``; needs ``pip install 'fitjax[onnx]'``): the same
  function as an ONNX graph, input ``obs`` float32 ``[batch, O]``, output ``action``.

All three compute what the learner's ``act`` computes (linear and MLP alike)::

    action = clip(centre + half_range * net((obs - obs_mean) / obs_std), action_low, action_high)

where ``net`` is the affine layers with ReLU between them; for the linear learner ``net`` is
the single layer ``obs @ W.T + b``, with ``obs_mean = centre = 0`` and ``obs_std = half_range = 1``
(exact). A PETS run has no learner and cannot be exported.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

import numpy as np

import fitjax
from fitjax import runs
from fitjax.algorithms.config import RunConfig, config_from_dict
from fitjax.learners import LearnerConfig, action_scaling
from fitjax.runs.checkpoint import CheckpointError

NPZ_FILE = "policy.npz"
LOADER_FILE = "load_policy.py"
ONNX_FILE = "policy.onnx"
EXPORT_DIR = "export"  # default output folder inside a run folder
FORMAT = "fitjax-policy"
FORMAT_VERSION = 1
ONNX_OPSET = 17  # Sub/Div/MatMul/Add/Relu/Mul/Max/Min: old enough for any recent runtime
ONNX_IR_VERSION = 8  # what onnxruntime >= 1.19 reads

LOADER_SOURCE = '''"""A policy exported by fitjax (fitjax-export), in numpy alone: no fitjax or JAX needed.

    from load_policy import load
    policy = load("policy.npz")  # default: the policy.npz beside this file
    action = policy(obs)         # obs [..., O] -> action [..., A], float32

action = clip(centre + half_range * net((obs - obs_mean) / obs_std), action_low, action_high),
net = the affine layers w_i, b_i with ReLU between them.
"""

import json
import os

import numpy as np


def load(path=os.path.join(os.path.dirname(os.path.abspath(__file__)), "policy.npz")):
    """The policy stored in ``path``: ``policy(obs[..., O]) -> action[..., A]``."""
    with np.load(path) as f:
        p = {name: f[name] for name in f.files}
    meta = json.loads(str(p.pop("metadata")))
    layers = [(p[f"w{i}"], p[f"b{i}"]) for i in range(meta["num_layers"])]

    def policy(obs):
        h = (np.asarray(obs, np.float32) - p["obs_mean"]) / p["obs_std"]
        for i, (w, b) in enumerate(layers):
            h = h @ w + b
            h = np.maximum(h, 0.0) if i < len(layers) - 1 else h
        return np.clip(p["centre"] + p["half_range"] * h, p["action_low"], p["action_high"])

    policy.metadata = meta
    return policy
'''


class OnnxMissingError(ImportError):
    """ONNX export was asked for but the ``onnx`` package is not installed."""


def _import_onnx():
    try:
        import onnx
    except ImportError as err:
        raise OnnxMissingError(
            "ONNX export needs the onnx package: pip install 'fitjax[onnx]' (or export without it: --no-onnx)"
        ) from err
    return onnx


def _f32(x) -> np.ndarray:
    return np.asarray(x, np.float32)


def policy_arrays(learner_config: LearnerConfig, params, action_low, action_high) -> dict[str, np.ndarray]:
    """The learner's ``params`` as the float32 arrays of :data:`NPZ_FILE` (without metadata):
    ``w{i} [in, out]``, ``b{i} [out]``, ``obs_mean``, ``obs_std``, ``centre``, ``half_range``,
    ``action_low``, ``action_high``. Raises ``ValueError`` when the params do not fit the config."""
    kind = learner_config.kind
    if kind == "linear":
        if not (isinstance(params, dict) and {"W", "b"} <= set(params)):
            raise ValueError("linear learner params must hold 'W' [A, O] and 'b' [A]")
        layers = [(_f32(params["W"]).T, _f32(params["b"]))]
    else:
        if not (isinstance(params, dict) and {"net", "obs_mean", "obs_std"} <= set(params)):
            raise ValueError("mlp learner params must hold 'net', 'obs_mean' and 'obs_std'")
        layers = [(_f32(layer["w"]), _f32(layer["b"])) for layer in params["net"]]
        hidden = tuple(w.shape[1] for w, _ in layers[:-1])
        if hidden != tuple(map(int, learner_config.hidden_sizes)):
            raise ValueError(f"mlp params have hidden sizes {hidden}, the config {learner_config.hidden_sizes}")
    obs_size, action_size = layers[0][0].shape[0], layers[-1][0].shape[1]
    low = np.broadcast_to(_f32(action_low), (action_size,)).copy()
    high = np.broadcast_to(_f32(action_high), (action_size,)).copy()
    if np.any(high < low):
        raise ValueError(f"action_high must be >= action_low, got {low} and {high}")
    if kind == "linear":
        obs_mean, obs_std = np.zeros(obs_size, np.float32), np.ones(obs_size, np.float32)
        centre, half = np.zeros(action_size, np.float32), np.ones(action_size, np.float32)
    else:
        obs_mean, obs_std = _f32(params["obs_mean"]), _f32(params["obs_std"])
        centre, half = action_scaling(low, high)
    arrays = {f"{name}{i}": x for i, (w, b) in enumerate(layers) for name, x in (("w", w), ("b", b))}
    extra = {"obs_mean": obs_mean, "obs_std": obs_std, "centre": centre, "half_range": half}
    return {**arrays, **extra, "action_low": low, "action_high": high}


def policy_metadata(learner_config: LearnerConfig, arrays: dict[str, np.ndarray], extra: dict | None = None) -> dict:
    """The JSON metadata stored beside the arrays (``extra``: e.g. the run it came from)."""
    num_layers = sum(1 for name in arrays if name[0] == "w" and name[1:].isdigit())
    return {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "kind": learner_config.kind,
        "obs_size": int(arrays["w0"].shape[0]),
        "action_size": int(arrays[f"w{num_layers - 1}"].shape[1]),
        "num_layers": num_layers,
        "hidden_sizes": [int(arrays[f"w{i}"].shape[1]) for i in range(num_layers - 1)],
        "fitjax_version": fitjax.__version__,
        **(extra or {}),
    }


def onnx_model(arrays: dict[str, np.ndarray], metadata: dict):
    """The policy as an ``onnx.ModelProto``: ``obs`` float32 ``[batch, O]`` -> ``action [batch, A]``
    (the identity normalisation and scaling of a linear learner are left out)."""
    onnx = _import_onnx()
    from onnx import TensorProto, helper, numpy_helper

    nodes, initializers = [], []

    def op(kind: str, x: str, const: str, out: str) -> str:
        if const not in {t.name for t in initializers}:
            initializers.append(numpy_helper.from_array(arrays[const], const))
        nodes.append(helper.make_node(kind, [x, const], [out]))
        return out

    mlp = metadata["kind"] != "linear"
    num_layers = metadata["num_layers"]
    x = "obs"
    if mlp:
        x = op("Div", op("Sub", x, "obs_mean", "obs_centred"), "obs_std", "obs_standardised")
    for i in range(num_layers):
        x = op("Add", op("MatMul", x, f"w{i}", f"matmul{i}"), f"b{i}", f"layer{i}")
        if i < num_layers - 1:
            nodes.append(helper.make_node("Relu", [x], [f"relu{i}"]))
            x = f"relu{i}"
    if mlp:
        x = op("Add", op("Mul", x, "half_range", "scaled"), "centre", "unclipped")
    op("Min", op("Max", x, "action_low", "above_low"), "action_high", "action")
    graph = helper.make_graph(
        nodes,
        "fitjax_policy",
        [helper.make_tensor_value_info("obs", TensorProto.FLOAT, ["batch", metadata["obs_size"]])],
        [helper.make_tensor_value_info("action", TensorProto.FLOAT, ["batch", metadata["action_size"]])],
        initializer=initializers,
    )
    model = helper.make_model(
        graph,
        opset_imports=[helper.make_opsetid("", ONNX_OPSET)],
        producer_name="fitjax",
        producer_version=fitjax.__version__,
        doc_string=f"fitjax {metadata['kind']} learner: obs [batch, O] -> clipped action [batch, A]",
    )
    model.ir_version = ONNX_IR_VERSION
    helper.set_model_props(model, {"metadata": json.dumps(metadata, sort_keys=True)})
    onnx.checker.check_model(model)
    return model


def export_policy(
    learner_config: LearnerConfig,
    params,
    action_low,
    action_high,
    out_dir: str,
    *,
    onnx: bool = True,
    metadata: dict | None = None,
) -> dict[str, str]:
    """Write :data:`NPZ_FILE`, :data:`LOADER_FILE` and (``onnx``) :data:`ONNX_FILE` into
    ``out_dir`` for the learner ``learner_config`` with ``params`` and the action bounds;
    ``metadata`` adds entries to the stored metadata. Returns ``{"npz", "loader"[, "onnx"]}``
    -> path. Raises :class:`OnnxMissingError` (before writing anything) when ``onnx`` is asked
    for without the onnx package, ``ValueError`` when the params do not fit the config."""
    if onnx:
        _import_onnx()
    arrays = policy_arrays(learner_config, params, action_low, action_high)
    meta = policy_metadata(learner_config, arrays, metadata)
    model = onnx_model(arrays, meta) if onnx else None
    os.makedirs(out_dir, exist_ok=True)
    written = {"npz": os.path.join(out_dir, NPZ_FILE), "loader": os.path.join(out_dir, LOADER_FILE)}
    np.savez(written["npz"], metadata=np.array(json.dumps(meta, sort_keys=True)), **arrays)
    with open(written["loader"], "w") as f:
        f.write(LOADER_SOURCE)
    if model is not None:
        written["onnx"] = os.path.join(out_dir, ONNX_FILE)
        with open(written["onnx"], "wb") as f:
            f.write(model.SerializeToString())
    return written


def saved_config(run_dir: str) -> RunConfig:
    """The ``RunConfig`` in ``run_dir``'s config file (``FileNotFoundError``: not a run folder)."""
    path = os.path.join(run_dir, runs.CONFIG_FILE)
    if not os.path.exists(path):
        raise FileNotFoundError(f"{run_dir!r} is not a run folder (missing {runs.CONFIG_FILE})")
    with open(path) as f:
        return config_from_dict(json.load(f)["config"])


def export_run(run_dir: str, out_dir: str | None = None, *, onnx: bool = True) -> dict[str, str]:
    """:func:`export_policy` of the learner in a FIT run folder's newest checkpoint, into
    ``out_dir`` (default ``RUN/export/``). Raises ``FileNotFoundError`` (not a run folder),
    ``CheckpointError`` (no checkpoint restores), ``ValueError`` (a PETS run: no learner) or
    :class:`OnnxMissingError`, each before anything is written."""
    cfg = saved_config(run_dir)
    if cfg.algo != "fit":
        raise ValueError(f"{run_dir!r} is a {cfg.algo.upper()} run: it has no learner to export (only FIT runs do)")
    if onnx:
        _import_onnx()  # before the (slower) restore
    cfg, env, state, iteration = runs.restore_run(run_dir)
    out_dir = os.path.join(run_dir, EXPORT_DIR) if out_dir is None else out_dir
    source = {"env": cfg.env, "iteration": int(iteration), "preset": cfg.preset}
    return export_policy(
        cfg.learner, state.learner.params, env.action_low, env.action_high, out_dir, onnx=onnx, metadata=source
    )


def main(argv=None) -> int:
    p = argparse.ArgumentParser(
        prog="fitjax-export",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("run", help="a FIT run folder written by train.py")
    p.add_argument("--out", default=None, help=f"output folder (default: RUN/{EXPORT_DIR})")
    p.add_argument("--no-onnx", action="store_true", help=f"write no {ONNX_FILE} (needs no onnx package)")
    args = p.parse_args(argv)
    fitjax.configure_cpu()
    try:
        written = export_run(args.run, args.out, onnx=not args.no_onnx)
    except (ValueError, FileNotFoundError, CheckpointError, OnnxMissingError) as err:
        print(f"fitjax-export: error: {err}", file=sys.stderr)
        return 2
    print(f"exported the learner of {args.run} to {os.path.dirname(written['npz'])}:")
    for path in written.values():
        print(f"  {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
