"""Benchmark the TS-inf CEM planner: seconds per plan and per relabelled state, achieved GFLOP/s
of the ensemble forward passes next to a plain jitted matmul of the same shapes, what
bfloat16 does to the chosen actions, and the effect of fitjax's XLA CPU flags.

    python benchmarks/planner.py --task reacher --presets smoke,cpu,pets,paper

FLOPs per plan = 2 x population x particles x horizon x (CEM iterations actually run) x MACs
of one member forward pass (sum of in x out over the layers). The matmul reference runs the
same chain of ``[E, population*particles/E, in] @ [E, in, out]`` products (``horizon x
iterations`` times, in a ``lax.scan``) with the planner's precision settings; relabel, which
plans ``relabel_chunk`` states per vmapped call, against the same chain with that many times
the rows. ``pets`` and ``paper`` run a reduced number of CEM iterations
(``--heavy-iterations``) and the per-plan times are also given scaled to the preset's
iterations (labelled). Every configuration runs in a subprocess, with fitjax's XLA flags and
(for ``--flags-presets``) with ``FITJAX_NO_XLA_FLAGS=1``. ``--quick``: a tiny harness check
(Cartpole, ``smoke``, 4 states, one round).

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


@dataclasses.dataclass
class Setup:
    """What a child plans with at every precision: one model trained once in float32 on the
    saved episode, its states, keys and the network's sizes."""

    env: object
    preset: object
    planner: object  # the PlannerConfig planned with (heavy presets: fewer CEM iterations)
    heavy: bool
    reps: int  # timed calls of the breakdown plans
    states: jax.Array  # [n, O]: the relabelled states (the first one is planned alone)
    ens_state: object
    sizes: tuple[int, ...]  # the member network's layer widths
    k_plan: jax.Array
    k_rel: jax.Array

    @property
    def macs(self) -> int:
        return sum(i * o for i, o in zip(self.sizes[:-1], self.sizes[1:]))

    @property
    def chunk(self) -> int:
        return min(self.planner.relabel_chunk, int(self.states.shape[0]))


def child_setup(a) -> Setup:
    env = envs.make(a["task"])
    preset = get_preset(a["preset"], a["task"])
    heavy = a["preset"] in HEAVY
    planner_cfg = preset.planner
    if a.get("shared_noise") is not None:
        planner_cfg = dataclasses.replace(planner_cfg, shared_noise=a["shared_noise"])
    if heavy and a["heavy_iterations"]:
        cem = dataclasses.replace(planner_cfg.cem, iterations=a["heavy_iterations"])
        planner_cfg = dataclasses.replace(planner_cfg, cem=cem)
    data = {k: jnp.asarray(v) for k, v in np.load(a["data"]).items()}
    sup = make_supervisor(env, preset.ensemble, planner_cfg)
    buf = buffer_add(sup.empty_transitions(data["obs"].shape[0]), data)
    ens_state, _ = sup.ensemble.train(sup.ensemble.init(jax.random.PRNGKey(0)), buf, jax.random.PRNGKey(1))
    k_plan, k_rel = jax.random.split(jax.random.PRNGKey(a["seed"]))
    return Setup(
        env=env,
        preset=preset,
        planner=planner_cfg,
        heavy=heavy,
        reps=1 if heavy else a["reps"],
        states=data["obs"][: a["relabel_states"]],
        ens_state=ens_state,
        sizes=layer_sizes(preset.ensemble, sup.ensemble.input_size, env.observation_size),
        k_plan=k_plan,
        k_rel=k_rel,
    )


def _references(s: Setup, precision: str, its: int) -> dict:
    """The matmul and network references of one plan's shapes (same steps and precision), and,
    where relabel plans ``chunk`` states per vmapped call, of its ``chunk`` x larger shapes."""
    members, p = s.preset.ensemble.num_members, s.planner
    xk, *wk = jax.random.split(jax.random.PRNGKey(5), len(s.sizes))
    x0 = jax.random.normal(xk, (members, p.cem.population * p.num_particles // members, s.sizes[0]), jnp.float32)
    ws = tuple(
        jax.random.normal(k, (members, i, o), jnp.float32) / np.sqrt(i)
        for k, i, o in zip(wk, s.sizes[:-1], s.sizes[1:])
    )
    steps = p.horizon * its
    timers = reference_timers(precision, steps, x0, ws)
    if s.chunk > 1:
        timers.update(
            {
                f"relabel_{k}": f
                for k, f in reference_timers(precision, steps, jnp.tile(x0, (1, s.chunk, 1)), ws).items()
            }
        )
    return timers


def _relabel_iterations(a, s: Setup, sup, model, its: int) -> float:
    """CEM iterations the relabelled states ran on average (an untimed vmap of plan, same keys);
    heavy presets never stop early, and the quick check takes the plan's."""
    if s.heavy or not a["count_relabel_iterations"]:
        return float(its)
    keys = jax.random.split(s.k_rel, s.states.shape[0])
    plan = lambda x, k: sup.planner.plan(model, x, k, sup.planner.initial_mean)[1]
    return float(np.mean(np.asarray(jax.jit(jax.vmap(plan))(s.states, keys).iterations)))


def _throughput(r: dict, t: dict, s: Setup, its: int, rel_its: float) -> None:
    """GFLOP/s of plan and relabel and of their references, and their ratios, into ``r``."""
    p, n = s.planner, int(s.states.shape[0])
    flop_per_iteration = 2.0 * p.cem.population * p.num_particles * p.horizon * s.macs
    flop_plan = flop_per_iteration * its
    r["flop_per_plan"] = flop_plan
    r["plan_gflops"] = flop_plan / r["plan_s"] / 1e9
    r["relabel_gflops"] = flop_per_iteration * rel_its * n / r["relabel_s"] / 1e9
    r["matmul_s"] = t["matmul"]["min"]
    r["matmul_gflops"] = flop_plan / r["matmul_s"] / 1e9
    r["network_gflops"] = flop_plan / t["network"]["min"] / 1e9
    r["relabel_rows_per_member"] = s.chunk * p.cem.population * p.num_particles // s.preset.ensemble.num_members
    r["relabel_matmul_gflops"] = s.chunk * flop_plan / t["relabel_matmul"]["min"] / 1e9
    r["plan_over_matmul"] = r["plan_gflops"] / r["matmul_gflops"]
    r["relabel_over_matmul"] = r["relabel_gflops"] / r["relabel_matmul_gflops"]
    r["network_over_matmul"] = r["network_gflops"] / r["matmul_gflops"]
    r["relabel_network_over_matmul"] = t["relabel_matmul"]["min"] / t["relabel_network"]["min"]


def _breakdown(a, s: Setup, sup) -> dict:
    """What a plan's time goes to: the same plan with the mean model (no TS sampling noise) and
    with a free model (no network at all: CEM sampling, costs, top-k only)."""
    out, init_mean = {}, sup.planner.initial_mean
    for name, m in (
        ("mean_model", sup.ensemble.dynamics_model(s.ens_state, deterministic=True)),
        ("no_model", DynamicsModel(predict=_free_predict, params=())),
    ):
        c, _ = C.timed_compile(sup.planner.plan, m, s.states[0], s.k_plan, init_mean)
        thunk = lambda c=c, m=m: c(m, s.states[0], s.k_plan, init_mean)
        out[f"plan_{name}_s"] = C.time_calls(thunk, reps=s.reps, budget_s=a["budget"], warmup=None)["median"]
    return out


def measure_precision(a, s: Setup, precision: str) -> tuple[dict, np.ndarray]:
    """One CSV row of ``precision`` (without the task's columns) and its relabelled actions."""
    sup = make_supervisor(s.env, dataclasses.replace(s.preset.ensemble, precision=precision), s.planner)
    model = sup.ensemble.dynamics_model(s.ens_state)
    init_mean, first, n = sup.planner.initial_mean, s.states[0], int(s.states.shape[0])
    r = {"precision": precision, "noise": "shared" if s.planner.shared_noise else "fresh"}
    c_plan, r["plan_compile_s"] = C.timed_compile(sup.planner.plan, model, first, s.k_plan, init_mean)
    c_rel, r["relabel_compile_s"] = C.timed_compile(sup.planner.relabel, model, s.states, s.k_rel)
    its = int(c_plan(model, first, s.k_plan, init_mean)[1].iterations)  # the references run as many
    timed = {
        "plan": lambda: c_plan(model, first, s.k_plan, init_mean),
        "relabel": lambda: c_rel(model, s.states, s.k_rel),
        **_references(s, precision, its),
    }
    # interleaved rounds, best of each: the ratios compare like with like on a noisy machine
    t = C.time_interleaved(timed, rounds=a["heavy_rounds"] if s.heavy else a["reps"], budget_s=a["budget"])
    best_of_layouts(t)
    if s.chunk == 1:
        t["relabel_matmul"], t["relabel_network"] = t["matmul"], t["network"]
    else:
        best_of_layouts(t, "relabel_")
    r["matmul_layout"], r["network_layout"] = t["matmul"]["layout"], t["network"]["layout"]
    r["plan_s"], r["plan_reps"] = t["plan"]["min"], t["plan"]["n"]
    r["cem_iterations_run"] = its
    r["relabel_s"], r["relabel_reps"] = t["relabel"]["min"], t["relabel"]["n"]
    r["relabel_per_state_s"] = r["relabel_s"] / n
    r["relabel_cem_iterations_mean"] = _relabel_iterations(a, s, sup, model, its)
    _throughput(r, t, s, its, r["relabel_cem_iterations_mean"])
    if not s.heavy and a["breakdown"]:
        r.update(_breakdown(a, s, sup))
    configured = s.preset.planner.cem.iterations
    scale = configured / its if s.heavy and its != configured else 1.0
    r["scaled"] = scale != 1.0
    r["plan_s_scaled"] = r["plan_s"] * scale
    r["relabel_per_state_s_scaled"] = r["relabel_per_state_s"] * scale
    r.update(
        macs_per_forward=s.macs,
        population=s.planner.cem.population,
        particles=s.planner.num_particles,
        horizon=s.planner.horizon,
        members=s.preset.ensemble.num_members,
        hidden=str(s.preset.ensemble.hidden_sizes),
        relabel_states=n,
        relabel_chunk=s.planner.relabel_chunk,
        cem_iterations_config=configured,
    )
    return r, np.asarray(t["relabel"]["last"])


def child_main(a):
    s = child_setup(a)
    rows, actions = [], {}
    for precision in a["precisions"]:
        r, actions[precision] = measure_precision(a, s, precision)
        rows.append(r)
        shown = ("precision", "plan_s", "relabel_per_state_s", "plan_gflops", "matmul_gflops", "plan_over_matmul")
        print({k: r[k] for k in shown}, flush=True)
    if "float32" in actions:
        action_range = float(np.mean(s.env.action_high - s.env.action_low))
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


COLUMNS = """
    task preset precision noise xla_flags_variant
    hidden members population particles horizon cem_iterations_config cem_iterations_run scaled
    plan_s plan_s_scaled relabel_states relabel_chunk relabel_s relabel_per_state_s relabel_per_state_s_scaled
    relabel_cem_iterations_mean
    macs_per_forward flop_per_plan plan_gflops relabel_gflops matmul_s matmul_gflops plan_over_matmul
    relabel_rows_per_member relabel_matmul_gflops relabel_over_matmul network_gflops network_over_matmul
    relabel_network_over_matmul
    matmul_layout network_layout plan_mean_model_s plan_no_model_s
    mean_abs_da_vs_f32_rel max_abs_da_vs_f32_rel plan_compile_s relabel_compile_s plan_reps relabel_reps
    peak_rss_mb
""".split()  # planner.csv, in this order (+ machine columns)
MACHINE_COLUMNS = C.MACHINE_COLUMNS


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument(
        "--quick", action="store_true", help="tiny harness check: cartpole, smoke preset, 4 states, 1 rep, no breakdown"
    )
    p.add_argument("--task", default="reacher")
    p.add_argument("--presets", default=",".join(PRESETS[::-1]), help="comma list (smoke,cpu,pets,paper)")
    p.add_argument("--precisions", default=",".join(PRECISIONS))
    p.add_argument(
        "--flags-presets", default="smoke,cpu", help="presets also run with FITJAX_NO_XLA_FLAGS=1 ('' to skip)"
    )
    p.add_argument(
        "--noise-presets",
        default="cpu,pets,paper",
        help="presets also run with the other TS-inf noise setting (shared <-> fresh)",
    )
    p.add_argument(
        "--heavy-iterations",
        type=int,
        default=1,
        help="CEM iterations actually run for pets/paper (0: the preset's own); "
        "per-plan times are then also reported scaled",
    )
    p.add_argument("--relabel-states", type=int, default=16, help="states per relabel call (heavy: 4)")
    p.add_argument("--reps", type=int, default=9, help="interleaved timing rounds (best of)")
    p.add_argument("--heavy-rounds", type=int, default=5, help="rounds for pets/paper")
    p.add_argument("--budget", type=float, default=30.0, help="seconds per measurement before stopping")
    p.add_argument("--no-breakdown", action="store_true", help="skip the mean-model / no-model plans")
    p.add_argument("--horizon", type=int, default=0, help="env horizon of the random episode")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out-dir", default=C.RESULTS)
    p.add_argument("--child", help=argparse.SUPPRESS)
    return p


QUICK = {
    "task": "cartpole",
    "presets": "smoke",
    "flags_presets": "smoke",
    "noise_presets": "smoke",
    "relabel_states": 4,
    "reps": 1,
    "horizon": 10,
    "budget": 5.0,
    "no_breakdown": True,
}


def parse_args(argv=None) -> argparse.Namespace:
    """The arguments, ``--quick``'s settings applied, the names checked and the comma lists split."""
    args = C.parse_quick(build_parser(), QUICK, argv)
    if args.child:
        return args
    envs.env_class(args.task)
    for name in ("presets", "precisions", "flags_presets", "noise_presets"):
        setattr(args, name, [x for x in getattr(args, name).split(",") if x])
    C.check_choices(args.presets, PRESETS, "preset")
    C.check_choices(args.precisions, PRECISIONS, "precision")
    return args


def variants_of(args, preset: str) -> list[tuple[str, bool, bool | None]]:
    """``(XLA flags variant, fitjax flags on, TS-inf noise or None for the preset's)`` to run."""
    own_noise = get_preset(preset, args.task).planner.shared_noise
    variants = [("fitjax flags", True, None)]
    variants += [("no flags", False, None)] if preset in args.flags_presets else []
    variants += [("fitjax flags", True, not own_noise)] if preset in args.noise_presets else []
    return variants


def run_children(args, data: str) -> list[dict]:
    """Every (preset, variant) in its own child: its CSV rows, one per precision."""
    rows = []
    for preset in args.presets:
        for variant, flags, shared_noise in variants_of(args, preset):
            spec = {
                "task": args.task,
                "preset": preset,
                "precisions": args.precisions,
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
            machine = {k: out["machine_info"][k] for k in MACHINE_COLUMNS}
            for r in out["rows"]:
                r.update(task=args.task, preset=preset, xla_flags_variant=variant, peak_rss_mb=out["peak_rss_mb"])
                rows.append({**r, **machine})
    return rows


def flag_rows(rows: list[dict]) -> list[dict]:
    """Each main row beside its run without fitjax's XLA flags (same preset, precision, noise)."""
    out = []
    for r in rows:
        if r["xla_flags_variant"] != "fitjax flags":
            continue
        same = lambda o: all(o[k] == r[k] for k in ("preset", "precision", "noise"))
        other = [o for o in rows if o["xla_flags_variant"] == "no flags" and same(o)]
        if other:
            o = other[0]
            out.append(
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
    return out


THROUGHPUT_TABLE = [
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
]
BREAKDOWN_TABLE = [
    ("preset", "preset"),
    ("precision", "precision"),
    ("noise", "TS-inf noise"),
    ("plan_s", "TS-inf plan s"),
    ("plan_mean_model_s", "mean model (no sampling noise) s"),
    ("plan_no_model_s", "no network s"),
]
PRECISION_TABLE = [
    ("preset", "preset"),
    ("precision", "precision"),
    ("noise", "TS-inf noise"),
    ("relabel_states", "states"),
    ("mean_abs_da_vs_f32_rel", "mean |Δa| / action range"),
    ("max_abs_da_vs_f32_rel", "max |Δa| / range"),
]
FLAGS_TABLE = [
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
]


def markdown(args, rows: list[dict], minutes: float) -> list[str]:
    """The markdown report: setup, then one table per section."""
    main_rows = [r for r in rows if r["xla_flags_variant"] == "fitjax flags"]
    return [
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
        f"Whole run: {minutes:.1f} min.",
        "",
        "## Seconds per plan / relabelled state, GFLOP/s",
        "",
        *C.md_table(main_rows, THROUGHPUT_TABLE),
        "",
        "## Where a plan's time goes (float32 model vs mean model vs no model)",
        "",
        *C.md_table([r for r in main_rows if r.get("plan_no_model_s")], BREAKDOWN_TABLE),
        "",
        "## bfloat16 vs float32: chosen actions (same states, keys, parameters)",
        "",
        *C.md_table([r for r in main_rows if r["precision"] != "float32"], PRECISION_TABLE),
        "",
        "MPC returns per precision: see `rollout_vs_relabel.md` (same keys).",
        "",
        "## XLA flags: fitjax's flags vs `FITJAX_NO_XLA_FLAGS=1` (subprocesses)",
        "",
        *C.md_table(flag_rows(rows), FLAGS_TABLE),
    ]


def main(argv=None):
    args = parse_args(argv)
    if args.child:
        return child_main(json.loads(args.child))
    os.makedirs(args.out_dir, exist_ok=True)
    fitjax.enable_compilation_cache()  # only the parent's MJX rollout, not the measured compiles
    t_start = time.perf_counter()
    with tempfile.TemporaryDirectory() as work:
        data = os.path.join(work, "episode.npz")
        random_episode(args.task, args.horizon, data, args.seed)
        rows = run_children(args, data)
    C.write_csv(os.path.join(args.out_dir, "planner.csv"), rows, COLUMNS + MACHINE_COLUMNS)
    lines = markdown(args, rows, (time.perf_counter() - t_start) / 60)
    C.write_markdown(os.path.join(args.out_dir, "planner.md"), lines)
    print("\n".join(lines))


if __name__ == "__main__":
    sys.exit(main())
