"""``python train.py`` (``fitjax-train``): train FIT (or the PETS baseline) with progress,
metrics, checkpoints and plots. ``python train.py --help`` lists every flag; ``--set PATH=VALUE``
reaches any configuration field and ``--show-config`` lists them all."""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time

import jax
from tqdm import tqdm

from fitjax import envs, runs
from fitjax.algorithms.build import make_algorithm
from fitjax.algorithms.config import (
    RunConfig,
    apply_overrides,
    config_from_dict,
    make_config,
    setting_paths,
)
from fitjax.analysis.run_regret import analyse_run
from fitjax.cpu import configure_cpu
from fitjax.learners import LearnerConfig
from fitjax.runs import checkpoint, loggers, restore
from fitjax.runs.checkpoint import CheckpointError
from fitjax.runs.plotting import plot_returns
from fitjax.supervisor.cem import CEMConfig
from fitjax.supervisor.presets import PRESETS, get_preset

# The short default run (README); a RunConfig's own default is the paper's 100 iterations.
DEFAULTS = dict(env="reacher", algo="fit", learner="linear", preset="cpu", iterations=5)


class _HelpFormatter(argparse.HelpFormatter):
    """Appends "(default: X)" to an option's help once: not when the help already states its
    default, and not for flags or options whose default is None (the help says what happens)."""

    def _get_help_string(self, action):
        text = action.help or ""
        if (
            "default" in text.lower()
            or not action.option_strings
            or action.nargs == 0
            or action.default is None
            or action.default is False
            or action.default is argparse.SUPPRESS
        ):
            return text
        return text + " (default: %(default)s)"


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="train.py",
        description="Train a model-free learner from an improving PETS supervisor (FIT), "
        "or run the PETS baseline. Without flags: a short FIT run on Reacher.",
        formatter_class=_HelpFormatter,
    )
    p.add_argument("--env", default=DEFAULTS["env"], choices=envs.names(), help="task")
    p.add_argument(
        "--algo",
        default=DEFAULTS["algo"],
        choices=["fit", "pets"],
        help="FIT (learner collects, supervisor labels) or the PETS baseline",
    )
    p.add_argument(
        "--learner",
        default=DEFAULTS["learner"],
        choices=["linear", "mlp"],
        help="linear ridge policy (alpha=1) or 2x20 ReLU MLP trained with Adam",
    )
    p.add_argument(
        "--preset",
        default=DEFAULTS["preset"],
        choices=list(PRESETS),
        help="supervisor size: paper (5x3x500), pets (original), cpu, smoke",
    )
    p.add_argument(
        "--iterations",
        type=int,
        default=DEFAULTS["iterations"],
        help="training iterations after the initial random rollout",
    )
    p.add_argument("--seed", type=int, default=0, help="PRNG seed")
    p.add_argument(
        "--out", default=None, help="run folder (default: runs/ALGO-ENV-LEARNER-PRESET-sSEED, LEARNER mpc for PETS)"
    )
    p.add_argument(
        "--resume",
        action="store_true",
        help="continue from the newest checkpoint in --out that restores; with a "
        "larger --iterations, extend the run (docs/extending-runs.md)",
    )
    p.add_argument("--checkpoint-every", type=int, default=5, help="save a checkpoint every k iterations")
    p.add_argument(
        "--eval-every",
        type=int,
        default=1,
        help="evaluate the refitted learner on the run's fixed evaluation episodes "
        "after iterations k, 2k, ... and the last (0: never)",
    )
    p.add_argument(
        "--eval-episodes", type=int, default=5, help="learner evaluation episodes (fixed goals, drawn once per run)"
    )
    p.add_argument(
        "--eval-supervisor-every",
        type=int,
        default=10,
        help="evaluate the supervisor's (PETS: the controller's) MPC after iterations "
        "k, 2k, ... and the last (0: never)",
    )
    p.add_argument(
        "--eval-supervisor-episodes",
        type=int,
        default=3,
        help="MPC evaluation episodes: the first of the learner's evaluation episodes",
    )
    p.add_argument("--rollouts", type=int, default=1, help="learner rollouts per iteration, in parallel")
    p.add_argument(
        "--random-rollouts",
        type=int,
        default=None,
        help="uniform-random rollouts that train the first supervisor (PETS: 1) (default: the preset's)",
    )
    p.add_argument(
        "--beta",
        type=float,
        default=0.0,
        help="DAgger beta: probability of executing the supervisor's action while collecting",
    )
    p.add_argument("--beta-decay", type=float, default=1.0, help="beta_i = beta * beta_decay**i")
    p.add_argument(
        "--refresh-labels",
        action="store_true",
        help="relabel the whole aggregate with the newest supervisor each iteration",
    )
    p.add_argument(
        "--supervisor-rollouts-every",
        type=int,
        default=0,
        metavar="K",
        help="FIT: every K iterations the supervisor also runs one MPC episode whose transitions "
        "join its model data (not the paper's method; 0 = off)",
    )
    p.add_argument(
        "--precision",
        choices=["float32", "bfloat16"],
        default=None,
        help="ensemble matmul inputs (accumulation stays float32) (default: the preset's)",
    )
    p.add_argument(
        "--population",
        type=int,
        default=None,
        help="CEM population of the controller; elites become a tenth of it, at most "
        "the preset's (default: the preset's)",
    )
    p.add_argument("--particles", type=int, default=None, help="TS-inf particle count (default: the preset's)")
    p.add_argument("--plan-horizon", type=int, default=None, help="planning horizon (default: the preset's)")
    p.add_argument(
        "--warm-start-variance",
        type=float,
        default=None,
        help="CEM's initial variance around a warm start (MPC's shifted previous "
        "plan, warm-started labels) as a fraction of PETS's (default: the preset's)",
    )
    p.add_argument(
        "--label-start",
        choices=["scratch", "learner", "sequential"],
        default=None,
        help="FIT: where each label's plan starts: the midpoint (PETS), the learner's "
        "own next actions, or MPC's shifted plan along the trajectory "
        "(default: the preset's)",
    )
    p.add_argument(
        "--label-iterations", type=int, default=None, help="FIT: CEM iterations of the labels (default: the preset's)"
    )
    p.add_argument(
        "--label-population",
        type=int,
        default=None,
        help="FIT: CEM population of the labels, elites a tenth (default: the preset's)",
    )
    p.add_argument(
        "--learner-epochs",
        type=int,
        default=None,
        help=f"MLP learner epochs per refit (default: {LearnerConfig.epochs})",
    )
    p.add_argument("--env-horizon", type=int, default=None, help="episode length (default: the env's)")
    p.add_argument(
        "--stop-after",
        type=int,
        default=None,
        help="stop (with a checkpoint) after this many iterations in this invocation; "
        "continue later with --resume, for time-limited jobs (default: run to the end)",
    )
    p.add_argument(
        "--regret",
        action="store_true",
        help="FIT: at the end, relabel all stored states with the final supervisor and "
        "write the empirical regret (regret.json, regret.png)",
    )
    p.add_argument(
        "--regret-states", type=int, default=None, help="with --regret: states per iteration to relabel (default: all)"
    )
    p.add_argument("--no-plot", action="store_true", help="skip the PNG plots at the end")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument(
        "--logger",
        choices=["none", "tensorboard", "wandb"],
        default="none",
        help="also log the metrics, the config and the returns plot to TensorBoard "
        "(event files in --out; pip install 'fitjax[tensorboard]') or to an offline "
        "Weights & Biases run (pip install 'fitjax[wandb]'); metrics.jsonl is "
        "always written",
    )
    p.add_argument(
        "--set",
        action="append",
        metavar="PATH=VALUE",
        help="set any configuration field, after the flags above, e.g. "
        "planner.cem.population=200, ensemble.min_steps=500, "
        "ensemble.hidden_sizes=[200,200] (repeatable; default: no overrides)",
    )
    p.add_argument(
        "--show-config",
        action="store_true",
        help="print every configuration field (PATH=VALUE) this run would use, and exit",
    )
    return p


def config_from_args(args) -> RunConfig:
    """The run's configuration: the preset, then the flags, then every ``--set PATH=VALUE``."""
    for name in ("iterations", "checkpoint_every", "rollouts"):
        if getattr(args, name) < 1:
            raise ValueError(f"--{name.replace('_', '-')} must be >= 1, got {getattr(args, name)}")
    learner_cfg = LearnerConfig(kind=args.learner)
    if args.learner_epochs is not None:
        learner_cfg = dataclasses.replace(learner_cfg, epochs=args.learner_epochs)
    cfg = make_config(
        env=args.env,
        preset=args.preset,
        algo=args.algo,
        iterations=args.iterations,
        learner_config=learner_cfg,
        rollouts_per_iteration=args.rollouts,
        beta=args.beta,
        beta_decay=args.beta_decay,
        refresh_labels=args.refresh_labels,
        supervisor_rollouts_every=args.supervisor_rollouts_every,
        eval_every=args.eval_every,
        eval_episodes=args.eval_episodes,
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
        planner = dataclasses.replace(planner, cem=with_population(planner.cem, args.population))
    if args.warm_start_variance is not None:
        planner = dataclasses.replace(planner, warm_start_variance=args.warm_start_variance)
    if args.label_start:
        planner = dataclasses.replace(planner, label_start=args.label_start)
    if args.label_iterations is not None or args.label_population is not None:
        labels = planner.labels
        if args.label_iterations is not None:
            labels = dataclasses.replace(labels, iterations=args.label_iterations)
        if args.label_population is not None:
            labels = with_population(labels, args.label_population)
        planner = dataclasses.replace(planner, label_cem=labels)
    cfg = dataclasses.replace(cfg, planner=planner, ensemble=ensemble)
    return apply_overrides(cfg, args.set or ())


def with_population(cem: CEMConfig, population: int) -> CEMConfig:
    """``cem`` with ``population`` candidates and a tenth of them as elites (at most as many
    elites as before, at least one)."""
    if population < 1:
        raise ValueError(f"a CEM population must be >= 1, got {population}")
    return dataclasses.replace(cem, population=population, elites=max(1, min(cem.elites, population // 10 or 1)))


class TrainError(Exception):
    """A problem with the run the user asked for: reported as one line, exit code 2."""


@dataclasses.dataclass
class RunPlan:
    """Where a run lives and how this invocation continues it."""

    config: RunConfig
    seed: int
    out: str
    resume: bool
    previous_iterations: list[int]  # the run's earlier sizes (config.json's extended_from)
    extending: bool  # --resume with a larger --iterations

    @property
    def checkpoint_dir(self) -> str:
        return os.path.join(os.path.abspath(self.out), runs.CHECKPOINT_DIR)

    @property
    def config_path(self) -> str:
        return os.path.join(self.out, runs.CONFIG_FILE)

    def write_config(self) -> None:
        record = {"config": dataclasses.asdict(self.config), "seed": self.seed}
        if self.previous_iterations:
            record["extended_from"] = self.previous_iterations
        with open(self.config_path, "w") as f:
            json.dump(record, f, indent=2, sort_keys=True)


def default_out(cfg: RunConfig, seed: int) -> str:
    kind = cfg.learner.kind if cfg.algo == "fit" else "mpc"
    return os.path.join("runs", f"{cfg.algo}-{cfg.env}-{kind}-{cfg.preset}-s{seed}")


def plan_run(args, cfg: RunConfig) -> RunPlan:
    """A new run folder (config and versions written), or the saved run that ``--resume``
    continues or extends; refuses what would lose or mix results."""
    out = args.out or default_out(cfg, args.seed)
    if not args.resume:
        if os.path.exists(os.path.join(out, runs.METRICS_FILE)):
            raise TrainError(f"{out!r} already holds a run; use --resume to continue it or a new --out")
        os.makedirs(out, exist_ok=True)
        plan = RunPlan(cfg, args.seed, out, False, [], False)
        plan.write_config()
        with open(os.path.join(out, runs.VERSIONS_FILE), "w") as f:
            json.dump(runs.versions(), f, indent=2)
        return plan
    config_path = os.path.join(out, runs.CONFIG_FILE)
    if not os.path.exists(config_path):
        raise TrainError(f"--resume: {out!r} holds no run (missing {runs.CONFIG_FILE})")
    with open(config_path) as f:
        saved = json.load(f)
    saved_cfg = config_from_dict(saved["config"])
    if dataclasses.replace(saved_cfg, iterations=cfg.iterations) != cfg:
        print("note: --resume uses the configuration saved in the run folder", file=sys.stderr)
    previous = [int(n) for n in saved.get("extended_from", [])]
    if cfg.iterations < saved_cfg.iterations:  # shrinking is refused (docs/extending-runs.md)
        ckpt_dir = os.path.join(os.path.abspath(out), runs.CHECKPOINT_DIR)
        done = checkpoint.latest_step(ckpt_dir) or 0
        if cfg.iterations <= done:
            raise TrainError(
                f"--resume: the run has completed {done} iterations already, and --iterations "
                f"{cfg.iterations} would shrink it (it is sized for {saved_cfg.iterations}); "
                f"pass --iterations {saved_cfg.iterations} to continue it, or more to extend it"
            )
        raise TrainError(
            f"--resume: the run is sized for {saved_cfg.iterations} iterations and cannot "
            f"shrink to {cfg.iterations}; pass --iterations {saved_cfg.iterations} (with "
            f"--stop-after {cfg.iterations - done} to stop at iteration {cfg.iterations}), "
            f"or more to extend it"
        )
    extending = cfg.iterations > saved_cfg.iterations
    if extending:
        previous.append(saved_cfg.iterations)
    return RunPlan(
        dataclasses.replace(saved_cfg, iterations=cfg.iterations), saved["seed"], out, True, previous, extending
    )


def start_state(plan: RunPlan):
    """``(compiled step, state, first iteration)``: a fresh state, or the newest checkpoint
    that restores (grown to the config if the run is being extended); the step compiled."""
    cfg = plan.config
    env, init, step = make_algorithm(cfg)
    t0 = time.perf_counter()
    init_jit = jax.jit(init)
    state = init_jit(jax.random.PRNGKey(plan.seed))
    start = 0
    if plan.resume and not checkpoint.all_steps(plan.checkpoint_dir):
        # interrupted before its first checkpoint: nothing to restore, so it starts over
        print("note: --resume: the run has no checkpoint yet; starting it from iteration 0", file=sys.stderr)
        runs.truncate_metrics(plan.out, 0)
    elif plan.resume:
        # the newest valid checkpoint, written before or after any extension, grown to cfg
        state, start, skipped = restore.restore_latest(
            plan.checkpoint_dir,
            cfg,
            env,
            plan.previous_iterations,
            like=jax.eval_shape(init_jit, jax.random.PRNGKey(plan.seed)),
        )
        try:  # before anything in the folder changes
            runs.record_resume(plan.out, start)
        except ValueError as err:
            raise TrainError(str(err)) from None
        if plan.extending:
            plan.write_config()
            print(f"extended the run from {plan.previous_iterations[-1]} to {cfg.iterations} iterations")
        if skipped:
            print(checkpoint.describe_skipped(plan.checkpoint_dir, skipped, start), file=sys.stderr)
            aside = checkpoint.set_aside(plan.checkpoint_dir, [s for s, _ in skipped])
            print(
                f"note: moved the skipped checkpoint(s) to {aside}; iterations after {start} run again", file=sys.stderr
            )
        runs.truncate_metrics(plan.out, start)
        print(f"resumed from checkpoint at iteration {start}")
    compiled = jax.jit(step).lower(state).compile()
    print(f"compiled init + step in {time.perf_counter() - t0:.1f} s")
    return compiled, state, start


SHOWN = ("collection_return", "learner_return", "supervisor_return", "pets_return")


def run_iterations(plan: RunPlan, compiled, state, start: int, stop: int, logger, args) -> None:
    """Iterations ``start+1 .. stop``: metrics appended and logged after each, a checkpoint
    every ``--checkpoint-every`` and at ``stop``; NaN/inf or an overflowing buffer stop the
    run with the last good checkpoint kept."""
    bar = tqdm(
        range(start, stop),
        initial=start,
        total=plan.config.iterations,
        disable=args.quiet,
        dynamic_ncols=True,
        desc=f"{plan.config.algo}/{plan.config.env}",
    )
    try:
        for i in bar:
            t = time.perf_counter()
            new_state, metrics = compiled(state)
            metrics = runs.to_python(jax.device_get(metrics))
            metrics["seconds"] = time.perf_counter() - t
            metrics.update(runs.machine_load())
            if metrics.get("nonfinite"):
                runs.append_metrics(plan.out, [metrics])
                logger.log_metrics(i + 1, metrics)
                raise TrainError(
                    f"NaN/inf in training at iteration {i + 1} (metrics written to {plan.out}); "
                    f"the last good checkpoint is kept in {plan.checkpoint_dir}. Try a smaller "
                    f"learning rate or another seed."
                )
            if metrics.get("overflowed"):
                raise TrainError("a dataset buffer overflowed: more iterations ran than the run was sized for")
            state = new_state
            runs.append_metrics(plan.out, [metrics])
            logger.log_metrics(i + 1, metrics)
            post = {k.split("_")[0][:5]: f"{metrics[k]:.1f}" for k in SHOWN if metrics.get(k) is not None}
            bar.set_postfix({**post, "s/it": f"{metrics['seconds']:.1f}"})
            if args.quiet:
                print(json.dumps({k: metrics.get(k) for k in ("iteration", *SHOWN, "seconds")}))
            if (i + 1) % args.checkpoint_every == 0 or i + 1 == stop:
                checkpoint.save(plan.checkpoint_dir, i + 1, state)
    finally:
        bar.close()


def finish(plan: RunPlan, args, stop: int, logger) -> None:
    """``summary.json`` and the return summaries, the plot, and (``--regret``, FIT, run
    complete) the empirical regret."""
    rows = runs.read_metrics(plan.out)
    if rows:
        summary = runs.write_summary(plan.out, plan.config, plan.seed, rows)
        for key in SHOWN:
            line = runs.summarize_returns(rows, key)
            if line:
                print(line)
        print(runs.format_final(summary))
    if not args.no_plot:
        png = plot_returns([plan.out], os.path.join(plan.out, "returns.png"))
        print(f"plot: {png}")
        logger.log_image("returns", png, stop)
    if args.regret and plan.config.algo == "fit" and stop == plan.config.iterations:
        r = analyse_run(plan.out, args.regret_states)
        print(
            f"regret: {r['regret'][-1]:.4g} after {r['iterations']} iterations, growth exponent "
            f"{r['growth_exponent']:.2f}; wrote {os.path.join(plan.out, 'regret.json')}"
        )


def train(args) -> int:
    """One ``train.py`` invocation: plan the run folder, start or restore, iterate, finish."""
    logger_kind = getattr(args, "logger", "none")
    try:
        loggers.require(logger_kind)  # before any work: a missing package fails at once
    except loggers.LoggerUnavailable as err:
        raise TrainError(str(err)) from None
    cfg = config_from_args(args)
    if args.show_config:
        for path, value in setting_paths(cfg):
            print(f"{path}={json.dumps(value)}")
        return 0
    plan = plan_run(args, cfg)
    cfg = plan.config
    preset = dataclasses.replace(get_preset(cfg.preset, cfg.env), ensemble=cfg.ensemble, planner=cfg.planner)
    print(f"{cfg.algo.upper()} on {cfg.env}, {cfg.iterations} iterations, seed {plan.seed} -> {plan.out}")
    every = cfg.supervisor_rollouts_every
    print(
        preset.describe()
        + (f"; learner {cfg.learner.kind}" if cfg.algo == "fit" else "")
        + (f"; a supervisor MPC episode into its model data every {every} iterations" if every else "")
    )
    compiled, state, start = start_state(plan)
    stop = cfg.iterations if args.stop_after is None else min(cfg.iterations, start + args.stop_after)
    logger = loggers.make_logger(
        logger_kind,
        plan.out,
        {"config": dataclasses.asdict(cfg), "seed": plan.seed},
        resume_step=start if plan.resume else None,
    )
    try:
        run_iterations(plan, compiled, state, start, stop, logger, args)
        finish(plan, args, stop, logger)
    finally:
        logger.close()
    return 0


def _fail(msg: str) -> int:
    print(f"train.py: error: {msg}", file=sys.stderr)
    return 2


def main(argv=None) -> int:
    """``train.py`` / ``fitjax-train``: configure the CPU, parse the flags, train."""
    args = build_parser().parse_args(argv)
    configure_cpu()
    try:
        return train(args)
    except (TrainError, ValueError, CheckpointError, FileNotFoundError) as err:
        return _fail(str(err))
    except KeyboardInterrupt:
        print("\ninterrupted: the last checkpoint is kept; continue with --resume", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
