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
  learner's trajectory (measurements: docs/decisions.md, "The supervisor (`cpu` preset)").
  PETS run with this preset uses the same MPC as FIT's supervisor.
- ``smoke``: tiny, for tests and CI.
"""

from __future__ import annotations

import dataclasses

from fitjax.supervisor.cem import CEMConfig
from fitjax.supervisor.network import EnsembleConfig
from fitjax.supervisor.planner import PlannerConfig

PRESETS = ("paper", "pets", "cpu", "smoke")


@dataclasses.dataclass(frozen=True)
class TaskSettings:
    """The original PETS settings of one task: its network, weight decays, learning rate and
    CEM population. Tasks without an entry get :data:`GENERIC_TASK`."""

    hidden_sizes: tuple[int, ...]
    weight_decays: tuple[float, ...]  # one per layer (hidden layers + output)
    learning_rate: float
    population: int
    elites: int
    three_layer_decays: tuple[float, ...]  # decays of the paper preset's 3 x 500 network
    # the cpu preset's linear-learner ridge strength (docs/decisions.md, "Ridge strength on Reacher")
    cpu_ridge_alpha: float = 1.0


PETS_TASKS: dict[str, TaskSettings] = {
    "reacher": TaskSettings(
        (200,) * 4,
        (2.5e-4, 5e-4, 5e-4, 5e-4, 7.5e-4),
        7.5e-4,
        400,
        40,
        (2.5e-4, 5e-4, 5e-4, 7.5e-4),
        cpu_ridge_alpha=100.0,
    ),
    "pusher": TaskSettings((200,) * 3, (2.5e-4, 5e-4, 5e-4, 7.5e-4), 1e-3, 500, 50, (2.5e-4, 5e-4, 5e-4, 7.5e-4)),
    "cartpole": TaskSettings((500,) * 3, (1e-4, 2.5e-4, 2.5e-4, 5e-4), 1e-3, 400, 40, (1e-4, 2.5e-4, 2.5e-4, 5e-4)),
}
# A task PETS never ran: Pusher's network and learning rate (the middle of the three) and
# PETS's population; the model's input and output sizes follow the task's own dims.
GENERIC_TASK = PETS_TASKS["pusher"]


def task_settings(env_name: str) -> TaskSettings:
    """PETS's settings for ``env_name``, or :data:`GENERIC_TASK` for any other task."""
    return PETS_TASKS.get(env_name, GENERIC_TASK)


def _pets(task: TaskSettings) -> tuple[EnsembleConfig, PlannerConfig, int, float]:
    cem = CEMConfig(population=task.population, elites=task.elites, iterations=5, alpha=0.1, epsilon=1e-3)
    ensemble = EnsembleConfig(
        num_members=5,
        hidden_sizes=task.hidden_sizes,
        weight_decays=task.weight_decays,
        learning_rate=task.learning_rate,
        epochs=5,
        batch_size=32,
    )
    return ensemble, PlannerConfig(horizon=25, num_particles=20, cem=cem, relabel_chunk=1), 1, 1.0


def _paper(task: TaskSettings) -> tuple[EnsembleConfig, PlannerConfig, int, float]:
    ensemble, planner, random_rollouts, ridge_alpha = _pets(task)
    ensemble = dataclasses.replace(ensemble, hidden_sizes=(500,) * 3, weight_decays=task.three_layer_decays)
    return ensemble, planner, random_rollouts, ridge_alpha


def _cpu(task: TaskSettings) -> tuple[EnsembleConfig, PlannerConfig, int, float]:
    # Sized for 2 CPU cores; the quoted names are the settings' entries in docs/decisions.md.
    decays = task.three_layer_decays[:1] + task.three_layer_decays[2:]
    ensemble = EnsembleConfig(
        num_members=5,
        hidden_sizes=(200, 200),  # "Planner size"
        weight_decays=decays,
        learning_rate=task.learning_rate,
        epochs=5,
        batch_size=32,
        min_steps=2000,  # "Model training steps": the first fits have few transitions
    )
    # "Planner size": PETS's population, 3 iterations instead of 5
    cem = CEMConfig(population=task.population, elites=task.elites, iterations=3, alpha=0.1, epsilon=1e-3)
    planner = PlannerConfig(
        horizon=25,
        num_particles=5,  # one per member ("Planner size")
        shared_noise=True,  # "Shared planning noise"
        relabel_chunk=8,  # "Relabel chunk"
        cem=cem,
        warm_start_variance=1 / 16,  # "Warm-start variance"
        label_start="sequential",  # "Label start": what MPC would have planned there
        label_cem=dataclasses.replace(cem, iterations=1, population=200, elites=20),  # "Label CEM budget"
    )
    return ensemble, planner, 10, task.cpu_ridge_alpha  # "Random start rollouts", "Ridge strength on Reacher"


def _smoke(task: TaskSettings) -> tuple[EnsembleConfig, PlannerConfig, int, float]:
    del task
    ensemble = EnsembleConfig(
        num_members=2,
        hidden_sizes=(32, 32),
        weight_decays=(2.5e-5, 5e-5, 7.5e-5),
        learning_rate=1e-3,
        epochs=2,
        batch_size=32,
    )
    cem = CEMConfig(population=32, elites=4, iterations=2, alpha=0.1, epsilon=1e-3)
    return ensemble, PlannerConfig(horizon=5, num_particles=2, cem=cem), 1, 1.0


@dataclasses.dataclass(frozen=True)
class Preset:
    """Supervisor settings: the ensemble and the planner."""

    name: str
    ensemble: EnsembleConfig
    planner: PlannerConfig
    random_rollouts: int = 1  # uniform-random rollouts before the first model fit (PETS: 1)
    ridge_alpha: float = 1.0  # the linear learner's ridge strength (the paper's: 1)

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
            + (f"; linear learner ridge alpha {self.ridge_alpha:g}" if self.ridge_alpha != 1.0 else "")
        )


_BUILDERS = {"paper": _paper, "pets": _pets, "cpu": _cpu, "smoke": _smoke}


def get_preset(name: str, env_name: str) -> Preset:
    """The named preset for the task ``env_name`` (PETS's own settings for its tasks, generic
    ones for any other); a clear error for an unknown preset."""
    if name not in _BUILDERS:
        raise ValueError(f"unknown preset {name!r}; known presets: {', '.join(PRESETS)}")
    ensemble, planner, random_rollouts, ridge_alpha = _BUILDERS[name](task_settings(env_name))
    return Preset(name, ensemble, planner, random_rollouts=random_rollouts, ridge_alpha=ridge_alpha)
