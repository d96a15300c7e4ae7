"""The policy a user would train instead: brax's SAC on a MuJoCo Playground task, with the
decisions fitjax's adapter makes (the same action repeat and episode length), its return
against environment steps and wall-clock, for a side-by-side with FIT's learner and PETS.

    python benchmarks/sac_baseline.py --task CartpoleSwingup --steps 100000 --seed 0

Starts from Playground's tuned SAC settings (``brax_sac_config``: 2×256 networks, layer-normed
Q, discount 0.99, learning rate 1e-3, batch 512, 8 gradient updates per actor step) with a CPU
budget: ``--steps`` control steps (Playground's own runs use 5M), ``--envs`` parallel actors
and ``--evals`` evaluations (each ``--eval-episodes`` deterministic episodes; brax's evaluator).
Writes ``--out`` (default ``benchmarks/results/control_suite/sac/<task>-s<seed>.json``, where
``python -m fitjax.study suite`` puts SAC beside FIT and PETS): the settings, the
versions, and one row per evaluation with control steps, fitjax decisions (control steps /
action repeat), wall-clock seconds since training started (compilation included) and the mean
episode return, rewritten after every evaluation (``finished`` turns true at the end).
``--quick``: a smoke run of the script. Needs the extra ``[playground]`` (brax comes with it).
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import sys
import time

import _common as C
from fitjax import envs
from fitjax.runs import write_json_atomic


def parse_args(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--task", default="CartpoleSwingup", help="a Playground task name")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--steps", type=int, default=100_000, help="control steps of training")
    parser.add_argument("--envs", type=int, default=16, help="parallel actors")
    parser.add_argument("--evals", type=int, default=10, help="evaluations (brax's num_evals)")
    parser.add_argument("--eval-episodes", type=int, default=16)
    parser.add_argument("--min-replay", type=int, default=4096, help="transitions (decisions) before learning")
    parser.add_argument("--action-repeat", type=int, default=None, help="default: fitjax.envs.playground's")
    parser.add_argument("--episode-length", type=int, default=None, help="control steps (default: the task's)")
    parser.add_argument("--out", default=None)
    parser.add_argument("--quick", action="store_true", help="tiny settings: a smoke run of the script")
    parser.add_argument("--child", action="store_true", help=argparse.SUPPRESS)  # parse_quick reads it
    quick = dict(steps=1024, envs=4, evals=2, eval_episodes=2, min_replay=32, episode_length=64)
    return C.parse_quick(parser, quick, argv)


def _brax_on_current_jax() -> None:
    """brax 0.14.2 still calls ``jax.device_put_replicated`` / ``device_put_sharded``, which
    jax 0.10 removed; give it jax's drop-in replacement (``jax.device_put`` of the stacked
    values, one row per device)."""
    import jax
    import jax.numpy as jnp

    def replicated(x, devices):
        return jax.device_put(jax.tree.map(lambda a: jnp.stack([jnp.asarray(a)] * len(devices)), x), devices[0])

    def sharded(shards, devices):
        return jax.device_put(jax.tree.map(lambda *a: jnp.stack(a), *shards), devices[0])

    for name, fn in (("device_put_replicated", replicated), ("device_put_sharded", sharded)):
        try:
            getattr(jax, name)
        except AttributeError:
            setattr(jax, name, fn)


def sac_settings(args, task) -> dict:
    """brax ``sac.train`` keyword arguments: Playground's tuned SAC with this run's budget."""
    from mujoco_playground.config import dm_control_suite_params

    tuned = dm_control_suite_params.brax_sac_config(task.playground_name).to_dict()
    network = tuned.pop("network_factory", {})
    tuned.pop("num_resets_per_eval", None)
    tuned.update(
        num_timesteps=args.steps,
        num_evals=args.evals,
        num_envs=args.envs,
        num_eval_envs=args.eval_episodes,
        episode_length=task.episode_length,
        action_repeat=task.action_repeat,
        min_replay_size=args.min_replay,
        max_replay_size=max(args.steps // task.action_repeat, args.min_replay),  # transitions: all of them
        seed=args.seed,
        deterministic_eval=True,
    )
    if args.quick:
        tuned.update(batch_size=32, grad_updates_per_step=1)
    return {**tuned, "network": network}


def main(argv=None) -> int:
    args = parse_args(argv)
    try:
        from brax.training.agents.sac import networks as sac_networks
        from brax.training.agents.sac import train as sac
        from mujoco_playground import registry, wrapper
    except ImportError as err:
        print(f"sac_baseline needs the extra [playground] (pip install -e '.[playground]'): {err}", file=sys.stderr)
        return 2
    _brax_on_current_jax()
    options = {k: v for k, v in (("action_repeat", args.action_repeat), ("episode_length", args.episode_length)) if v}
    task = envs.playground(args.task, **options)
    settings = sac_settings(args, task)
    network = settings.pop("network")
    config = registry.get_default_config(args.task)
    config.episode_length = task.episode_length
    make = lambda: registry.load(args.task, config=config, config_overrides={"impl": "jax"})
    out = args.out or os.path.join(C.RESULTS, "control_suite", "sac", f"{args.task}-s{args.seed}.json")
    os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
    rows, start = [], time.perf_counter()
    record = {
        "task": args.task,
        "env": task.name,
        "seed": args.seed,
        "action_repeat": task.action_repeat,
        "episode_length": task.episode_length,
        "horizon": task.horizon,
        "sac": {**settings, "network": network},
        "machine": C.machine_info(),
        "finished": False,
        "curve": rows,
    }

    def save(**fields) -> None:
        """The record so far, after every evaluation: a run stopped midway keeps its curve."""
        record.update(fields, final_return=rows[-1]["return"], train_seconds=round(time.perf_counter() - start, 2))
        write_json_atomic(out, record, indent=2)

    def progress(step, metrics):
        if "eval/episode_reward" not in metrics:
            return
        rows.append(
            {
                "control_steps": int(step),
                "decisions": int(step) // task.action_repeat,
                "seconds": round(time.perf_counter() - start, 2),
                "return": float(metrics["eval/episode_reward"]),
                "return_std": float(metrics.get("eval/episode_reward_std", float("nan"))),
            }
        )
        print(json.dumps(rows[-1]), flush=True)
        save()

    sac.train(
        environment=make(),
        eval_env=make(),
        wrap_env_fn=wrapper.wrap_for_brax_training,
        network_factory=functools.partial(sac_networks.make_sac_networks, **network),
        progress_fn=progress,
        **settings,
    )
    if not rows:
        print("SAC finished without an evaluation", file=sys.stderr)
        return 1
    save(finished=True)
    print(
        f"SAC on {args.task}, seed {args.seed}: return {rows[-1]['return']:.1f} after {rows[-1]['control_steps']} "
        f"control steps ({rows[-1]['decisions']} decisions), {record['train_seconds']:.0f} s; wrote {out}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
