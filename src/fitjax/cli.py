"""``python train.py`` (``fitjax-train``): parse the flags and call :func:`fitjax.runs.train`.

Every :class:`~fitjax.algorithms.config.RunConfig` setting is a flag, generated from the
config's fields (``--iterations``, ``--eval-every``, ``--planner.cem.population``,
``--learner.kind`` or ``--learner``, ...); a flag left out keeps the preset's value (or, with
``--resume``, the saved run's). ``--set PATH=VALUE`` does the same by path and ``--show-config``
lists every setting."""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import re
import sys

from fitjax.algorithms.config import RunConfig, apply_overrides, make_config, optional_group_paths, setting_paths
from fitjax.protocols import ProtocolError
from fitjax.runs import folder, loggers
from fitjax.runs.checkpoint import CheckpointError
from fitjax.runs.driver import TrainError, saved_config, train
from fitjax.supervisor.presets import PRESETS

# The short default run (README); a RunConfig's own default is the paper's 100 iterations.
DEFAULT_ITERATIONS = 5
# Settings that choose the preset's base configuration rather than override one field of it.
BASE = ("env", "algo", "preset", "learner.kind")
HELP = {
    "env": "task: a built-in name (reacher, pusher, cartpole), a registered one, playground:Name (MuJoCo "
    "Playground) or package.module:factory",
    "algo": "fit (the learner collects, the supervisor labels) or pets (the baseline)",
    "preset": f"supervisor settings: {', '.join(PRESETS)} (docs/presets.md)",
    "iterations": f"training iterations (a new run: {DEFAULT_ITERATIONS}; with --resume: the saved run's; "
    "more extends it)",
    "learner.kind": "linear (ridge regression) or mlp (2x20 ReLU, Adam)",
    "rollouts_per_iteration": "learner episodes collected per iteration",
    "random_rollouts": "uniform-random episodes that train the first supervisor",
    "beta": "DAgger mixing: the supervisor acts with probability beta * beta_decay**i while collecting",
    "beta_decay": "beta's decay per iteration",
    "refresh_labels": "relabel the whole aggregate with the newest supervisor every iteration",
    "supervisor_rollouts_every": "FIT: every k iterations one supervisor MPC episode joins its model data (0: off)",
    "eval_every": "evaluate the learner every k iterations and after the last (0: never)",
    "eval_episodes": "the learner's evaluation episodes",
    "eval_supervisor_every": "evaluate the supervisor (PETS: its controller) every k iterations and after the last "
    "(0: never)",
    "eval_supervisor_episodes": "its evaluation episodes (the first of the learner's)",
    "final_eval_episodes": "after the last iteration, learner and supervisor on this many episodes instead (0: off)",
    "label_devices": "FIT: split the labels over the first N devices",
    "supervisor_from": "FIT: label with the final supervisor of this run folder, frozen (distillation)",
    "ensemble.learn_reward": "the ensemble learns the reward and the planner scores it (a task without a cost)",
}


def _flag(path: str) -> str:
    """``planner.cem.population`` -> ``--planner.cem.population``; ``eval_every`` -> ``--eval-every``."""
    return "--" + (path.replace("_", "-") if "." not in path else path)


def flag_paths() -> list[str]:
    """Every setting with a flag, in field order: each :func:`setting_paths` leaf, and after an
    optional group (``planner.label_cem``) each of its fields."""
    inner = optional_group_paths()
    out = []
    for path, _ in setting_paths(RunConfig()):
        if path != "env_overrides":
            out += [path] + [p for p in inner if p.startswith(path + ".")]
    return out


def _value(config, path: str):
    """The JSON form of ``config``'s setting at a dotted ``path`` (a group: its fields; a field
    of an unset group: None)."""
    for name in path.split("."):
        config = getattr(config, name, None)
    return dataclasses.asdict(config) if dataclasses.is_dataclass(config) else config


def _preset_paths(default: RunConfig) -> set[str]:
    """The settings some preset or built-in task sets differently from ``default``."""
    from fitjax import envs

    paths = set()
    for preset in PRESETS:
        for task in envs.names():
            other = make_config(env=task, preset=preset, iterations=default.iterations)
            paths |= {p for p in flag_paths() if _value(other, p) != _value(default, p)}
    return paths - set(BASE)


def _setting_help(path: str, default: RunConfig, preset_paths: set[str]) -> str:
    """A setting's help: what it is and the value ``python train.py`` without flags uses."""
    text = HELP.get(path, "")
    shown = f"default {json.dumps(_value(default, path))}"
    if path in preset_paths:
        shown += " (the cpu preset on Reacher; each preset and task sets its own)"
    return (text + "; " if text else "") + shown


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="train.py",
        description="Train a model-free learner from an improving PETS supervisor (FIT), or run the PETS "
        "baseline. Without flags: a short FIT run on Reacher.",
    )
    run = p.add_argument_group("the run")
    run.add_argument("--seed", type=int, default=None, help="PRNG seed (default 0)")
    run.add_argument("--seeds", type=int, nargs="+", default=None, help="several seeds trained as one vmapped program")
    run.add_argument(
        "--out",
        default=None,
        help="run folder (default runs/ALGO-ENV-LEARNER-PRESET-sSEED); with several seeds one folder per "
        "seed: OUT/seed-S, or OUT with {seed} in it",
    )
    run.add_argument(
        "--resume",
        action="store_true",
        help="continue from the newest checkpoint that restores; a larger --iterations extends the run",
    )
    run.add_argument("--checkpoint-every", type=int, default=5, help="save a checkpoint every k iterations")
    run.add_argument("--stop-after", type=int, default=None, help="stop (with a checkpoint) after this many iterations")
    run.add_argument("--regret", action="store_true", help="FIT: write the empirical regret at the end (regret.json)")
    run.add_argument("--regret-states", type=int, default=None, help="with --regret: states per iteration")
    run.add_argument("--no-plot", action="store_true", help="skip returns.png")
    run.add_argument("--quiet", action="store_true", help="no progress bar")
    run.add_argument(
        "--logger", choices=loggers.KINDS, default="none", help="also log to TensorBoard or an offline W&B run"
    )
    run.add_argument("--show-config", action="store_true", help="print every setting (PATH=VALUE) and exit")
    settings = p.add_argument_group("settings (RunConfig fields; a flag left out keeps the preset's value)")
    settings.add_argument("--learner", dest="learner.kind", default=None, help=argparse.SUPPRESS)
    default = make_config(iterations=DEFAULT_ITERATIONS)  # python train.py without flags
    preset_paths = _preset_paths(default)
    for path in flag_paths():
        help_text = _setting_help(path, default, preset_paths)
        settings.add_argument(_flag(path), dest=path, default=None, metavar="V", help=help_text)
    settings.add_argument(
        "--env-option",
        action="append",
        default=None,
        metavar="KEY=VALUE",
        help="a field of the task's config (e.g. horizon=50); repeatable",
    )
    settings.add_argument(
        "--set", action="append", default=None, metavar="PATH=VALUE", help="any setting by path; repeatable"
    )
    return p


def _explicit(args) -> list[tuple[str, str]]:
    """``(path, value)`` of every setting flag given, in field order, then each ``--set``."""
    given = [(path, getattr(args, path)) for path in flag_paths() if hasattr(args, path)]
    given = [(path, value) for path, value in given if value is not None]
    for assignment in args.set or ():
        path, sep, value = assignment.partition("=")
        if not sep:
            raise ValueError(f"--set {assignment!r}: expected PATH=VALUE, e.g. planner.cem.population=200")
        given.append((path.strip(), value.strip()))
    return given


def _env_overrides(args) -> tuple[tuple[str, object], ...]:
    out = []
    for option in args.env_option or ():
        key, sep, value = option.partition("=")
        if not sep or not key.strip():
            raise ValueError(f"--env-option {option!r}: expected KEY=VALUE, e.g. horizon=50")
        try:
            parsed = json.loads(value)
        except json.JSONDecodeError:
            parsed = value
        out.append((key.strip(), parsed))
    return tuple(out)


def config_from_args(args, saved: RunConfig | None = None) -> RunConfig:
    """The run's configuration: the preset (or the ``saved`` run's), then every flag given."""
    given = _explicit(args)
    values = dict(given)
    if saved is None:
        base = make_config(
            env=values.get("env", "reacher"),
            preset=values.get("preset", "cpu"),
            algo=values.get("algo", "fit"),
            learner=values.get("learner.kind", "linear"),
            iterations=DEFAULT_ITERATIONS,
        )
        given = [(p, v) for p, v in given if p not in BASE]
    else:
        base = saved
    config = apply_overrides(base, (f"{p}={v}" for p, v in given))
    overrides = _env_overrides(args)
    if overrides:
        config = dataclasses.replace(config, env_overrides=tuple(dict(config.env_overrides + overrides).items()))
    return config.validate()


def default_out(cfg: RunConfig, seed: int | str) -> str:
    kind = cfg.learner.kind if cfg.algo == "fit" else "mpc"
    task = re.sub(r"[^A-Za-z0-9_-]+", "_", cfg.env)
    return os.path.join("runs", f"{cfg.algo}-{task}-{kind}-{cfg.preset}-s{seed}")


def _seeds(args) -> list[int]:
    """The seeds asked for; on ``--resume`` without any, the saved run's own."""
    if args.seed is not None and args.seeds is not None:
        raise ValueError("pass --seed or --seeds, not both")
    if args.seeds or args.seed is not None:
        return args.seeds or [args.seed]
    if args.resume and args.out and "{seed}" not in args.out:
        return [int(folder.read_run_config(args.out)["seed"])]
    return [0]


def _resume_base(args) -> RunConfig:
    """The configuration saved in the first seed's folder (``--resume``)."""
    if args.out is None:
        raise ValueError("--resume needs --out (the run folder to continue)")
    seeds = _seeds(args)
    from fitjax.runs.driver import seed_folders

    first = seed_folders(args.out, seeds)[0]
    if not os.path.exists(os.path.join(first, folder.CONFIG_FILE)):
        raise TrainError(f"--resume: {first!r} holds no run (missing {folder.CONFIG_FILE})")
    return saved_config(first)[1]


def print_iteration(iteration: int, rows: list[dict]) -> None:
    """``--quiet``: one JSON line per iteration and seed instead of the progress bar."""
    keys = ("collection_return", "learner_return", "supervisor_return", "pets_return", "seconds")
    for row in rows:
        print(json.dumps({"iteration": iteration, **{k: row[k] for k in keys if row.get(k) is not None}}), flush=True)


def regret_finisher(states_per_iteration: int | None):
    """A finisher writing a FIT run's empirical regret (``regret.json``, ``regret.png``)."""

    def finish(run_dir: str, config: RunConfig) -> None:
        if config.algo != "fit":
            return
        from fitjax.analysis.run_regret import analyse_run, growth_line

        r = analyse_run(run_dir, states_per_iteration)
        print(
            f"regret: {r['regret'][-1]:.4g} after {r['iterations']} iterations, growth: {growth_line(r)}; "
            f"wrote {os.path.join(run_dir, 'regret.json')}"
        )

    return finish


def run(args, programs=None) -> int:
    """One ``train.py`` invocation (``programs``: as :func:`main`'s)."""
    loggers.require(args.logger)
    saved = _resume_base(args) if args.resume else None
    cfg = config_from_args(args, saved)
    if args.show_config:
        for path, value in setting_paths(cfg):
            print(f"{path}={json.dumps(value)}")
        return 0
    seeds = _seeds(args)
    out = args.out or default_out(cfg, seeds[0] if len(seeds) == 1 else "{seed}")
    from fitjax.supervisor.presets import get_preset

    preset = dataclasses.replace(
        get_preset(cfg.preset, cfg.env),
        ensemble=cfg.ensemble,
        planner=cfg.planner,
        random_rollouts=cfg.random_rollouts,
        ridge_alpha=cfg.learner.ridge_alpha if cfg.algo == "fit" and cfg.learner.kind == "linear" else 1.0,
    )
    seeds_text = f"seed {seeds[0]}" if len(seeds) == 1 else f"seeds {' '.join(map(str, seeds))} (one vmapped program)"
    print(f"{cfg.algo.upper()} on {cfg.env}, {cfg.iterations} iterations, {seeds_text} -> {out}")
    every = cfg.supervisor_rollouts_every
    print(
        preset.describe()
        + (f"; learner {cfg.learner.kind}" if cfg.algo == "fit" else "")
        + (f"; a supervisor episode into its model data every {every} iterations" if every else "")
    )
    train(
        cfg,
        out,
        seeds=seeds,
        resume=args.resume,
        checkpoint_every=args.checkpoint_every,
        stop_after=args.stop_after,
        logger=args.logger,
        progress=not args.quiet,
        plot=not args.no_plot,
        callbacks=[print_iteration] if args.quiet else [],
        on_finish=[regret_finisher(args.regret_states)] if args.regret else [],
        echo=print,
        programs=programs,
    )
    return 0


def main(argv=None, programs=None) -> int:
    """``train.py`` / ``fitjax-train``: configure the CPU, parse the flags, train. ``programs``: a
    :class:`fitjax.runs.ProgramCache` that calls of one process share (a script calling
    ``main`` for several runs of one configuration)."""
    from fitjax.cpu import configure_cpu

    args = build_parser().parse_args(argv)
    configure_cpu()
    try:
        return run(args, programs)
    except (
        TrainError,
        ValueError,
        ProtocolError,
        CheckpointError,
        FileNotFoundError,
        loggers.LoggerUnavailable,
    ) as err:
        print(f"train.py: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("\ninterrupted: the last checkpoint is kept; continue with --resume", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
