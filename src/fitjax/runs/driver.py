"""The training driver: one run folder per seed, trained as one compiled program.

:func:`train` is what ``train.py``, the study, the benchmarks and users' scripts call. It
prepares (or resumes) a run folder per seed, builds the algorithm once, vmaps ``init``, ``step``
and the evaluations over the seeds (one seed: no vmap), and after each iteration evaluates what
is due, appends one ``metrics.jsonl`` row per seed, calls the callbacks, and saves a checkpoint
per seed every ``checkpoint_every`` iterations. Each folder is an ordinary run: resumable and
extendable on its own or with the others.

Every run folder is locked while the driver writes it (a second writer gets a one-line error);
a metrics row cut off by a crash is dropped on resume, as a corrupt checkpoint is skipped.
"""

from __future__ import annotations

import collections
import concurrent.futures
import contextlib
import dataclasses
import json
import os
import sys
import threading
import time
from collections.abc import Callable, Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from tqdm import tqdm

from fitjax.algorithms.config import RunConfig, config_from_dict, setting_paths
from fitjax.runs import checkpoint, folder, loggers, restore

# A callback gets the iteration just completed and one metrics row per seed (seed order).
Callback = Callable[[int, list[dict[str, Any]]], None]
# A finisher gets a finished run's folder and configuration (the regret analysis, say).
Finisher = Callable[[str, RunConfig], None]
# Settings a resume may change: the run's length (an extension) and the devices its labels are
# split over (the labels are the same on any number, docs/multi-device.md), and the episodes of
# the final evaluation (it trains nothing).
RESUMABLE_CHANGES = ("iterations", "label_devices", "final_eval_episodes")
SHOWN = ("collection_return", "learner_return", "supervisor_return", "pets_return")


class TrainError(Exception):
    """A problem with the run asked for, reported as one line (the CLI exits with code 2)."""


@dataclasses.dataclass
class SeedFolder:
    """One seed's run folder and how this invocation continues it."""

    seed: int
    out: str
    previous_iterations: list[int] = dataclasses.field(default_factory=list)
    start: int = 0

    @property
    def checkpoint_dir(self) -> str:
        return os.path.join(os.path.abspath(self.out), folder.CHECKPOINT_DIR)


def seed_folders(out_dir: str, seeds: Sequence[int]) -> list[str]:
    """The run folder of each seed: ``out_dir`` itself for one seed, ``out_dir.format(seed=s)``
    when it holds ``{seed}``, else ``out_dir/seed-<s>``."""
    if "{seed}" in out_dir:
        return [out_dir.format(seed=s) for s in seeds]
    if len(seeds) == 1:
        return [out_dir]
    return [os.path.join(out_dir, f"seed-{s}") for s in seeds]


def _parts_record(env, learner, supervisor) -> dict[str, str]:
    """Which parts of a run are the user's own objects (a resume needs them passed again)."""
    name = lambda x: f"{type(x).__module__}.{type(x).__qualname__}"
    parts = {"env": env, "learner": learner, "supervisor": supervisor}
    return {k: name(v) for k, v in parts.items() if v is not None}


def config_differences(saved: RunConfig, given: RunConfig) -> list[str]:
    """``path: saved -> given`` for each setting that differs (but :data:`RESUMABLE_CHANGES`)."""
    a = dict(setting_paths(saved))
    b = dict(setting_paths(given))
    return [
        f"{k}={json.dumps(a[k])} (saved) vs {json.dumps(b.get(k))}"
        for k in a
        if k not in RESUMABLE_CHANGES and a[k] != b.get(k)
    ]


def _write_record(run: SeedFolder, config: RunConfig, parts: dict[str, str]) -> None:
    record = {"config": dataclasses.asdict(config), "seed": run.seed}
    if run.previous_iterations:
        record["extended_from"] = run.previous_iterations
    if parts:
        record["own_parts"] = parts
    folder.write_json_atomic(os.path.join(run.out, folder.CONFIG_FILE), record, sort_keys=True)


def _plan_new(run: SeedFolder, config: RunConfig, parts: dict[str, str]) -> None:
    if os.path.exists(os.path.join(run.out, folder.METRICS_FILE)):
        raise TrainError(f"{run.out!r} already holds a run; resume it (--resume) or choose another --out")
    _write_record(run, config, parts)
    folder.write_json_atomic(os.path.join(run.out, folder.VERSIONS_FILE), folder.versions())


def saved_config(run_dir: str) -> tuple[dict, RunConfig]:
    """A run folder's ``config.json`` record and its :class:`RunConfig` (one-line errors)."""
    saved = folder.read_run_config(run_dir)
    try:
        return saved, config_from_dict(saved["config"])
    except (KeyError, TypeError, ValueError) as err:
        path = os.path.join(run_dir, folder.CONFIG_FILE)
        raise TrainError(f"{path}: not a configuration this fitjax reads ({err!r})") from None


def _plan_resume(run: SeedFolder, config: RunConfig, parts: dict[str, str]) -> RunConfig:
    """The saved configuration with ``config``'s iteration count; refuses a contradiction, a
    shrink, or a run whose own parts were not passed again."""
    saved, saved_cfg = saved_config(run.out)
    if saved["seed"] != run.seed:
        raise TrainError(f"--resume: {run.out!r} holds seed {saved['seed']}, not seed {run.seed}")
    differences = config_differences(saved_cfg, config)
    if differences:
        raise TrainError(
            f"--resume: {run.out!r} was trained with other settings: {'; '.join(differences)}. "
            "Drop the contradicting options, or start a new run with another --out"
        )
    missing = sorted(set(saved.get("own_parts", {})) - set(parts))
    if missing:
        raise TrainError(
            f"--resume: {run.out!r} was trained with its own {', '.join(missing)} "
            f"({', '.join(saved['own_parts'][m] for m in missing)}); resume it from Python with "
            "fitjax.runs.train(..., resume=True) and the same objects"
        )
    run.previous_iterations = [int(n) for n in saved.get("extended_from", [])]
    done = checkpoint.latest_step(run.checkpoint_dir) or 0
    if config.iterations < saved_cfg.iterations:
        hint = f"pass --iterations {saved_cfg.iterations} to continue it (with --stop-after to stop early), or more"
        raise TrainError(
            f"--resume: the run in {run.out!r} is sized for {saved_cfg.iterations} iterations ({done} done) and "
            f"cannot shrink to {config.iterations}; {hint} to extend it"
        )
    if config.iterations > saved_cfg.iterations:
        run.previous_iterations.append(saved_cfg.iterations)
    return dataclasses.replace(saved_cfg, **{k: getattr(config, k) for k in RESUMABLE_CHANGES})


def _stack(states: list[Any]) -> Any:
    return jax.tree.map(lambda *xs: np.stack([np.asarray(x) for x in xs]), *states)


def _index(tree: Any, i: int) -> Any:
    return jax.tree.map(lambda x: x[i], tree)


def _placed(compiled, arg):
    """``compiled(arg)`` with ``arg`` on the devices ``compiled`` was built for (a step that
    labels over several devices returns its state there; an evaluation runs on one)."""
    return compiled(jax.device_put(arg, compiled.input_shardings[0][0]))


class _Functions:
    """An algorithm's functions, vmapped over seeds when there are several, with each one's
    executable once compiled (kept by a :class:`ProgramCache`)."""

    def __init__(self, algorithm, num_seeds: int):
        self.batched = num_seeds > 1
        self.num_seeds = num_seeds
        wrap = (lambda f: jax.jit(jax.vmap(f))) if self.batched else jax.jit
        self.init = wrap(algorithm.init)
        # One seed's state shapes, from the trace of the init that compile() lowers (tracing
        # a task's physics costs seconds: trace it once).
        keys = jax.ShapeDtypeStruct((num_seeds, 2) if self.batched else (2,), jnp.uint32)
        like = jax.eval_shape(self.init, keys)
        unbatch = lambda x: jax.ShapeDtypeStruct(x.shape[1:], x.dtype, weak_type=x.weak_type)
        self.like = jax.tree.map(unbatch, like) if self.batched else like
        self.step = wrap(algorithm.step)
        self.evaluations = [(e, wrap(e.evaluate)) for e in algorithm.evaluations]
        self.compiled: dict[str, Any] = {}


class ProgramCache:
    """Compiled programs kept between the :func:`train` calls of one process that are given it.

    A script, notebook or test suite that trains a configuration again — a resume, an extension,
    another set of as many seeds, the same run in another folder — then neither traces nor
    compiles it again: ``train(..., programs=cache)``. An entry is keyed by the configuration,
    the seed count and your own parts (by their hash: a frozen dataclass by value, another
    object by identity); the ``size`` most recently used are kept. The cache holds traced
    functions: after you change the code of a task, learner or supervisor, use a new cache."""

    def __init__(self, size: int = 8):
        if size < 1:
            raise ValueError(f"ProgramCache size must be >= 1, got {size}")
        self.size = size
        self._functions: collections.OrderedDict[tuple, tuple[Any, _Functions]] = collections.OrderedDict()
        self._shapes: collections.OrderedDict[tuple, Any] = collections.OrderedDict()
        self._lock = threading.Lock()

    def _get(self, table, key, make):
        try:
            hash(key)
        except TypeError:  # an unhashable part: nothing to key on
            return make()
        if key[0].supervisor_from:  # the frozen supervisor is read from a folder that may change
            return make()
        with self._lock:
            if key in table:
                table.move_to_end(key)
                return table[key]
        value = make()
        with self._lock:
            table[key] = value
            while len(table) > self.size:
                table.popitem(last=False)
        return value

    def functions(self, config: RunConfig, num_seeds: int, env, learner, supervisor, own_env: bool):
        """``(env, functions)`` for ``config``; ``env`` is the task built for
        ``config`` (``own_env`` false: any build of it will do) or the user's object."""
        key = (config, num_seeds, env if own_env else None, learner, supervisor)

        def make():
            built_env, algorithm = restore.build_algorithm(config, env, learner, supervisor)
            return built_env, _Functions(algorithm, num_seeds)

        return self._get(self._functions, key, make)

    def shapes(self, config: RunConfig, env, learner=None, supervisor=None):
        """:func:`fitjax.runs.restore.state_shapes`, kept (a resume of an extended run asks for
        each earlier length's, and tracing ``init`` traces the task's physics)."""
        with self._lock:
            for (cfg, _, _, own_learner, own_supervisor), (built_env, fns) in self._functions.items():
                if built_env is env and (cfg, own_learner, own_supervisor) == (config, learner, supervisor):
                    return fns.like  # a program of this configuration traced them
        key = (config, env, learner, supervisor)
        return self._get(self._shapes, key, lambda: restore.state_shapes(config, env, learner, supervisor))


class _Program:
    """One :func:`train` call's compiled programs: the functions' executables, compiled side by
    side (or reused), and when each was ready."""

    def __init__(self, functions: _Functions):
        self.functions = functions
        self.batched = functions.batched
        self.num_seeds = functions.num_seeds
        self._like = functions.like
        self.init = self.step = None
        self.evaluations: list = []

    def compile(self, start: int, stop: int, last: int) -> None:
        """Start compiling ``init``, the step and each evaluation due in iterations
        ``start+1 .. stop`` from abstract shapes, side by side in background threads (XLA
        compiles outside the GIL): training starts once ``init`` and the step are ready, and an
        evaluation due later compiles while the first iterations run. An executable compiled by
        an earlier call is reused (0 compile seconds)."""
        fns = self.functions
        batch = lambda x: jax.ShapeDtypeStruct((self.num_seeds, *x.shape), x.dtype)
        like = jax.tree.map(batch, self._like) if self.batched else self._like
        key = jax.ShapeDtypeStruct((self.num_seeds, 2) if self.batched else (2,), jnp.uint32)
        due = [(e, fn) for e, fn in fns.evaluations if any(e.is_due(i, last) for i in range(start + 1, stop + 1))]
        jobs = [("init", fns.init, key), ("step", fns.step, like)]
        jobs += [(e.name, fn, like) for e, fn in due]
        self._seconds: dict[str, float] = {}
        self._order = [name for name, _, _ in jobs]
        t_start = time.perf_counter()

        def build(name, fn, args):
            t0 = time.perf_counter()
            compiled = fns.compiled.get(name)
            if compiled is None:
                compiled = fns.compiled[name] = fn.lower(args).compile()
            self._seconds[name] = time.perf_counter() - t0
            self._ready[name] = time.perf_counter() - t_start
            return compiled

        self._ready: dict[str, float] = {}
        self._t_start = t_start
        todo = [job for job in jobs if job[0] not in fns.compiled]
        self._pool = concurrent.futures.ThreadPoolExecutor(max_workers=max(1, min(len(todo), os.cpu_count() or 1)))
        futures = {name: self._pool.submit(build, name, fn, args) for name, fn, args in jobs}
        self.init = lambda keys: _placed(futures["init"].result(), keys)
        self.step = lambda state: _placed(futures["step"].result(), state)
        self.evaluations = [(e, lambda state, f=futures[e.name]: _placed(f.result(), state)) for e, _ in due]
        self._futures = futures

    def mark_started(self) -> None:
        """Note that the initial state is ready (training starts once the step is, too)."""
        self._state_ready = time.perf_counter() - self._t_start

    def compile_seconds(self) -> dict[str, float]:
        """Once every program has compiled: each one's compile seconds (they overlap), and
        ``ready``: seconds from the start of compiling to the first iteration (the initial
        state computed and the step compiled)."""
        for f in self._futures.values():
            f.result()
        out = {name: round(self._seconds[name], 2) for name in self._order}
        out["ready"] = round(max(self._ready["step"], getattr(self, "_state_ready", 0.0)), 2)
        return out

    def close(self) -> None:
        """Stop compiling what has not started (after an error, say)."""
        if getattr(self, "_pool", None) is not None:
            self._pool.shutdown(wait=False, cancel_futures=True)

    def rows(self, tree: Any, n: int) -> list[dict[str, Any]]:
        """Per-seed JSON-friendly metrics of a (batched) metrics dict."""
        tree = jax.device_get(tree)
        if not self.batched:
            return [folder.to_python(tree)]
        return [folder.to_python(_index(tree, i)) for i in range(n)]


def _planned_start(runs: list[SeedFolder], resume: bool) -> int:
    """The iteration a run continues from if its newest checkpoints restore (0 when new)."""
    if not resume:
        return 0
    return min(checkpoint.latest_step(r.checkpoint_dir) or 0 for r in runs)


def _start_states(runs: list[SeedFolder], program: _Program, config, env, resume: bool, parts, shapes, say):
    """The states to continue from: fresh, or each folder's newest checkpoint that restores."""
    keys = np.stack([np.asarray(jax.random.PRNGKey(r.seed)) for r in runs])
    fresh = program.init(keys if program.batched else keys[0])
    if not resume:
        return fresh
    like = program._like
    states = []
    for i, run in enumerate(runs):
        if not checkpoint.all_steps(run.checkpoint_dir):
            say(f"note: {run.out}: no checkpoint yet; starting it from iteration 0", err=True)
            folder.truncate_metrics(run.out, 0)
            states.append(_index(fresh, i) if program.batched else fresh)
            continue
        state, run.start, skipped = restore.restore_latest(
            run.checkpoint_dir, config, env, run.previous_iterations, like=like, shapes=shapes, **parts
        )
        if skipped:
            say(checkpoint.describe_skipped(run.checkpoint_dir, skipped, run.start), err=True)
            aside = checkpoint.set_aside(run.checkpoint_dir, [s for s, _ in skipped])
            say(f"note: moved the skipped checkpoint(s) to {aside}; iterations after {run.start} run again", err=True)
        dropped = folder.repair_metrics(run.out)
        if dropped:
            say(f"note: {run.out}: dropped a metrics row cut off mid-write ({dropped} bytes)", err=True)
        folder.truncate_metrics(run.out, run.start)
        folder.record_resume(run.out, run.start)
        states.append(state)
    starts = {r.start for r in runs}
    if len(starts) > 1:
        listing = ", ".join(f"{r.out}: {r.start}" for r in runs)
        raise TrainError(
            f"--resume: the seeds' newest checkpoints are at different iterations ({listing}); resume each alone"
        )
    return _stack(states) if program.batched else states[0]


def train(
    config: RunConfig,
    out_dir: str,
    *,
    seeds: Sequence[int] = (0,),
    resume: bool = False,
    env=None,
    learner=None,
    supervisor=None,
    checkpoint_every: int = 5,
    stop_after: int | None = None,
    callbacks: Sequence[Callback] = (),
    logger: str = "none",
    progress: bool = True,
    plot: bool = True,
    on_finish: Sequence[Finisher] = (),
    echo: Callable[[str], None] | None = None,
    programs: ProgramCache | None = None,
) -> list[dict[str, Any]]:
    """Train ``config`` for each of ``seeds`` into its run folder (:func:`seed_folders`), as one
    vmapped program; returns each seed's ``summary.json``.

    ``resume`` continues the folders from their newest checkpoints (a larger
    ``config.iterations`` extends them). ``env``, ``learner``, ``supervisor``: your own parts
    (default: built from ``config``). ``callbacks`` are called after every iteration with the
    iteration and one metrics row per seed, ``on_finish`` with each run folder and the config once
    the run has completed all its iterations. ``stop_after`` stops (with a checkpoint) after that
    many iterations of this call. ``programs``: a :class:`ProgramCache` to reuse the compiled
    programs of earlier calls given it. Errors about the run asked for raise :class:`TrainError`."""
    say = _printer(echo, progress)
    seeds = [int(s) for s in seeds]
    if not seeds or len(set(seeds)) != len(seeds):
        raise TrainError(f"seeds must be distinct and at least one, got {seeds}")
    if checkpoint_every < 1 or (stop_after is not None and stop_after < 1):
        raise TrainError("checkpoint_every and stop_after must be >= 1")
    loggers.require(logger)
    if env is not None:
        from fitjax import envs

        config = dataclasses.replace(config, env=envs.task_name(env)) if config.env != envs.task_name(env) else config
    config.validate()
    parts = _parts_record(env, learner, supervisor)
    if not resume and env is None:  # a task that cannot be built fails before any folder is written
        from fitjax.algorithms.build import make_env

        env = make_env(config)
    runs = [SeedFolder(seed, out) for seed, out in zip(seeds, seed_folders(out_dir, seeds))]
    with contextlib.ExitStack() as locks:
        for run in runs:
            if resume and not os.path.exists(os.path.join(run.out, folder.CONFIG_FILE)):
                raise TrainError(f"--resume: {run.out!r} holds no run (missing {folder.CONFIG_FILE})")
            folder.prepare_run_dir(run.out)
            locks.enter_context(folder.lock_run(run.out))
        if resume:
            config = [_plan_resume(run, config, parts) for run in runs][0]
        else:
            for run in runs:
                _plan_new(run, config, parts)
        options = _Options(
            checkpoint_every, stop_after, (*callbacks,), logger, progress, plot, (*on_finish,), say, programs
        )
        return _train_locked(config, runs, resume, env, learner, supervisor, parts, options)


def _printer(echo, progress):
    def say(text: str, err: bool = False) -> None:
        if echo is not None:
            echo(text)
        elif progress or err:
            print(text, file=sys.stderr if err else sys.stdout)

    return say


@dataclasses.dataclass(frozen=True)
class _Options:
    """How :func:`train` reports and saves (its keyword arguments)."""

    checkpoint_every: int
    stop_after: int | None
    callbacks: tuple
    logger: str
    progress: bool
    plot: bool
    on_finish: tuple
    say: Callable
    programs: ProgramCache | None = None

    def stop(self, start: int, iterations: int) -> int:
        return iterations if self.stop_after is None else min(iterations, start + self.stop_after)


def _train_locked(config, runs, resume, env, learner, supervisor, parts, options: _Options):
    say = options.say
    programs = options.programs or ProgramCache(1)
    env, functions = programs.functions(config, len(runs), env, learner, supervisor, "env" in parts)
    extending = [r for r in runs if r.previous_iterations and r.previous_iterations[-1] < config.iterations]
    for run in runs:  # an extension is recorded before any state changes
        if run in extending:
            _write_record(run, config, parts)
    program = _Program(functions)
    object_parts = {"learner": learner, "supervisor": supervisor}
    planned = _planned_start(runs, resume)
    program.compile(planned, options.stop(planned, config.iterations), config.iterations)
    try:
        states = _start_states(runs, program, config, env, resume, object_parts, programs.shapes, say)
        state = jax.block_until_ready(states)
        program.mark_started()
        start = runs[0].start
        if resume and start:
            say(f"resumed from checkpoint at iteration {start}")
        if start != planned:  # a newest checkpoint did not restore: compile what the earlier start needs
            program.close()
            program.compile(start, options.stop(start, config.iterations), config.iterations)
        return _train_started(program, state, config, runs, resume, start, options)
    finally:
        program.close()


def _train_started(program, state, config, runs, resume: bool, start: int, options: _Options):
    say, stop = options.say, options.stop(start, config.iterations)
    record = {"config": dataclasses.asdict(config)}
    logs = [
        loggers.make_logger(options.logger, r.out, {**record, "seed": r.seed}, resume_step=start if resume else None)
        for r in runs
    ]
    try:
        state = _iterate(program, state, runs, config, start, stop, logs, options)
        seconds = program.compile_seconds()
        for run in runs:
            folder.write_json_atomic(os.path.join(run.out, "compile.json"), seconds)
        compiled = ", ".join(f"{k} {v:.1f} s" for k, v in seconds.items() if k != "ready")
        say(f"compiled side by side: {compiled}; the first iteration started at {seconds['ready']:.1f} s")
        return [_finish(r, config, stop, logs[i], options) for i, r in enumerate(runs)]
    finally:
        for log in logs:
            log.close()


def _iterate(program, state, runs, config, start: int, stop: int, logs, options: _Options):
    n = len(runs)
    bar = tqdm(
        range(start, stop),
        initial=start,
        total=config.iterations,
        disable=not options.progress,
        dynamic_ncols=True,
        desc=f"{config.algo}/{config.env}" + (f" x{n} seeds" if n > 1 else ""),
    )
    try:
        for i in bar:
            t = time.perf_counter()
            new_state, metrics = program.step(state)
            for evaluation, evaluate in program.evaluations:
                if evaluation.is_due(i + 1, config.iterations):
                    metrics = {**metrics, **evaluate(new_state)}
            rows = program.rows(metrics, n)
            seconds = time.perf_counter() - t
            machine = {"seconds": seconds, **folder.machine_load(), "vmapped_seeds": n}
            rows = [{**row, **machine} for row in rows]
            bad = [r.seed for r, row in zip(runs, rows) if row.get("nonfinite")]
            if bad:
                for run, row, log in zip(runs, rows, logs):
                    folder.append_metrics(run.out, [row])
                    log.log_metrics(i + 1, row)
                raise TrainError(
                    f"NaN/inf in training at iteration {i + 1} (seed(s) {bad}; metrics written); the last good "
                    f"checkpoint is kept in {runs[0].checkpoint_dir}. Try a smaller learning rate or another seed"
                )
            if any(row.get("overflowed") for row in rows):
                raise TrainError("a dataset buffer overflowed: more iterations ran than the run was sized for")
            state = new_state
            for run, row, log in zip(runs, rows, logs):
                folder.append_metrics(run.out, [row])
                log.log_metrics(i + 1, row)
            for callback in options.callbacks:
                callback(i + 1, rows)
            shown = {k.split("_")[0][:5]: f"{rows[0][k]:.1f}" for k in SHOWN if rows[0].get(k) is not None}
            bar.set_postfix({**shown, "s/it": f"{seconds:.1f}"})
            if (i + 1) % options.checkpoint_every == 0 or i + 1 == stop:
                for j, run in enumerate(runs):
                    checkpoint.save(run.checkpoint_dir, i + 1, _index(state, j) if program.batched else state)
    finally:
        bar.close()
    return state


def _finish(run: SeedFolder, config: RunConfig, stop: int, log, options: _Options):
    """``summary.json``, the return summaries, the plot, and (run complete) the finishers."""
    say = options.say
    rows = folder.read_metrics(run.out)
    summary = folder.write_summary(run.out, config, run.seed, rows)
    for key in SHOWN:
        line = folder.summarize_returns(rows, key)
        if line:
            say(f"{run.out}: {line}")
    say(folder.format_final(summary))
    if options.plot:
        from fitjax.runs.plotting import plot_returns

        png = plot_returns([run.out], os.path.join(run.out, "returns.png"))
        say(f"plot: {png}")
        log.log_image("returns", png, stop)
    if stop == config.iterations:
        for finisher in options.on_finish:
            finisher(run.out, config)
    return summary
