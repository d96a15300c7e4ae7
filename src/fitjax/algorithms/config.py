"""One frozen configuration for a training run (FIT or PETS), built from a preset."""

from __future__ import annotations

import dataclasses
import json
import typing
from collections.abc import Iterable
from typing import Any

from fitjax import envs
from fitjax.learners import LearnerConfig
from fitjax.supervisor.cem import CEMConfig
from fitjax.supervisor.model import check_particles
from fitjax.supervisor.network import EnsembleConfig
from fitjax.supervisor.planner import PlannerConfig
from fitjax.supervisor.presets import get_preset

ALGOS = ("fit", "pets")
# Bump when a change alters what a run with the same configuration computes (not its speed):
# results of different versions are never mixed in one table (fitjax.study), and a run is never
# resumed by code of another version. 2: the planner's cost reads episode-constant dims from the
# root, the evaluation protocol, per-state label keys. 3: evaluation outside the step (a
# controller's evaluation noise from the run's evaluation key and the iteration), the
# supervisor's state a field of its own.
ALGORITHM_VERSION = 3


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
    # FIT only, not the paper's method: after iterations k, 2k, ... the supervisor also runs one
    # MPC episode (a training reset, its own key) whose transitions join its model data (not the
    # DAgger aggregate), so its model sees what its own actions do. 0 = the paper's FIT.
    supervisor_rollouts_every: int = 0
    # Evaluation protocol (fitjax.algorithms.evaluation): after iterations k, 2k, ... and always after the
    # last, the updated learner on ``eval_episodes`` fixed episodes and the updated supervisor's
    # (PETS: the controller's) MPC on the first ``eval_supervisor_episodes`` of them. 0 = never.
    eval_every: int = 1
    eval_episodes: int = 5
    eval_supervisor_every: int = 10
    eval_supervisor_episodes: int = 3
    # The final measure: after the last iteration, learner and supervisor (PETS: controller) on
    # the first ``final_eval_episodes`` episodes instead (0 = the schedule's counts).
    final_eval_episodes: int = 0
    # Devices the supervisor's labels are split over (the first N of jax.devices(); 1 = no
    # split). The labels equal one device's (docs/multi-device.md); checked against the
    # devices JAX sees when the supervisor is built.
    label_devices: int = 1
    # FIT only: label with the final supervisor of this run folder, frozen (DAgger distillation
    # of a trained controller, fitjax.supervisor.frozen); "" = FIT's improving supervisor.
    supervisor_from: str = ""
    env_overrides: tuple[tuple[str, Any], ...] = ()

    def validate(self) -> RunConfig:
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
        if self.supervisor_rollouts_every < 0:
            problems.append(f"supervisor_rollouts_every must be >= 0, got {self.supervisor_rollouts_every}")
        elif self.supervisor_rollouts_every and self.algo != "fit":
            problems.append(
                "supervisor_rollouts_every applies to FIT only (PETS's model data are all its own MPC episodes)"
            )
        if self.planner.scheduled and self.algo != "fit":
            problems.append("planner.label_schedule_iterations applies to FIT only (PETS labels no states)")
        if self.supervisor_from and self.algo != "fit":
            problems.append("supervisor_from applies to FIT only (a frozen supervisor labels FIT's states)")
        if self.label_devices < 1:
            problems.append(f"label_devices must be >= 1, got {self.label_devices}")
        elif self.label_devices > 1 and self.algo != "fit":
            problems.append("label_devices applies to FIT only (PETS labels no states)")
        for name in ("eval_every", "eval_supervisor_every", "final_eval_episodes"):
            if getattr(self, name) < 0:
                problems.append(f"{name} must be >= 0, got {getattr(self, name)}")
        for name, every in (
            ("eval_episodes", self.eval_every),
            ("eval_supervisor_episodes", self.eval_supervisor_every),
        ):
            if every and getattr(self, name) < 1:
                problems.append(f"{name} must be >= 1 when evaluating, got {getattr(self, name)}")
        try:
            check_particles(self.planner.num_particles, self.ensemble.num_members)
        except ValueError as err:
            problems.append(str(err))
        if problems:
            raise ValueError("invalid configuration: " + "; ".join(problems))
        return self

    def to_json(self) -> str:
        return json.dumps(dataclasses.asdict(self), indent=2, sort_keys=True)


def make_config(
    env: str = "reacher",
    preset: str = "cpu",
    algo: str = "fit",
    learner: str = "linear",
    iterations: int = RunConfig.iterations,
    **overrides,
) -> RunConfig:
    """A RunConfig from a named preset; ``overrides`` replace RunConfig fields."""
    envs.factory(env)  # clear error for an unknown env
    p = get_preset(preset, env)
    learner_cfg = overrides.pop("learner_config", None) or LearnerConfig(kind=learner, ridge_alpha=p.ridge_alpha)
    fields = {f.name for f in dataclasses.fields(RunConfig)}
    unknown = sorted(set(overrides) - fields)
    if unknown:
        raise ValueError(f"unknown run option(s) {unknown}; valid: {sorted(fields)}")
    cfg = RunConfig(
        env=env,
        algo=algo,
        preset=preset,
        iterations=iterations,
        learner=learner_cfg,
        ensemble=p.ensemble,
        planner=p.planner,
        random_rollouts=p.random_rollouts,
    )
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


# ------------------------------------------------------------------ dotted overrides


def setting_paths(config: Any, prefix: str = "") -> list[tuple[str, Any]]:
    """Every leaf setting of a (nested) config dataclass as ``(dotted path, value)``, in field
    order: ``("planner.cem.population", 400)``, ..."""
    out = []
    for field in dataclasses.fields(config):
        value = getattr(config, field.name)
        path = prefix + field.name
        if dataclasses.is_dataclass(value):
            out += setting_paths(value, path + ".")
        else:
            out.append((path, value))
    return out


def optional_group_paths(config: Any = None, prefix: str = "") -> list[str]:
    """The dotted paths of the fields inside optional groups that ``config`` (default
    ``RunConfig()``) leaves unset: ``planner.label_cem.population``, ... (a flag for each, set
    where a preset fills the group)."""
    config = RunConfig() if config is None else config
    hints = typing.get_type_hints(type(config))
    out = []
    for field in dataclasses.fields(config):
        value, path = getattr(config, field.name), prefix + field.name
        if dataclasses.is_dataclass(value):
            out += optional_group_paths(value, path + ".")
        elif value is None:
            groups = [t for t in typing.get_args(hints[field.name]) if dataclasses.is_dataclass(t)]
            out += [f"{path}.{f.name}" for g in groups for f in dataclasses.fields(g)]
    return out


def _parse_value(text: str) -> Any:
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text  # a bare string: kind=mlp, label_start=sequential


def _coerce(path: str, current: Any, value: Any, raw: str) -> Any:
    """``value`` as the type of the setting's ``current`` value, or a ValueError naming it."""

    def wrong(kind: str):
        return ValueError(f"--set {path}={raw}: {path} takes {kind} (now {current!r})")

    if isinstance(current, bool):
        if not isinstance(value, bool):
            raise wrong("true or false")
        return value
    if isinstance(current, int):
        if isinstance(value, bool) or not isinstance(value, int):
            raise wrong("an integer")
        return value
    if isinstance(current, float):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise wrong("a number")
        return float(value)
    if isinstance(current, str):
        return raw
    if isinstance(current, tuple):
        if not isinstance(value, list):
            raise wrong("a JSON list, e.g. [200,200]")
        return tuple(tuple(v) if isinstance(v, list) else v for v in value)
    if current is None:
        if value is None:
            return None
        raise ValueError(f"--set {path}={raw}: {path} is unset (None) and has no simple type; set its fields instead")
    raise wrong(type(current).__name__)


def _set_path(config: Any, parts: list[str], value_text: str, path: str) -> Any:
    names = {f.name for f in dataclasses.fields(config)}
    head = parts[0]
    if head not in names:
        raise ValueError(
            f"--set {path}: {type(config).__name__} has no setting {head!r}; settings: {', '.join(sorted(names))}"
        )
    current = getattr(config, head)
    optional = next(f for f in dataclasses.fields(config) if f.name == head).default is None
    if len(parts) == 1:
        if dataclasses.is_dataclass(current):
            if optional and value_text == "null":  # an optional group back to its default
                return dataclasses.replace(config, **{head: None})
            raise ValueError(
                f"--set {path}: {path} is a group of settings; set one of its "
                f"fields ({', '.join(f.name for f in dataclasses.fields(current))})"
                + (" or null (unset: the default applies)" if optional else "")
            )
        new = _coerce(path, current, _parse_value(value_text), value_text)
    elif dataclasses.is_dataclass(current):
        new = _set_path(current, parts[1:], value_text, path)
    elif current is None:  # a field of an unset optional group: the group starts from its defaults
        kinds = [t for t in typing.get_args(typing.get_type_hints(type(config))[head]) if dataclasses.is_dataclass(t)]
        if not kinds:
            raise ValueError(f"--set {path}: {head} is a single setting, not a group")
        new = _set_path(kinds[0](), parts[1:], value_text, path)
    else:
        raise ValueError(f"--set {path}: {head} is a single setting, not a group")
    return dataclasses.replace(config, **{head: new})


def apply_overrides(config: RunConfig, assignments: Iterable[str]) -> RunConfig:
    """``config`` with dotted ``path=value`` assignments applied, in order, then validated:
    ``planner.cem.population=200``, ``ensemble.hidden_sizes=[200,200]``,
    ``learner.kind=mlp``. Values are JSON (numbers, true/false, null, lists) or bare strings,
    and must match the type of the setting they replace; any path :func:`setting_paths` lists
    can be set, and an optional group (``planner.label_cem``) can be unset with ``null``; a
    field of an unset group sets the group, starting from its defaults. Errors name the
    assignment."""
    for assignment in assignments:
        path, sep, value_text = assignment.partition("=")
        path = path.strip()
        if not sep or not path:
            raise ValueError(f"--set {assignment!r}: expected PATH=VALUE, e.g. planner.cem.population=200")
        config = _set_path(config, path.split("."), value_text.strip(), path)
    return config.validate()
