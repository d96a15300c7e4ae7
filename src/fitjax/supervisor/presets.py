"""Named supervisor presets: the PETS ensemble and the CEM/TS-inf planner settings per task.

- ``paper``: the FIT paper's supervisor (5 networks x 3 hidden layers x 500 units, planning
  horizon 25) with the original PETS CEM and TS-inf settings. Where the FIT paper and PETS
  differ (network size), the FIT paper wins; per-layer weight decays follow PETS's 3-hidden-layer
  pattern and learning rates follow PETS per task.
- ``pets``: the original PETS per-task networks (Reacher 4x200, Pusher 3x200, Cartpole 3x500)
  and learning rates.
- ``cpu``: sized for a 2-core CPU (2x200 networks, 5 particles, 3 CEM iterations, common
  TS-inf noise, a minimum number of model-training steps, 10 random start rollouts) and with
  warm-started CEM: MPC and labels start from a warm start with 1/16 of PETS's variance,
  labels with one CEM iteration (200 candidates) from MPC's shifted plan along the
  learner's trajectory (see the comments below, docs/presets.md and docs/warm-start.md for
  measurements). PETS run with this preset uses the same MPC as FIT's supervisor.
- ``smoke``: tiny, for tests and CI.
"""

from __future__ import annotations

import dataclasses

from fitjax.supervisor.cem import CEMConfig
from fitjax.supervisor.network import EnsembleConfig
from fitjax.supervisor.planner import PlannerConfig

PRESETS = ("paper", "pets", "cpu", "smoke")

# Original PETS settings per task: (hidden sizes, per-layer weight decays, learning rate,
# CEM population, CEM elites).
_PETS_TASK = {
    "reacher": ((200,) * 4, (2.5e-4, 5e-4, 5e-4, 5e-4, 7.5e-4), 7.5e-4, 400, 40),
    "pusher": ((200,) * 3, (2.5e-4, 5e-4, 5e-4, 7.5e-4), 1e-3, 500, 50),
    "cartpole": ((500,) * 3, (1e-4, 2.5e-4, 2.5e-4, 5e-4), 1e-3, 400, 40),
}
_THREE_LAYER_DECAYS = {
    "reacher": (2.5e-4, 5e-4, 5e-4, 7.5e-4),
    "pusher": (2.5e-4, 5e-4, 5e-4, 7.5e-4),
    "cartpole": (1e-4, 2.5e-4, 2.5e-4, 5e-4),
}


@dataclasses.dataclass(frozen=True)
class Preset:
    """Supervisor settings: the ensemble and the planner."""

    name: str
    ensemble: EnsembleConfig
    planner: PlannerConfig
    random_rollouts: int = 1  # uniform-random rollouts before the first model fit (PETS: 1)

    def describe(self) -> str:
        e, p = self.ensemble, self.planner
        return (
            f"preset {self.name}: ensemble {e.num_members} x {e.hidden_sizes} "
            f"(lr {e.learning_rate}, {e.epochs} epochs"
            + (f" / >= {e.min_steps} steps" if e.min_steps else "")
            + f", batch {e.batch_size}, {e.precision}); "
            f"planner horizon {p.horizon}, {p.num_particles} particles, CEM "
            f"{p.cem.population}/{p.cem.elites} x {p.cem.iterations} it"
            + (", shared noise" if p.shared_noise else "")
            + (f", warm-start variance x{p.warm_start_variance:g}" if p.warm_start_variance != 1 else "")
            + (f"; labels from {p.label_start}" if p.label_start != "scratch" else "")
            + (
                f", label CEM {p.labels.population}/{p.labels.elites} x {p.labels.iterations} it"
                if p.label_cem is not None
                else ""
            )
            + (
                f" (x {p.label_schedule_iterations} it until the label-learner gap is below {p.label_schedule_gap:g})"
                if p.scheduled
                else ""
            )
            + f"; {self.random_rollouts} random start rollout(s)"
        )


def get_preset(name: str, env_name: str) -> Preset:
    """The named preset for ``env_name``; clear errors for unknown names."""
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; known presets: {', '.join(PRESETS)}")
    if env_name not in _PETS_TASK:
        raise ValueError(f"no presets for environment {env_name!r}; presets exist for: {', '.join(sorted(_PETS_TASK))}")
    hidden, decays, lr, population, elites = _PETS_TASK[env_name]
    cem = CEMConfig(population=population, elites=elites, iterations=5, alpha=0.1, epsilon=1e-3)
    # relabel_chunk: states per vmapped chunk (fastest per state on 2 CPU cores, with the
    # ensemble evaluated member by member): pets, ms per relabelled state, chunk 1: 1423,
    # 2: 1501, 4: 1560; cpu (16 states): chunk 1: 122, 2: 106, 4: 97, 8: 92, 16: 108.
    if name == "pets":
        ensemble = EnsembleConfig(
            num_members=5, hidden_sizes=hidden, weight_decays=decays, learning_rate=lr, epochs=5, batch_size=32
        )
        planner = PlannerConfig(horizon=25, num_particles=20, cem=cem, relabel_chunk=1)
    elif name == "paper":
        ensemble = EnsembleConfig(
            num_members=5,
            hidden_sizes=(500,) * 3,
            weight_decays=_THREE_LAYER_DECAYS[env_name],
            learning_rate=lr,
            epochs=5,
            batch_size=32,
        )
        planner = PlannerConfig(horizon=25, num_particles=20, cem=cem, relabel_chunk=1)
    elif name == "cpu":
        # Planning horizon stays at PETS's 25: with a perfect model, horizon 10-15 stalls the
        # Reacher arm short of the goal. CEM keeps PETS's population 400 / 40 elites: with a
        # learned model, population 100 barely moved the arm (60-step MPC return -60 vs -31
        # for 400; zero action about -61). The savings: a 2x200 network, 5 particles (one
        # per member), 3 CEM iterations instead of 5 (-37 vs -31 on that test, 0.19 s vs
        # 0.32 s per plan) and common TS-inf noise across the candidates. The ensemble
        # takes at least 2000 minibatch steps per fit: PETS's 5 epochs are only ~25-50 steps
        # on the first iterations' 150-300 transitions, and the first supervisors' MPC
        # returns were -1400..-2100 (worse than random) with them.
        ensemble = EnsembleConfig(
            num_members=5,
            hidden_sizes=(200, 200),
            weight_decays=(2.5e-4, 5e-4, 7.5e-4) if env_name != "cartpole" else (1e-4, 2.5e-4, 5e-4),
            learning_rate=lr,
            epochs=5,
            batch_size=32,
            min_steps=2000,
        )
        # Warm starts (docs/warm-start.md): MPC re-plans from its shifted previous solution
        # with 1/16 of PETS's initial variance (Reacher, a 5-iteration model, 3 goals: -76.6
        # with PETS's, -48.7 with 1/16).
        cem_cfg = CEMConfig(population=population, elites=elites, iterations=3, alpha=0.1, epsilon=1e-3)
        # Labels: MPC's own plan at every visited state (the shifted previous solution along
        # the trajectory, "sequential") with one CEM iteration of 200 candidates / 20 elites:
        # the learner imitates the controller evaluated as its supervisor. Label cost under the
        # model vs 10 iterations from scratch: Reacher 1.027x (full population 400: 0.963x),
        # Pusher 1.013x (500: 1.008x); 3 iterations from scratch (before): 1.301x, 1.028x.
        # Half the population halves the labels' cost, which makes a FIT iteration >= 3x
        # cheaper than a PETS one. Labels started from the learner's own actions scored about
        # as well (Reacher 0.99-1.01x) but tie the labels to the learner: in a real run the
        # label-learner gap fell 10x and the learner stalled (seed 0, iteration 25: -63 against
        # -52 for labels from scratch).
        labels = dict(
            label_start="sequential", label_cem=dataclasses.replace(cem_cfg, iterations=1, population=200, elites=20)
        )
        planner = PlannerConfig(
            horizon=25,
            num_particles=5,
            shared_noise=True,
            relabel_chunk=8,
            cem=cem_cfg,
            warm_start_variance=1 / 16,
            **labels,
        )
    else:  # smoke
        ensemble = EnsembleConfig(
            num_members=2,
            hidden_sizes=(32, 32),
            weight_decays=(2.5e-5, 5e-5, 7.5e-5),
            learning_rate=1e-3,
            epochs=2,
            batch_size=32,
        )
        planner = PlannerConfig(
            horizon=5,
            num_particles=2,
            cem=CEMConfig(population=32, elites=4, iterations=2, alpha=0.1, epsilon=1e-3),
        )
    # cpu: 10 uniform-random start episodes instead of PETS's 1. A first model fitted on one
    # episode (plus the initial learner's zero-torque one) scored -1383 as an MPC controller on
    # Reacher, on 10 episodes -70; its labels caused FIT's early blow-ups (returns -2000..-4000).
    random_rollouts = 10 if name == "cpu" else 1
    return Preset(name=name, ensemble=ensemble, planner=planner, random_rollouts=random_rollouts)
