"""``python train.py``: train FIT (or the PETS baseline) with progress, metrics, checkpoints
and plots. Run ``python train.py --help`` for every option."""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time

from fitjax.algorithms.build import make_algorithm

DEFAULTS = dict(env="reacher", algo="fit", learner="linear", preset="cpu", iterations=5)


class _HelpFormatter(argparse.HelpFormatter):
    """Appends "(default: X)" to an option's help once: not when the help already states its
    default, and not for flags or options whose default is None (the help says what happens)."""

    def _get_help_string(self, action):
        text = action.help or ""
        if ("default" in text.lower() or not action.option_strings or action.nargs == 0
                or action.default is None or action.default is False
                or action.default is argparse.SUPPRESS):
            return text
        return text + " (default: %(default)s)"


def build_parser() -> argparse.ArgumentParser:
    from fitjax import envs
    from fitjax.learners import LearnerConfig
    from fitjax.supervisor.presets import PRESETS

    p = argparse.ArgumentParser(
        prog="train.py",
        description="Train a model-free learner from an improving PETS supervisor (FIT), "
        "or run the PETS baseline. Without flags: a short FIT run on Reacher.",
        formatter_class=_HelpFormatter,
    )
    p.add_argument("--env", default=DEFAULTS["env"], choices=envs.names(), help="task")
    p.add_argument("--algo", default=DEFAULTS["algo"], choices=["fit", "pets"],
                   help="FIT (learner collects, supervisor labels) or the PETS baseline")
    p.add_argument("--learner", default=DEFAULTS["learner"], choices=["linear", "mlp"],
                   help="linear ridge policy (alpha=1) or 2x20 ReLU MLP trained with Adam")
    p.add_argument("--preset", default=DEFAULTS["preset"], choices=list(PRESETS),
                   help="supervisor size: paper (5x3x500), pets (original), cpu, smoke")
    p.add_argument("--iterations", type=int, default=DEFAULTS["iterations"],
                   help="training iterations after the initial random rollout")
    p.add_argument("--seed", type=int, default=0, help="PRNG seed")
    p.add_argument("--out", default=None, help="run folder (default: runs/ALGO-ENV-LEARNER-PRESET-sSEED, "
                   "LEARNER mpc for PETS)")
    p.add_argument("--resume", action="store_true", help="continue from the newest checkpoint in --out that restores; with a "
                   "larger --iterations, extend the run (docs/extending-runs.md)")
    p.add_argument("--checkpoint-every", type=int, default=5, help="save a checkpoint every k iterations")
    p.add_argument("--eval-every", type=int, default=1,
                   help="evaluate the refitted learner on the run's fixed evaluation episodes "
                        "after iterations k, 2k, ... and the last (0: never)")
    p.add_argument("--eval-episodes", type=int, default=5,
                   help="learner evaluation episodes (fixed goals, drawn once per run)")
    p.add_argument("--eval-supervisor-every", type=int, default=10,
                   help="evaluate the supervisor's (PETS: the controller's) MPC after iterations "
                        "k, 2k, ... and the last (0: never)")
    p.add_argument("--eval-supervisor-episodes", type=int, default=3,
                   help="MPC evaluation episodes: the first of the learner's evaluation episodes")
    p.add_argument("--rollouts", type=int, default=1, help="learner rollouts per iteration, in parallel")
    p.add_argument("--random-rollouts", type=int, default=None,
                   help="uniform-random rollouts that train the first supervisor (PETS: 1) "
                        "(default: the preset's)")
    p.add_argument("--beta", type=float, default=0.0,
                   help="DAgger beta: probability of executing the supervisor's action while collecting")
    p.add_argument("--beta-decay", type=float, default=1.0, help="beta_i = beta * beta_decay**i")
    p.add_argument("--refresh-labels", action="store_true",
                   help="relabel the whole aggregate with the newest supervisor each iteration")
    p.add_argument("--precision", choices=["float32", "bfloat16"], default=None,
                   help="ensemble matmul inputs (accumulation stays float32) "
                   "(default: the preset's)")
    p.add_argument("--population", type=int, default=None, help="CEM population (default: the preset's)")
    p.add_argument("--particles", type=int, default=None,
                   help="TS-inf particle count (default: the preset's)")
    p.add_argument("--plan-horizon", type=int, default=None, help="planning horizon (default: the preset's)")
    p.add_argument("--warm-start-variance", type=float, default=None,
                   help="CEM's initial variance around a warm start (MPC's shifted previous "
                        "plan, warm-started labels) as a fraction of PETS's (default: the preset's)")
    p.add_argument("--label-start", choices=["scratch", "learner", "sequential"], default=None,
                   help="FIT: where each label's plan starts: the midpoint (PETS), the learner's "
                        "own next actions, or MPC's shifted plan along the trajectory "
                        "(default: the preset's)")
    p.add_argument("--label-iterations", type=int, default=None,
                   help="FIT: CEM iterations of the labels (default: the preset's)")
    p.add_argument("--label-population", type=int, default=None,
                   help="FIT: CEM population of the labels, elites a tenth (default: the preset's)")
    p.add_argument("--learner-epochs", type=int, default=None,
                   help=f"MLP learner epochs per refit (default: {LearnerConfig.epochs})")
    p.add_argument("--env-horizon", type=int, default=None, help="episode length (default: the env's)")
    p.add_argument("--stop-after", type=int, default=None,
                   help="stop (with a checkpoint) after this many iterations in this invocation; "
                   "continue later with --resume, for time-limited jobs (default: run to the end)")
    p.add_argument("--regret", action="store_true",
                   help="FIT: at the end, relabel all stored states with the final supervisor and "
                   "write the empirical regret (regret.json, regret.png)")
    p.add_argument("--regret-states", type=int, default=None,
                   help="with --regret: states per iteration to relabel (default: all)")
    p.add_argument("--no-plot", action="store_true", help="skip the PNG plots at the end")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--logger", choices=["none", "tensorboard", "wandb"], default="none",
                   help="also log the metrics, the config and the returns plot to TensorBoard "
                   "(event files in --out; pip install 'fitjax[tensorboard]') or to an offline "
                   "Weights & Biases run (pip install 'fitjax[wandb]'); metrics.jsonl is "
                   "always written")
    return p


def config_from_args(args):
    from fitjax.supervisor.cem import CEMConfig  # noqa: F401  (import keeps errors local)
    from fitjax.algorithms.config import make_config
    from fitjax.learners import LearnerConfig

    for name in ("iterations", "checkpoint_every", "rollouts"):
        if getattr(args, name) < 1:
            raise ValueError(f"--{name.replace('_', '-')} must be >= 1, got {getattr(args, name)}")
    learner_cfg = LearnerConfig(kind=args.learner)
    if args.learner_epochs is not None:
        learner_cfg = dataclasses.replace(learner_cfg, epochs=args.learner_epochs)
    cfg = make_config(
        env=args.env, preset=args.preset, algo=args.algo, iterations=args.iterations,
        learner_config=learner_cfg, rollouts_per_iteration=args.rollouts, beta=args.beta,
        beta_decay=args.beta_decay, refresh_labels=args.refresh_labels,
        eval_every=args.eval_every, eval_episodes=args.eval_episodes,
        eval_supervisor_every=args.eval_supervisor_every,
        eval_supervisor_episodes=args.eval_supervisor_episodes,
        **({"random_rollouts": args.random_rollouts} if args.random_rollouts is not None else {}),
        env_overrides=(("horizon", args.env_horizon),) if args.env_horizon else (),
    )
    planner, ensemble = cfg.planner, cfg.ensemble
    if args.precision:
        ensemble = dataclasses.replace(ensemble, precision=args.precision)
    if args.plan_horizon:
        planner = dataclasses.replace(planner, horizon=args.plan_horizon)
    if args.particles:
        planner = dataclasses.replace(planner, num_particles=args.particles)
    if args.population:
        planner = dataclasses.replace(planner, cem=_with_population(planner.cem, args.population))
    if args.warm_start_variance is not None:
        planner = dataclasses.replace(planner, warm_start_variance=args.warm_start_variance)
    if args.label_start:
        planner = dataclasses.replace(planner, label_start=args.label_start)
    if args.label_iterations is not None or args.label_population is not None:
        labels = planner.labels
        if args.label_iterations is not None:
            labels = dataclasses.replace(labels, iterations=args.label_iterations)
        if args.label_population is not None:
            labels = _with_population(labels, args.label_population)
        planner = dataclasses.replace(planner, label_cem=labels)
    return dataclasses.replace(cfg, planner=planner, ensemble=ensemble).validate()


def _with_population(cem, population: int):
    """``cem`` with ``population`` candidates and at most a tenth of them as elites."""
    if population < 1:
        raise ValueError(f"a CEM population must be >= 1, got {population}")
    return dataclasses.replace(cem, population=population,
                               elites=max(1, min(cem.elites, population // 10 or 1)))


def _fail(msg: str) -> int:
    print(f"train.py: error: {msg}", file=sys.stderr)
    return 2


def train(args) -> int:
    import jax
    from tqdm import tqdm

    import fitjax
    from fitjax.runs import checkpoint, loggers
    from fitjax import runs
    from fitjax.algorithms.config import config_from_dict

    logger_kind = getattr(args, "logger", "none")
    try:
        loggers.require(logger_kind)  # before any work: a missing package fails at once
    except loggers.LoggerUnavailable as err:
        return _fail(str(err))
    fitjax.enable_compilation_cache()
    cfg = config_from_args(args)
    out = args.out or os.path.join(
        "runs", f"{cfg.algo}-{cfg.env}-{cfg.learner.kind if cfg.algo == 'fit' else 'mpc'}-{cfg.preset}-s{args.seed}")
    ckpt_dir = os.path.join(os.path.abspath(out), runs.CHECKPOINT_DIR)
    config_path = os.path.join(out, runs.CONFIG_FILE)

    if args.resume:
        if not os.path.exists(config_path):
            return _fail(f"--resume: {out!r} holds no run (missing {runs.CONFIG_FILE})")
        with open(config_path) as f:
            saved = json.load(f)
        saved_cfg = config_from_dict(saved["config"])
        if dataclasses.replace(saved_cfg, iterations=cfg.iterations) != dataclasses.replace(cfg, iterations=cfg.iterations):
            print("note: --resume uses the configuration saved in the run folder", file=sys.stderr)
        # A larger --iterations extends the run (docs/extending-runs.md); shrinking is refused.
        previous = [int(n) for n in saved.get("extended_from", [])]
        if cfg.iterations < saved_cfg.iterations:
            done = checkpoint.latest_step(ckpt_dir) or 0
            if cfg.iterations <= done:
                return _fail(
                    f"--resume: the run has completed {done} iterations already, and --iterations "
                    f"{cfg.iterations} would shrink it (it is sized for {saved_cfg.iterations}); "
                    f"pass --iterations {saved_cfg.iterations} to continue it, or more to extend it")
            return _fail(
                f"--resume: the run is sized for {saved_cfg.iterations} iterations and cannot "
                f"shrink to {cfg.iterations}; pass --iterations {saved_cfg.iterations} (with "
                f"--stop-after {cfg.iterations - done} to stop at iteration {cfg.iterations}), "
                f"or more to extend it")
        extending = cfg.iterations > saved_cfg.iterations
        if extending:
            previous.append(saved_cfg.iterations)
        cfg, seed = dataclasses.replace(saved_cfg, iterations=cfg.iterations), saved["seed"]
    else:
        seed = args.seed
        if os.path.exists(os.path.join(out, runs.METRICS_FILE)):
            return _fail(f"{out!r} already holds a run; use --resume to continue it or a new --out")
        os.makedirs(out, exist_ok=True)
        with open(config_path, "w") as f:
            json.dump({"config": dataclasses.asdict(cfg), "seed": seed}, f, indent=2, sort_keys=True)
        with open(os.path.join(out, runs.VERSIONS_FILE), "w") as f:
            json.dump(runs.versions(), f, indent=2)

    from fitjax.supervisor.presets import get_preset

    preset = dataclasses.replace(get_preset(cfg.preset, cfg.env), ensemble=cfg.ensemble, planner=cfg.planner)
    print(f"{cfg.algo.upper()} on {cfg.env}, {cfg.iterations} iterations, seed {seed} -> {out}")
    print(preset.describe() + (f"; learner {cfg.learner.kind}" if cfg.algo == "fit" else ""))

    env, init, step = make_algorithm(cfg)
    t0 = time.perf_counter()
    init_jit = jax.jit(init)
    state = init_jit(jax.random.PRNGKey(seed))
    start = 0
    if args.resume:
        from fitjax.runs import restore as extend

        # the newest valid checkpoint, written before or after any extension, grown to cfg
        state, start, skipped = extend.restore_latest(
            ckpt_dir, cfg, env, previous, like=jax.eval_shape(init_jit, jax.random.PRNGKey(seed)))
        if extending:
            with open(config_path, "w") as f:
                json.dump({"config": dataclasses.asdict(cfg), "seed": seed,
                           "extended_from": previous}, f, indent=2, sort_keys=True)
            print(f"extended the run from {previous[-1]} to {cfg.iterations} iterations")
        if skipped:
            print(checkpoint.describe_skipped(ckpt_dir, skipped, start), file=sys.stderr)
            aside = checkpoint.set_aside(ckpt_dir, [s for s, _ in skipped])
            print(f"note: moved the skipped checkpoint(s) to {aside}; iterations after "
                  f"{start} run again", file=sys.stderr)
        runs.truncate_metrics(out, start)
        print(f"resumed from checkpoint at iteration {start}")
    step_jit = jax.jit(step)
    compiled = step_jit.lower(state).compile()
    print(f"compiled init + step in {time.perf_counter() - t0:.1f} s")

    shown = ("collection_return", "learner_return", "supervisor_return", "pets_return")
    stop = cfg.iterations if args.stop_after is None else min(cfg.iterations, start + args.stop_after)
    logger = loggers.make_logger(logger_kind, out,
                                 {"config": dataclasses.asdict(cfg), "seed": seed},
                                 resume_step=start if args.resume else None)
    bar = tqdm(range(start, stop), initial=start, total=cfg.iterations,
               disable=args.quiet, dynamic_ncols=True, desc=f"{cfg.algo}/{cfg.env}")
    for i in bar:
        t = time.perf_counter()
        new_state, metrics = compiled(state)
        metrics = runs.to_python(jax.device_get(metrics))
        metrics["seconds"] = time.perf_counter() - t
        if metrics.get("nonfinite"):
            runs.append_metrics(out, [metrics])
            logger.log_metrics(i + 1, metrics)
            logger.close()
            bar.close()
            return _fail(
                f"NaN/inf in training at iteration {i + 1} (metrics written to {out}); the last "
                f"good checkpoint is kept in {ckpt_dir}. Try a smaller learning rate or another seed.")
        if metrics.get("overflowed"):
            logger.close()
            bar.close()
            return _fail("a dataset buffer overflowed: more iterations ran than the run was sized for")
        state = new_state
        runs.append_metrics(out, [metrics])
        logger.log_metrics(i + 1, metrics)
        post = {k.split("_")[0][:5]: f"{metrics[k]:.1f}" for k in shown if metrics.get(k) is not None}
        bar.set_postfix({**post, "s/it": f"{metrics['seconds']:.1f}"})
        if args.quiet:
            print(json.dumps({k: metrics.get(k) for k in ("iteration", *shown, "seconds")}))
        if (i + 1) % args.checkpoint_every == 0 or i + 1 == stop:
            checkpoint.save(ckpt_dir, i + 1, state)
    bar.close()
    rows = runs.read_metrics(out)
    if rows:
        summary = runs.write_summary(out, cfg, seed, rows)
        for key in shown:
            line = runs.summarize_returns(rows, key)
            if line:
                print(line)
        print(runs.format_final(summary))
    if not args.no_plot:
        from fitjax.runs.plotting import plot_returns

        png = plot_returns([out], os.path.join(out, "returns.png"))
        print(f"plot: {png}")
        logger.log_image("returns", png, stop)
    if args.regret and cfg.algo == "fit" and stop == cfg.iterations:
        from fitjax.analysis.run_regret import analyse_run

        r = analyse_run(out, args.regret_states)
        print(f"regret: {r['regret'][-1]:.4g} after {r['iterations']} iterations, growth exponent "
              f"{r['growth_exponent']:.2f}; wrote {os.path.join(out, 'regret.json')}")
    logger.close()
    return 0


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    from fitjax.runs.checkpoint import CheckpointError

    try:
        return train(args)
    except (ValueError, CheckpointError, FileNotFoundError) as err:
        return _fail(str(err))
    except KeyboardInterrupt:
        print("\ninterrupted: the last checkpoint is kept; continue with --resume", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
