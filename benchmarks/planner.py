"""Benchmark the TS-inf CEM planner: seconds per plan and per relabelled state, achieved GFLOP/s
of the ensemble forward passes next to a plain jitted matmul of the same shapes, what
bfloat16 does to the chosen actions, and the effect of fitjax's XLA CPU flags.

    python benchmarks/planner.py                     # reacher; smoke, cpu, pets, paper
    python benchmarks/planner.py --presets smoke,cpu --precisions float32
    python benchmarks/planner.py --quick --out-dir /tmp/b   # tiny harness check

FLOPs per plan = 2 x population x particles x horizon x (CEM iterations actually run) x MACs
of one member forward pass (sum of in x out over the layers). The matmul reference runs the
same chain of ``[E, population*particles/E, in] @ [E, in, out]`` products (``horizon x
iterations`` times, in a ``lax.scan``) with the planner's precision settings; relabel, which
plans ``relabel_chunk`` states per vmapped call, against the same chain with that many times
the rows. ``pets`` and ``paper`` run a reduced number of CEM iterations
(``--heavy-iterations``) and the per-plan times are also given scaled to the preset's
iterations (labelled). Every configuration runs in
a subprocess, with fitjax's XLA flags and (for ``--flags-presets``) with
``FITJAX_NO_XLA_FLAGS=1``.

Writes ``planner.csv`` and ``planner.md`` under ``--out-dir`` (default ``benchmarks/results``).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import tempfile
import time

import jax
import jax.numpy as jnp
import numpy as np

import _common as C
import fitjax
from fitjax import envs
from fitjax.core.buffer import buffer_add
from fitjax.core.rollout import batched_episodes, uniform_random_policy
from fitjax.supervisor import make_supervisor
from fitjax.supervisor.ensemble import DynamicsModel, swish
from fitjax.supervisor.presets import PRESETS, get_preset

SCRIPT = os.path.abspath(__file__)
PRECISIONS = ("float32", "bfloat16")
HEAVY = ("pets", "paper")


# ----------------------------------------------------------------------------- child


def layer_sizes(ens_cfg, input_size, obs_size):
    return (input_size, *ens_cfg.hidden_sizes, 2 * obs_size)


def matmul_chain(precision, steps, network=False, member_by_member=False):
    """Jitted ``steps`` x (chain of ``[E,M,i] @ [E,i,o]`` products), each step fed by the last.

    ``member_by_member``: the same products as E separate ``[M,i] @ [i,o]`` chains, one member
    after the other (the layout the planner's ensemble uses). ``network``: the ensemble's
    forward pass alone, i.e. the same chain plus the bias and fitjax's swish between layers,
    vmapped over the ``M`` rows as the planner vmaps its candidates (a bound for any planner
    on this network)."""
    bf16 = precision == "bfloat16"
    prec = None if bf16 else jax.lax.Precision.HIGHEST

    def product(h, w, spec):
        a, b = (h.astype(jnp.bfloat16), w.astype(jnp.bfloat16)) if bf16 else (h, w)
        return jnp.einsum(spec, a, b, precision=prec, preferred_element_type=jnp.float32)

    def layers(h, ws, spec, bias_of):
        for i, w in enumerate(ws):
            h = product(h, w, spec)
            if network:
                h = h + bias_of(w)  # a bias of the right shape
                if i < len(ws) - 1:
                    h = swish(h)
        return h

    def chain(h, ws):  # h [E, M, i]
        if member_by_member:
            return jnp.stack([layers(h[e], [w[e] for w in ws], "mi,io->mo", lambda w: w[0]) for e in range(h.shape[0])])
        return layers(h, ws, "emi,eio->emo", lambda w: w[:, :1, :])

    def run(x, ws):
        def body(x, _):
            if network:  # [E, M, i] -> M candidates of [E, 1, i], as the planner's vmap
                h = jax.vmap(lambda r: chain(r[:, None], ws)[:, 0], in_axes=1, out_axes=1)(x)
            else:
                h = chain(x, ws)
            return x + 1e-6 * h[..., :1], None

        return jax.lax.scan(body, x, None, length=steps)[0]

    return jax.jit(run)


def reference_timers(precision, steps, x0, ws):
    """Compiled matmul and network references in both layouts: ``{name: thunk}``."""
    out = {}
    for kind, network in (("matmul", False), ("network", True)):
        for layout, by_member in (("batched", False), ("members", True)):
            c, _ = C.timed_compile(matmul_chain(precision, steps, network, by_member), x0, ws)
            out[f"{kind}_{layout}"] = lambda c=c: c(x0, ws)
    return out


def best_of_layouts(t, prefix=""):
    """The faster layout of each reference (a plain matmul of these shapes is the better one)."""
    for kind in ("matmul", "network"):
        runs = {lay: t[f"{prefix}{kind}_{lay}"]["min"] for lay in ("batched", "members")}
        best = min(runs, key=runs.get)
        t[f"{prefix}{kind}"] = {"min": runs[best], "layout": best}


def child_main(a):
    env = envs.make(a["task"])
    preset = get_preset(a["preset"], a["task"])
    heavy = a["preset"] in HEAVY
    iters_cfg = preset.planner.cem.iterations
    planner_cfg = preset.planner
    if a.get("shared_noise") is not None:
        planner_cfg = dataclasses.replace(planner_cfg, shared_noise=a["shared_noise"])
    if heavy and a["heavy_iterations"]:
        planner_cfg = dataclasses.replace(
            planner_cfg, cem=dataclasses.replace(planner_cfg.cem, iterations=a["heavy_iterations"])
        )
    reps = 1 if heavy else a["reps"]
    data = {k: jnp.asarray(v) for k, v in np.load(a["data"]).items()}
    states = data["obs"][: a["relabel_states"]]
    n = int(states.shape[0])

    # One model, trained once in float32; each precision plans with the same parameters.
    sup32 = make_supervisor(env, preset.ensemble, planner_cfg)
    buf = buffer_add(sup32.empty_transitions(data["obs"].shape[0]), data)
    ens_state, _ = sup32.ensemble.train(sup32.ensemble.init(jax.random.PRNGKey(0)), buf, jax.random.PRNGKey(1))
    sizes = layer_sizes(preset.ensemble, sup32.ensemble.input_size, env.observation_size)
    macs = sum(i * o for i, o in zip(sizes[:-1], sizes[1:]))
    pop, particles, horizon = planner_cfg.cem.population, planner_cfg.num_particles, planner_cfg.horizon
    members = preset.ensemble.num_members
    rows, actions = [], {}
    k_plan, k_rel = jax.random.split(jax.random.PRNGKey(a["seed"]))
    action_range = float(np.mean(env.action_high - env.action_low))

    for precision in a["precisions"]:
        ens_cfg = dataclasses.replace(preset.ensemble, precision=precision)
        sup = make_supervisor(env, ens_cfg, planner_cfg)
        model = sup.ensemble.dynamics_model(ens_state)
        init_mean = sup.planner.initial_mean
        r = {"precision": precision, "noise": "shared" if planner_cfg.shared_noise else "fresh"}
        c_plan, r["plan_compile_s"] = C.timed_compile(sup.planner.plan, model, states[0], k_plan, init_mean)
        c_rel, r["relabel_compile_s"] = C.timed_compile(sup.planner.relabel, model, states, k_rel)
        # matmul references: same shapes/steps/precision as one plan (its CEM iterations run)
        its = int(c_plan(model, states[0], k_plan, init_mean)[1].iterations)
        xk, *wk = jax.random.split(jax.random.PRNGKey(5), len(sizes))
        x0 = jax.random.normal(xk, (members, pop * particles // members, sizes[0]), jnp.float32)
        ws = tuple(
            jax.random.normal(k, (members, i, o), jnp.float32) / np.sqrt(i)
            for k, i, o in zip(wk, sizes[:-1], sizes[1:])
        )
        timed = {
            "plan": lambda: c_plan(model, states[0], k_plan, init_mean),
            "relabel": lambda: c_rel(model, states, k_rel),
            **reference_timers(precision, horizon * its, x0, ws),
        }
        # relabel plans `chunk` states per vmapped call: its matmuls have chunk x the rows of a
        # plan's (and run faster), so it gets references of its own shapes.
        chunk = min(planner_cfg.relabel_chunk, n)
        if chunk > 1:
            x0_rel = jnp.tile(x0, (1, chunk, 1))
            timed.update({f"relabel_{k}": f for k, f in reference_timers(precision, horizon * its, x0_rel, ws).items()})
        # Interleaved rounds, best of each: the ratios compare like with like on a noisy machine.
        t = C.time_interleaved(timed, rounds=a["reps"] if not heavy else a["heavy_rounds"], budget_s=a["budget"])
        best_of_layouts(t)
        if chunk == 1:
            t["relabel_matmul"], t["relabel_network"] = t["matmul"], t["network"]
        else:
            best_of_layouts(t, "relabel_")
        r["matmul_layout"], r["network_layout"] = t["matmul"]["layout"], t["network"]["layout"]
        r["plan_s"], r["plan_reps"] = t["plan"]["min"], t["plan"]["n"]
        r["cem_iterations_run"] = its
        r["relabel_s"], r["relabel_reps"] = t["relabel"]["min"], t["relabel"]["n"]
        r["relabel_per_state_s"] = r["relabel_s"] / n
        actions[precision] = np.asarray(t["relabel"]["last"])
        if heavy or not a["count_relabel_iterations"]:
            rel_its = float(its)  # pets/paper: 1-2 iterations never stop early; quick: as the plan
        else:  # iterations the relabelled states actually ran (untimed vmap of plan, same keys)
            keys = jax.random.split(k_rel, n)
            infos = jax.jit(jax.vmap(lambda s, k: sup.planner.plan(model, s, k, init_mean)[1]))(states, keys)
            rel_its = float(np.mean(np.asarray(infos.iterations)))
        r["relabel_cem_iterations_mean"] = rel_its
        flop_plan = 2.0 * pop * particles * horizon * its * macs
        r["plan_gflops"] = flop_plan / r["plan_s"] / 1e9
        r["relabel_gflops"] = 2.0 * pop * particles * horizon * rel_its * macs * n / r["relabel_s"] / 1e9
        r["matmul_s"] = t["matmul"]["min"]
        r["matmul_gflops"] = flop_plan / r["matmul_s"] / 1e9
        r["network_gflops"] = flop_plan / t["network"]["min"] / 1e9
        r["relabel_rows_per_member"] = chunk * pop * particles // members
        r["relabel_matmul_gflops"] = chunk * flop_plan / t["relabel_matmul"]["min"] / 1e9
        r["plan_over_matmul"] = r["plan_gflops"] / r["matmul_gflops"]
        r["relabel_over_matmul"] = r["relabel_gflops"] / r["relabel_matmul_gflops"]
        r["network_over_matmul"] = r["network_gflops"] / r["matmul_gflops"]
        r["relabel_network_over_matmul"] = t["relabel_matmul"]["min"] / t["relabel_network"]["min"]
        if not heavy and a["breakdown"]:
            # What the time goes to: the same plan with the mean model (no TS sampling noise)
            # and with a free model (no network at all: CEM sampling, costs, top-k only).
            for name, m in (
                ("mean_model", sup.ensemble.dynamics_model(ens_state, deterministic=True)),
                ("no_model", DynamicsModel(predict=_free_predict, params=())),
            ):
                c, _ = C.timed_compile(sup.planner.plan, m, states[0], k_plan, init_mean)
                t = C.time_calls(
                    lambda c=c, m=m: c(m, states[0], k_plan, init_mean), reps=reps, budget_s=a["budget"], warmup=None
                )
                r[f"plan_{name}_s"] = t["median"]
        scale = iters_cfg / its if heavy and its != iters_cfg else 1.0
        r["scaled"] = scale != 1.0
        r["plan_s_scaled"] = r["plan_s"] * scale
        r["relabel_per_state_s_scaled"] = r["relabel_per_state_s"] * scale
        r.update(
            macs_per_forward=macs,
            population=pop,
            particles=particles,
            horizon=horizon,
            members=members,
            hidden=str(preset.ensemble.hidden_sizes),
            relabel_states=n,
            relabel_chunk=planner_cfg.relabel_chunk,
            cem_iterations_config=iters_cfg,
            flop_per_plan=flop_plan,
        )
        rows.append(r)
        print(
            {
                k: r[k]
                for k in (
                    "precision",
                    "plan_s",
                    "relabel_per_state_s",
                    "plan_gflops",
                    "matmul_gflops",
                    "plan_over_matmul",
                )
            },
            flush=True,
        )
    if "float32" in actions:
        for r in rows:
            diff = np.abs(actions[r["precision"]] - actions["float32"])
            r["mean_abs_da_vs_f32_rel"] = float(np.mean(diff) / action_range)
            r["max_abs_da_vs_f32_rel"] = float(np.max(diff) / action_range)
    C.emit_json({"rows": rows, "peak_rss_mb": C.peak_rss_mb(), "machine_info": C.machine_info()})


def _free_predict(params, obs, act, key):
    del params, act, key
    return obs * 0.999


# ----------------------------------------------------------------------------- parent


def random_episode(task, horizon, path, seed):
    """One uniform-random episode through MJX, saved for the children (no MJX in them)."""
    env = envs.make(task, **({"horizon": horizon} if horizon else {}))
    policy = uniform_random_policy(env)
    traj = jax.jit(lambda k: batched_episodes(env, policy, None, k, 1))(jax.random.PRNGKey(seed))
    np.savez(
        path, obs=np.asarray(traj.obs[0]), action=np.asarray(traj.actions[0]), next_obs=np.asarray(traj.next_obs[0])
    )


COLUMNS = [
    "task",
    "preset",
    "precision",
    "noise",
    "xla_flags_variant",
    "hidden",
    "members",
    "population",
    "particles",
    "horizon",
    "cem_iterations_config",
    "cem_iterations_run",
    "scaled",
    "plan_s",
    "plan_s_scaled",
    "relabel_states",
    "relabel_chunk",
    "relabel_s",
    "relabel_per_state_s",
    "relabel_per_state_s_scaled",
    "relabel_cem_iterations_mean",
    "macs_per_forward",
    "flop_per_plan",
    "plan_gflops",
    "relabel_gflops",
    "matmul_s",
    "matmul_gflops",
    "plan_over_matmul",
    "relabel_rows_per_member",
    "relabel_matmul_gflops",
    "relabel_over_matmul",
    "network_gflops",
    "network_over_matmul",
    "relabel_network_over_matmul",
    "matmul_layout",
    "network_layout",
    "plan_mean_model_s",
    "plan_no_model_s",
    "mean_abs_da_vs_f32_rel",
    "max_abs_da_vs_f32_rel",
    "plan_compile_s",
    "relabel_compile_s",
    "plan_reps",
    "relabel_reps",
    "peak_rss_mb",
]
MACHINE_COLUMNS = C.MACHINE_COLUMNS


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument(
        "--quick", action="store_true", help="tiny harness check: cartpole, smoke preset, 4 states, 1 rep, no breakdown"
    )
    parser.add_argument("--task", default="reacher")
    parser.add_argument("--presets", default=",".join(PRESETS[::-1]), help="comma list (smoke,cpu,pets,paper)")
    parser.add_argument("--precisions", default=",".join(PRECISIONS))
    parser.add_argument(
        "--flags-presets", default="smoke,cpu", help="presets also run with FITJAX_NO_XLA_FLAGS=1 ('' to skip)"
    )
    parser.add_argument(
        "--noise-presets",
        default="cpu,pets,paper",
        help="presets also run with the other TS-inf noise setting (shared <-> fresh)",
    )
    parser.add_argument(
        "--heavy-iterations",
        type=int,
        default=1,
        help="CEM iterations actually run for pets/paper (0: the preset's own); "
        "per-plan times are then also reported scaled",
    )
    parser.add_argument("--relabel-states", type=int, default=16, help="states per relabel call (heavy: 4)")
    parser.add_argument("--reps", type=int, default=9, help="interleaved timing rounds (best of)")
    parser.add_argument("--heavy-rounds", type=int, default=5, help="rounds for pets/paper")
    parser.add_argument("--budget", type=float, default=30.0, help="seconds per measurement before stopping")
    parser.add_argument("--no-breakdown", action="store_true", help="skip the mean-model / no-model plans")
    parser.add_argument("--horizon", type=int, default=0, help="env horizon of the random episode")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out-dir", default=C.RESULTS)
    parser.add_argument("--child", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.child:
        return child_main(json.loads(args.child))
    if args.quick:
        args.task, args.presets, args.flags_presets, args.noise_presets = "cartpole", "smoke", "smoke", "smoke"
        args.relabel_states, args.reps, args.horizon, args.budget = 4, 1, 10, 5.0
        args.no_breakdown = True
    envs.env_class(args.task)
    presets = args.presets.split(",")
    precisions = args.precisions.split(",")
    flags_presets = [p for p in args.flags_presets.split(",") if p]
    noise_presets = [p for p in args.noise_presets.split(",") if p]
    C.check_choices(presets, PRESETS, "preset")
    C.check_choices(precisions, PRECISIONS, "precision")
    os.makedirs(args.out_dir, exist_ok=True)
    fitjax.enable_compilation_cache()  # only the parent's MJX rollout, not the measured compiles
    t_start = time.perf_counter()
    rows = []
    with tempfile.TemporaryDirectory() as work:
        data = os.path.join(work, "episode.npz")
        random_episode(args.task, args.horizon, data, args.seed)
        for preset in presets:
            own_noise = get_preset(preset, args.task).planner.shared_noise
            variants = [("fitjax flags", True, None)]
            variants += [("no flags", False, None)] if preset in flags_presets else []
            variants += [("fitjax flags", True, not own_noise)] if preset in noise_presets else []
            for variant, flags, shared_noise in variants:
                spec = {
                    "task": args.task,
                    "preset": preset,
                    "precisions": precisions,
                    "data": data,
                    "relabel_states": 4 if preset in HEAVY else args.relabel_states,
                    "reps": args.reps,
                    "heavy_rounds": args.heavy_rounds,
                    "budget": args.budget,
                    "seed": args.seed,
                    "heavy_iterations": args.heavy_iterations,
                    "breakdown": not args.no_breakdown,
                    "count_relabel_iterations": not args.quick,
                    "shared_noise": shared_noise,
                }
                print(f"[{preset}, {variant}, noise {'own' if shared_noise is None else shared_noise}]", flush=True)
                out = C.run_child([SCRIPT, "--child", json.dumps(spec)], env=C.child_env(fitjax_flags=flags))
                mi = out["machine_info"]
                for r in out["rows"]:
                    r.update(
                        task=args.task,
                        preset=preset,
                        xla_flags_variant=variant,
                        peak_rss_mb=out["peak_rss_mb"],
                        **{k: mi[k] for k in MACHINE_COLUMNS},
                    )
                    rows.append(r)
    C.write_csv(os.path.join(args.out_dir, "planner.csv"), rows, COLUMNS + MACHINE_COLUMNS)

    main_rows = [r for r in rows if r["xla_flags_variant"] == "fitjax flags"]
    lines = [
        f"# Planner benchmark ({args.task})",
        "",
        C.describe_machine(),
        "",
        "PE ensemble trained once (float32) on one uniform-random episode; every precision plans with "
        "the same parameters, states and keys. TS-inf noise: *fresh* = PETS (new noise per candidate), "
        "*shared* = common random numbers across a CEM iteration's candidates (`PlannerConfig.shared_noise`). "
        "Plan = one `planner.plan` from the first state; relabel = "
        f"one `planner.relabel` of {args.relabel_states} states (pets/paper: 4). Plan, relabel and the "
        f"references are timed in interleaved rounds (up to {args.reps}; pets/paper: "
        f"{args.heavy_rounds}; at most {args.budget:.0f} s) and the "
        "best of each is reported, so that a noisy machine slows all of them alike. GFLOP/s counts only "
        "the ensemble matmuls (2 x pop x particles x horizon x CEM iterations run x sum(in x out)); the "
        "*matmul* reference is a jitted `lax.scan` of the same `[E, pop*P/E, in] @ [E, in, out]` chain, "
        "same precision settings (float32: Precision.HIGHEST; bfloat16: bf16 inputs, float32 "
        "accumulation), in the same process, timed both batched over the members and member by member "
        "(E separate `[pop*P/E, in] @ [in, out]` chains, the planner's layout); the faster layout is the "
        "reference (*layout* column). The *network* reference adds the biases and swish "
        "between the layers (the forward pass alone, best of the same two layouts: a bound for any "
        "planner on this network). "
        "Relabel is compared with references of its own shapes: it plans `relabel_chunk` states per "
        "vmapped call, so its matmuls have `relabel_chunk` x the rows of a plan's (`rows/member`).",
        f"*Scaled*: pets/paper ran {args.heavy_iterations} CEM iteration(s) instead of the preset's; the "
        "'scaled' columns multiply by (preset iterations / iterations run). Shared machine: noisy, single run.",
        f"Whole run: {(time.perf_counter() - t_start) / 60:.1f} min.",
        "",
        "## Seconds per plan / relabelled state, GFLOP/s",
        "",
    ]
    lines += C.md_table(
        main_rows,
        [
            ("preset", "preset"),
            ("precision", "precision"),
            ("noise", "TS-inf noise"),
            ("hidden", "net"),
            ("cem_iterations_run", "CEM its run"),
            ("plan_s", "plan s"),
            ("plan_s_scaled", "plan s (scaled)"),
            ("relabel_per_state_s", "relabel s/state"),
            ("relabel_per_state_s_scaled", "relabel s/state (scaled)"),
            ("plan_gflops", "plan GFLOP/s"),
            ("relabel_gflops", "relabel GFLOP/s"),
            ("matmul_gflops", "matmul GFLOP/s"),
            ("matmul_layout", "matmul layout"),
            ("plan_over_matmul", "plan / matmul"),
            ("network_over_matmul", "network / matmul"),
            ("relabel_rows_per_member", "relabel rows/member"),
            ("relabel_matmul_gflops", "matmul GFLOP/s (relabel shapes)"),
            ("relabel_over_matmul", "relabel / matmul (relabel shapes)"),
            ("relabel_network_over_matmul", "network / matmul (relabel shapes)"),
            ("peak_rss_mb", "peak RSS MiB"),
        ],
    )
    lines += ["", "## Where a plan's time goes (float32 model vs mean model vs no model)", ""]
    lines += C.md_table(
        [r for r in main_rows if r.get("plan_no_model_s")],
        [
            ("preset", "preset"),
            ("precision", "precision"),
            ("noise", "TS-inf noise"),
            ("plan_s", "TS-inf plan s"),
            ("plan_mean_model_s", "mean model (no sampling noise) s"),
            ("plan_no_model_s", "no network s"),
        ],
    )
    lines += ["", "## bfloat16 vs float32: chosen actions (same states, keys, parameters)", ""]
    lines += C.md_table(
        [r for r in main_rows if r["precision"] != "float32"],
        [
            ("preset", "preset"),
            ("precision", "precision"),
            ("noise", "TS-inf noise"),
            ("relabel_states", "states"),
            ("mean_abs_da_vs_f32_rel", "mean |Δa| / action range"),
            ("max_abs_da_vs_f32_rel", "max |Δa| / range"),
        ],
    )
    lines += [
        "",
        "MPC returns per precision: see `rollout_vs_relabel.md` (same keys).",
        "",
        "## XLA flags: fitjax's flags vs `FITJAX_NO_XLA_FLAGS=1` (subprocesses)",
        "",
    ]
    flag_rows = []
    for r in main_rows:
        other = [
            o
            for o in rows
            if o["xla_flags_variant"] == "no flags"
            and o["preset"] == r["preset"]
            and o["precision"] == r["precision"]
            and o["noise"] == r["noise"]
        ]
        if other:
            o = other[0]
            flag_rows.append(
                {
                    "preset": r["preset"],
                    "precision": r["precision"],
                    "plan_on": r["plan_s"],
                    "plan_off": o["plan_s"],
                    "rel_on": r["relabel_per_state_s"],
                    "rel_off": o["relabel_per_state_s"],
                    "mm_on": r["matmul_gflops"],
                    "mm_off": o["matmul_gflops"],
                    "speedup": o["plan_s"] / r["plan_s"],
                    "faster": "fitjax flags" if r["plan_s"] < o["plan_s"] else "no flags",
                }
            )
    lines += C.md_table(
        flag_rows,
        [
            ("preset", "preset"),
            ("precision", "precision"),
            ("plan_on", "plan s (flags)"),
            ("plan_off", "plan s (no flags)"),
            ("rel_on", "relabel s/state (flags)"),
            ("rel_off", "relabel s/state (no flags)"),
            ("mm_on", "matmul GFLOP/s (flags)"),
            ("mm_off", "matmul GFLOP/s (no flags)"),
            ("speedup", "no-flags time / flags time"),
            ("faster", "faster"),
        ],
    )
    C.write_markdown(os.path.join(args.out_dir, "planner.md"), lines)
    print("\n".join(lines))


if __name__ == "__main__":
    sys.exit(main())
