"""One frozen configuration for a training run (FIT or PETS), built from a preset."""

from __future__ import annotations

import dataclasses
import json
from typing import Any

from fitjax.supervisor.cem import CEMConfig
from fitjax.supervisor.ensemble import EnsembleConfig
from fitjax.learners import LearnerConfig
from fitjax.supervisor.planner import PlannerConfig
from fitjax.supervisor.presets import get_preset

ALGOS = ("fit", "pets")
# Bump when a change alters what a run with the same configuration computes (not its speed):
# results of different versions are never mixed in one table (fitjax.study). 2: the planner's
# cost reads episode-constant dims from the root, the evaluation protocol, per-state label keys.
ALGORITHM_VERSION = 2


@dataclasses.dataclass(frozen=True)
class RunConfig:
    """Everything static about a run. Anything that sets a shape lives here."""

    env: str = "reacher"
    algo: str = "fit"
    preset: str = "cpu"
    iterations: int = 100
    learner: LearnerConfig = LearnerConfig()
    ensemble: EnsembleConfig = EnsembleConfig()
    planner: PlannerConfig = PlannerConfig()
    rollouts_per_iteration: int = 1
    # Uniform-random rollouts that train the first supervisor (PETS: 1; the preset decides).
    random_rollouts: int = 1
    # DAgger beta: probability of executing the supervisor's action while collecting, decayed
    # geometrically per iteration (beta_i = beta * beta_decay**i). The paper uses beta = 0.
    beta: float = 0.0
    beta_decay: float = 1.0
    refresh_labels: bool = False  # relabel the whole aggregate with the newest supervisor
    # Evaluation protocol (fitjax.algorithms.evaluation): after iterations k, 2k, ... and always after the
    # last, the updated learner on ``eval_episodes`` fixed episodes and the updated supervisor's
    # (PETS: the controller's) MPC on the first ``eval_supervisor_episodes`` of them. 0 = never.
    eval_every: int = 1
    eval_episodes: int = 5
    eval_supervisor_every: int = 10
    eval_supervisor_episodes: int = 3
    env_overrides: tuple[tuple[str, Any], ...] = ()

    def validate(self) -> "RunConfig":
        problems = []
        if self.algo not in ALGOS:
            problems.append(f"unknown algo {self.algo!r} (choose from {', '.join(ALGOS)})")
        if self.iterations < 1:
            problems.append(f"iterations must be >= 1, got {self.iterations}")
        if self.rollouts_per_iteration < 1:
            problems.append(f"rollouts_per_iteration must be >= 1, got {self.rollouts_per_iteration}")
        if not 0.0 <= self.beta <= 1.0:
            problems.append(f"beta must be in [0, 1], got {self.beta}")
        if self.random_rollouts < 1:
            problems.append(f"random_rollouts must be >= 1, got {self.random_rollouts}")
        if not 0.0 < self.beta_decay <= 1.0:
            problems.append(f"beta_decay must be in (0, 1], got {self.beta_decay}")
        for name in ("eval_every", "eval_supervisor_every"):
            if getattr(self, name) < 0:
                problems.append(f"{name} must be >= 0, got {getattr(self, name)}")
        for name, every in (("eval_episodes", self.eval_every),
                            ("eval_supervisor_episodes", self.eval_supervisor_every)):
            if every and getattr(self, name) < 1:
                problems.append(f"{name} must be >= 1 when evaluating, got {getattr(self, name)}")
        if self.planner.num_particles % self.ensemble.num_members:
            problems.append(
                f"num_particles ({self.planner.num_particles}) must be a multiple of "
                f"num_members ({self.ensemble.num_members}) for TS-inf"
            )
        if problems:
            raise ValueError("invalid configuration: " + "; ".join(problems))
        return self

    def to_json(self) -> str:
        return json.dumps(dataclasses.asdict(self), indent=2, sort_keys=True)


def make_config(env: str = "reacher", preset: str = "cpu", algo: str = "fit",
                learner: str = "linear", iterations: int = 100, **overrides) -> RunConfig:
    """A RunConfig from a named preset; ``overrides`` replace RunConfig fields."""
    from fitjax import envs

    envs.env_class(env)  # clear error for an unknown env
    p = get_preset(preset, env)
    learner_cfg = overrides.pop("learner_config", None) or LearnerConfig(kind=learner)
    fields = {f.name for f in dataclasses.fields(RunConfig)}
    unknown = sorted(set(overrides) - fields)
    if unknown:
        raise ValueError(f"unknown run option(s) {unknown}; valid: {sorted(fields)}")
    cfg = RunConfig(env=env, algo=algo, preset=preset, iterations=iterations,
                    learner=learner_cfg, ensemble=p.ensemble, planner=p.planner,
                    random_rollouts=p.random_rollouts)
    return dataclasses.replace(cfg, **overrides).validate()


def config_from_dict(d: dict) -> RunConfig:
    """Inverse of ``dataclasses.asdict`` (for configs saved beside a run)."""
    d = dict(d)
    planner = dict(d["planner"])
    planner["cem"] = CEMConfig(**planner["cem"])
    if planner.get("label_cem") is not None:
        planner["label_cem"] = CEMConfig(**planner["label_cem"])
    ens = {k: tuple(v) if isinstance(v, list) else v for k, v in d["ensemble"].items()}
    learner = {k: tuple(v) if isinstance(v, list) else v for k, v in d["learner"].items()}
    d.update(
        planner=PlannerConfig(**planner),
        ensemble=EnsembleConfig(**ens),
        learner=LearnerConfig(**learner),
        env_overrides=tuple(tuple(x) for x in d.get("env_overrides", ())),
    )
    return RunConfig(**d)
