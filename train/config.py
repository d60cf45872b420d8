"""Run settings (:class:`RunConfig`, typed and nested by concern) and the command line of ``python -m train``.

A config file holds one block per env id (rl-zoo3 style); each block holds one mapping per section
of :class:`RunConfig`::

    SpaceManipulator-v0:
      env:    {task: random, vec_env: twin, n_envs: 256}        # EnvConfig: where samples come from
      action: {mode: null_speed, task_features: true}            # ActionConfig: what the action means
      reward: {relative: 10.0}                                   # RewardConfig
      expert: {samples: 0}                                       # ExpertConfig: cloning an analytic expert
      clone:  {dataset: train/data/optimal_profiles, ...}        # CloneConfig: cloning solved tasks
      dagger: {rounds: 2}                                        # DaggerConfig: DAgger (train.dagger)
      algo:   {name: ppo, n_timesteps: 204800, learning_rate: 1.0e-5, ...}   # AlgoConfig + SB3 kwargs
      run:    {seed: 0, eval_seeds: 900-949}                     # RunSettings

Every field has its one default in its section's dataclass. ``--hyperparams`` takes ``section.field:value``,
or a bare name of the algorithm's (SB3's) own keyword arguments. Blocks of the flat layout before the
sections (``dagger_rounds: 2``, ``learning_rate: 1e-5`` side by side) still load, through
:data:`FLAT_NAMES`, so older run folders resume. A run folder's ``config.yml`` spells every setting
out, so ``--resume RUN`` continues that run with its own settings and ``--config RUN/config.yml``
starts a new run with them.
"""

from __future__ import annotations

import argparse
import dataclasses
import glob
import inspect
import os
import re
import types
import typing
from dataclasses import InitVar, dataclass, field
from typing import Any

import yaml

from envs.cli import KeyValueAction, parse_value  # noqa: F401  (parse_value: re-exported for tests)
from envs.seeds import TRAINING_SEED_START, VALIDATION_SEEDS, parse_seeds, require_not_evaluation
from policies import POLICY_NAMES
from policies.action_modes import ActionSpec
from policies.optimal.config import SolverConfig

DEFAULT_CONFIG = os.path.join(os.path.dirname(__file__), "configs", "ppo.yml")
DEFAULT_ENV = "SpaceManipulator-v0"
DEFAULT_LOG_FOLDER = "logs"
CONFIG_FILE = "config.yml"
#: Where the agent's samples come from (``EnvConfig.vec_env``).
VEC_ENVS = ("mujoco", "twin")
#: The SB3 algorithms ``python -m train`` trains (``AlgoConfig.name``).
ALGOS = ("ppo", "sac")
#: Who labels DAgger's states (``DaggerConfig.expert``).
DAGGER_EXPERTS = ("solver", "mpc")
#: What picks a run's ``best/`` (``RunSettings.best_metric``; ``train.evaluation.TorqueEvalCallback``).
BEST_METRICS = ("reward", "median_ratio")
#: ``--optimize``'s samplers and pruners (``train.optimize``).
SAMPLERS = ("tpe", "random")
PRUNERS = ("median", "halving", "none")
#: Algorithm arguments that ``python -m train`` sets itself (from the run settings and flags).
ALGO_RESERVED = ("self", "env", "seed", "verbose", "device", "tensorboard_log", "_init_setup_model")

_ACTION = ActionSpec()  # the action's defaults live in policies.action_modes


# ------------------------------------------------------------------------------- sections
@dataclass
class EnvConfig:
    """Where the agent's samples come from.

    Args:
        id: Gymnasium env id (a config file's block key).
        task: training task, "reference" or "random".
        kwargs: ``envs.settings.EnvSettings`` fields (``--env-kwargs``).
        n_envs: parallel envs (mujoco: SubprocVecEnv when > 1; twin: rows of one batch).
        vec_env: "mujoco" (copies of the MuJoCo env) or "twin" (``train.twin_vec_env.TwinVecEnv``, the
            compiled twin: many envs on one core; non-residual action modes and the env's own reward or
            the plain relative one). Evaluation is MuJoCo's.
        normalize: VecNormalize keyword arguments ({} or None: no normalization).
    """

    id: str = DEFAULT_ENV
    task: str = "random"
    kwargs: dict[str, Any] = field(default_factory=dict)
    n_envs: int = 1
    vec_env: str = "mujoco"
    normalize: dict[str, Any] | None = field(default_factory=lambda: {"norm_obs": True, "norm_reward": True})


@dataclass
class ActionConfig:
    """What the agent's action means (``policies.action_modes.ActionSpec``, stored in ``policy.json``)."""

    mode: str = _ACTION.action_mode
    residual: bool = _ACTION.residual
    expert: str = _ACTION.expert
    expert_kwargs: dict[str, Any] = field(default_factory=dict)
    residual_scale: float = _ACTION.residual_scale
    null_accel_step: float = _ACTION.null_accel_step
    knot_hold: int = _ACTION.knot_hold
    drop_observations: list[int] = field(default_factory=list)
    task_features: bool = _ACTION.task_features
    spline_coef: int = _ACTION.spline_coef
    spline_steps: int = _ACTION.spline_steps

    def spec(self) -> ActionSpec:
        return ActionSpec(action_mode=self.mode, residual=self.residual, residual_scale=self.residual_scale,
                          expert=self.expert, expert_kwargs=dict(self.expert_kwargs),
                          null_accel_step=self.null_accel_step, knot_hold=self.knot_hold,
                          drop_observations=tuple(self.drop_observations), task_features=self.task_features,
                          spline_coef=self.spline_coef, spline_steps=self.spline_steps)


@dataclass
class RewardConfig:
    """The training reward (``train.wrappers.RelativeTorqueReward``; ``relative`` 0: the env's own)."""

    relative: float = 0.0
    baseline: str = "pinv"
    per_step: bool = False
    normalizer: float | None = None


@dataclass
class ExpertConfig:
    """Behaviour cloning of an analytic expert before the algorithm (``train.imitation``; samples 0: none)."""

    samples: int = 0
    policy: str = "dme"
    policy_kwargs: dict[str, Any] = field(default_factory=dict)
    seeds: list[int] = field(default_factory=list)
    noise: float = 0.0
    epochs: int = 30
    learning_rate: float = 1e-3


@dataclass
class CloneConfig:
    """Cloning solved tasks, the stages' first (``train.stages``; dataset None: no stages).

    Args:
        dataset: a profile set of training tasks (``python -m policies.solve_optimal --dataset``).
        tasks: use the set's first N tasks (0: all).
        validation_dataset: a profile set of validation tasks (seeds 0–999) that scores each stage.
        epochs, batch, learning_rate: the fit of the actor's mean.
        snapshots: save each stage's agent under RUN/stages/.
    """

    dataset: str | None = None
    tasks: int = 0
    validation_dataset: str | None = None
    epochs: int = 40
    batch: int = 1024
    learning_rate: float = 1e-3
    snapshots: bool = True


@dataclass
class DaggerConfig:
    """Settings of the DAgger stage (``train.stages``) and of ``train.dagger.dagger_labels``.

    Args:
        rounds: DAgger rounds (0: no DAgger stage).
        tasks: training tasks per round.
        epochs: epochs of each round's refit on all labels so far.
        learning_rate: the refit's learning rate (a third of the first cloning's, which fits from scratch).
        checkpoints: agent steps at which the solver re-plans.
        span: learner steps labelled by each re-plan.
        solver: the re-planning solver's settings (fewer restarts than the training set's: one
            start is the task's optimum).
        expert: who labels the learner's states: "solver" (the batched solver re-plans the rest of
            the episode, warm-started from the task's optimum) or "mpc" (``mpc``'s correction of the
            learner's own plan from the state, ``mpc_iterations`` L-BFGS evaluations on a spline over
            the steps left).
        mpc_iterations, mpc_coef: the "mpc" expert's K and its correction spline's coefficients.
    """

    rounds: int = 0
    tasks: int = 256
    epochs: int = 10
    learning_rate: float = 1e-3 / 3
    checkpoints: tuple[int, ...] = (10, 30, 50, 70)
    span: int = 20
    solver: SolverConfig = SolverConfig(restarts=4, coarse_evals=30, fine_evals=4, keep=1)
    expert: str = "solver"
    mpc_iterations: int = 30
    mpc_coef: int = 8


@dataclass
class AlgoConfig:
    """The RL algorithm (SB3): its name, steps, the critic's warm-up, and its own keyword arguments.

    Args:
        name: one of :data:`ALGOS`.
        n_timesteps: env steps of this invocation (0: the stages or the expert's cloning only).
        critic_warmup: PPO updates with the actor held still (the critic learns the returns first).
        kwargs: the algorithm's keyword arguments (``stable_baselines3.PPO`` or ``SAC``).
    """

    name: str = "ppo"
    n_timesteps: int = 100_000
    critic_warmup: int = 0
    kwargs: dict[str, Any] = field(default_factory=dict)


@dataclass
class RunSettings:
    """The run: seeds, evaluation and checkpoints.

    Args:
        seed: RNG seed of the model and the training envs (not an evaluation seed).
        eval_seeds: held-out validation tasks of EvalCallback, which picks ``best/``.
        eval_freq, save_freq: evaluate / checkpoint every N total env steps (≤ 0: never).
        best_metric: what picks ``best/``: "reward" (SB3's highest mean return) or "median_ratio" (the lowest
            median MuJoCo torque ratio to pinv on the eval seeds, ``train.evaluation``).
        verbose: SB3 verbosity.
    """

    seed: int = 0
    eval_seeds: list[int] = field(default_factory=lambda: list(range(900, 910)))
    eval_freq: int = 20_000
    save_freq: int = 50_000
    best_metric: str = "reward"
    verbose: int = 1


SECTIONS = {"env": EnvConfig, "action": ActionConfig, "reward": RewardConfig, "expert": ExpertConfig,
            "clone": CloneConfig, "dagger": DaggerConfig, "algo": AlgoConfig, "run": RunSettings}

#: The flat layout's names (before the sections), read by old config files and run folders.
FLAT_NAMES = {
    "task": "env.task", "env_kwargs": "env.kwargs", "n_envs": "env.n_envs", "vec_env": "env.vec_env",
    "normalize": "env.normalize", "action_mode": "action.mode", "residual": "action.residual",
    "residual_expert": "action.expert", "residual_expert_kwargs": "action.expert_kwargs",
    "residual_scale": "action.residual_scale", "null_accel_step": "action.null_accel_step",
    "knot_hold": "action.knot_hold", "drop_observations": "action.drop_observations",
    "task_features": "action.task_features", "relative_reward": "reward.relative",
    "relative_baseline": "reward.baseline", "relative_per_step": "reward.per_step",
    "relative_normalizer": "reward.normalizer", "bc_warmstart": "expert.samples", "bc_expert": "expert.policy",
    "bc_expert_kwargs": "expert.policy_kwargs", "bc_seeds": "expert.seeds", "bc_noise": "expert.noise",
    "bc_epochs": "expert.epochs", "bc_learning_rate": "expert.learning_rate", "dataset": "clone.dataset",
    "dataset_tasks": "clone.tasks", "validation_dataset": "clone.validation_dataset",
    "clone_epochs": "clone.epochs", "clone_batch": "clone.batch", "clone_learning_rate": "clone.learning_rate",
    "stage_snapshots": "clone.snapshots", "dagger_rounds": "dagger.rounds", "dagger_tasks": "dagger.tasks",
    "dagger_epochs": "dagger.epochs", "critic_warmup": "algo.critic_warmup", "n_timesteps": "algo.n_timesteps",
    "seed": "run.seed", "eval_seeds": "run.eval_seeds", "eval_freq": "run.eval_freq",
    "save_freq": "run.save_freq", "verbose": "run.verbose",
}


# ------------------------------------------------------------------------------- the config
@dataclass
class RunConfig:
    """Settings of one training run: one section per concern (see the module docstring).

    To add a setting, add a typed field with its default to its section (config files and
    ``config.yml`` pick it up, and unknown keys stay refused). Field types are checked on
    construction: ``int``, ``float``, ``bool``, ``str``, ``dict``, ``X | None``, ``list[int]`` (seed
    lists, also given as text "900-909") and nested sections.
    """

    env: EnvConfig = field(default_factory=EnvConfig)
    action: ActionConfig = field(default_factory=ActionConfig)
    reward: RewardConfig = field(default_factory=RewardConfig)
    expert: ExpertConfig = field(default_factory=ExpertConfig)
    clone: CloneConfig = field(default_factory=CloneConfig)
    dagger: DaggerConfig = field(default_factory=DaggerConfig)
    algo: AlgoConfig = field(default_factory=AlgoConfig)
    run: RunSettings = field(default_factory=RunSettings)
    #: Check the algorithm's kwargs against its signature (imports SB3; off for a base config that
    #: flags still override, so that a bad flag is refused before the import).
    check_algo: InitVar[bool] = True

    def __post_init__(self, check_algo: bool = True) -> None:
        for name, kind in SECTIONS.items():
            section = getattr(self, name)
            if not isinstance(section, kind):
                raise ValueError(f"{name} must be a mapping of {kind.__name__} fields, got {section!r}")
            _check_section(name, section)
        self.action.spec()  # validates the action settings
        env, action, reward, expert, clone, dagger, algo, run = (self.env, self.action, self.reward, self.expert,
                                                                 self.clone, self.dagger, self.algo, self.run)
        if algo.name not in ALGOS:
            raise ValueError(f"algo.name must be one of {', '.join(ALGOS)}, got {algo.name!r}")
        if algo.n_timesteps < 0 or (algo.n_timesteps == 0 and expert.samples <= 0 and not clone.dataset):
            raise ValueError(f"algo.n_timesteps must be positive (0 only with expert.samples or a clone.dataset: "
                             f"imitation only), got {algo.n_timesteps}")
        policy = action.expert.partition(":")[0].strip().lower()
        if policy not in POLICY_NAMES:
            raise ValueError(f"action.expert: unknown policy {action.expert!r}; expected one of "
                             f"{', '.join(POLICY_NAMES)}")
        if clone.dataset and (action.mode != "null_speed" or action.residual):
            raise ValueError(f"the stages (clone.dataset) teach the null_speed action mode, not residual; got "
                             f"action.mode {action.mode!r}{' residual' if action.residual else ''} (set "
                             f"clone.dataset: null to skip them)")
        if clone.dataset and not clone.validation_dataset:
            raise ValueError("a clone.dataset needs a clone.validation_dataset (validation seeds 0–999) to score "
                             "its stages")
        if dagger.expert not in DAGGER_EXPERTS:
            raise ValueError(f"dagger.expert must be one of {', '.join(DAGGER_EXPERTS)}, got {dagger.expert!r}")
        if dagger.mpc_coef < 4:
            raise ValueError(f"dagger.mpc_coef must be at least 4 (a cubic B-spline), got {dagger.mpc_coef}")
        for label, value in (("clone.tasks", clone.tasks), ("clone.epochs", clone.epochs),
                             ("dagger.rounds", dagger.rounds), ("dagger.epochs", dagger.epochs),
                             ("dagger.mpc_iterations", dagger.mpc_iterations),
                             ("expert.samples", expert.samples), ("algo.critic_warmup", algo.critic_warmup)):
            if value < 0:
                raise ValueError(f"{label} must be non-negative, got {value}")
        if "task" in env.kwargs:
            raise ValueError("env.kwargs must not set the task; use env.task (--task)")
        if env.n_envs < 1:
            raise ValueError(f"env.n_envs must be at least 1, got {env.n_envs}")
        if env.vec_env not in VEC_ENVS:
            raise ValueError(f"env.vec_env must be one of {', '.join(VEC_ENVS)}, got {env.vec_env!r}")
        if env.vec_env == "twin" and (action.residual or (reward.relative and (
                reward.baseline != "pinv" or reward.per_step or reward.normalizer))):
            raise ValueError("env.vec_env 'twin' runs no residual actions, and its reward.relative is the plain one "
                             "against pinv (other experts and baselines read the MuJoCo simulator); use vec_env "
                             "'mujoco'")
        if run.seed < 0:
            raise ValueError(f"run.seed must be non-negative, got {run.seed}")
        require_not_evaluation([run.seed], "run.seed")
        require_not_evaluation(expert.seeds, "expert.seeds")
        if run.best_metric not in BEST_METRICS:
            raise ValueError(f"run.best_metric must be one of {', '.join(BEST_METRICS)}, got {run.best_metric!r}")
        if not run.eval_seeds or any(s not in VALIDATION_SEEDS for s in run.eval_seeds):
            raise ValueError(f"run.eval_seeds must be validation seeds "
                             f"({VALIDATION_SEEDS.start}–{VALIDATION_SEEDS.stop - 1}), got {run.eval_seeds}")
        if check_algo:
            check_algo_keys(algo.name, algo.kwargs)

    def action_spec(self) -> ActionSpec:
        """What the agent's action means (stored in the model's ``policy.json``)."""
        return self.action.spec()

    @property
    def training_seed_start(self) -> int:
        """The first training task's seed: training env i starts from task ``training_seed_start + i``
        (``train.environments.make_train_env``), and the expert's cloning draws from here when
        ``expert.seeds`` is empty."""
        return TRAINING_SEED_START + self.run.seed

    # ------------------------------------------------------------------ files
    @classmethod
    def from_block(cls, block: dict[str, Any], env: str = DEFAULT_ENV, source: str | None = None,
                   check_algo: bool = True) -> RunConfig:
        """A config from one block: section mappings, or the flat layout's names, or algorithm kwargs.

        Raises:
            ValueError: for a key that is none of these, or a bad value (the message names ``source``,
                the file, if given).
        """
        prefix = f"{source}: " if source else ""
        if not isinstance(block, dict):
            raise ValueError(f"{prefix}the {env!r} block must be a mapping of keys to values")
        try:
            sections = nested(block, source or "settings")
            sections.setdefault("env", {})["id"] = env
            return cls(**{name: build_section(name, values) for name, values in sections.items()},
                       check_algo=check_algo)
        except (TypeError, ValueError) as err:
            raise ValueError(f"{prefix}{err}") from None

    @classmethod
    def from_file(cls, path: str, env: str = DEFAULT_ENV, check_algo: bool = True) -> RunConfig:
        """The ``env`` block (or a 'default' block) of a YAML config file."""
        data = _read_yaml(path)
        block = data.get(env, data.get("default"))
        if block is None:
            raise ValueError(f"config {path} has no block for {env!r} (and no 'default')")
        return cls.from_block(block, env, source=path, check_algo=check_algo)

    @classmethod
    def from_run_folder(cls, folder: str) -> RunConfig:
        """The settings a run was trained with, from its ``config.yml`` (either layout)."""
        path = os.path.join(folder, CONFIG_FILE)
        data = _read_yaml(path)
        if len(data) != 1:
            raise ValueError(f"{path}: expected one block (the env id), got {', '.join(map(str, data)) or 'none'}")
        (env, block), = data.items()
        return cls.from_block(block, env, source=path)

    def to_block(self) -> dict[str, Any]:
        """The sections as mappings, as in a config file (the env id is the block's key)."""
        out = {name: _plain(dataclasses.asdict(getattr(self, name))) for name in SECTIONS}
        out["env"].pop("id")
        algo = out["algo"]
        algo.update(algo.pop("kwargs"))
        return out

    def save(self, folder: str) -> str:
        """Write ``folder/config.yml``; returns its path."""
        path = os.path.join(folder, CONFIG_FILE)
        with open(path, "w") as f:
            f.write("# Settings of this run (python -m train). --resume RUN continues it with them;\n"
                    "# --config RUN/config.yml starts a new run with them.\n")
            yaml.safe_dump({self.env.id: self.to_block()}, f, sort_keys=False)
        return path

    def replace(self, **changes: Any) -> RunConfig:
        """A copy with ``changes`` (dotted names, ``section.field``, or flat-layout names), checked again."""
        sections = self.to_block()
        sections["env"]["id"] = self.env.id
        for key, value in changes.items():
            name, _, rest = FLAT_NAMES.get(key, key).partition(".")
            if name not in SECTIONS or not rest:
                raise ValueError(f"unknown setting {key!r}")
            sections[name][rest] = value
        return RunConfig(**{name: build_section(name, values) for name, values in sections.items()})


def nested(block: dict[str, Any], source: str) -> dict[str, dict[str, Any]]:
    """{section: {field: value}} of a block in either layout; a key that is neither a section, a dotted
    ``section.field``, a flat-layout name nor an algorithm kwarg is refused by name."""
    sections: dict[str, dict[str, Any]] = {}
    loose: dict[str, Any] = {}
    for key, value in block.items():
        key = str(key)
        if key in SECTIONS and isinstance(value, dict):
            sections.setdefault(key, {}).update(value)
        elif key in FLAT_NAMES or "." in key:
            name, _, rest = FLAT_NAMES.get(key, key).partition(".")
            if name not in SECTIONS:
                raise ValueError(f"{source}: unknown section {name!r} in {key!r}; sections are {', '.join(SECTIONS)}")
            sections.setdefault(name, {})[rest] = value
        else:
            loose[key] = value
    if loose:
        algo = str(sections.get("algo", {}).get("name", AlgoConfig.name))
        unknown = sorted(set(loose) - set(algo_parameters(algo)))
        if unknown:
            raise ValueError(f"{source}: unknown key(s) {', '.join(map(repr, unknown))}: neither a section "
                             f"({', '.join(SECTIONS)}), a setting (section.field) nor a stable_baselines3 "
                             f"{algo.upper()} argument")
        sections.setdefault("algo", {}).setdefault("kwargs", {}).update(loose)
    return sections


def build_section(name: str, values: dict[str, Any]) -> Any:
    """Section ``name`` from ``values``: its fields, and (the algo section) the algorithm's kwargs for the rest."""
    kind = SECTIONS[name]
    values = dict(values)
    known = {f.name for f in dataclasses.fields(kind)}
    if name == "algo":  # the algorithm's arguments, side by side in the section; "kwargs" (later keys) win
        overrides = dict(values.pop("kwargs", {}) or {})
        values["kwargs"] = {**{k: values.pop(k) for k in list(values) if k not in known}, **overrides}
    if name == "dagger" and isinstance(values.get("solver"), dict):
        solver = dict(values["solver"])
        if "random_scales" in solver:
            solver["random_scales"] = tuple(solver["random_scales"])
        values["solver"] = SolverConfig(**solver)
    unknown = sorted(set(values) - known)
    if unknown:
        raise ValueError(f"{name}: unknown setting(s) {', '.join(map(repr, unknown))}; {kind.__name__} has "
                         f"{', '.join(sorted(known))}")
    return kind(**values)


def _plain(value: Any) -> Any:
    """Tuples as lists, recursively (what YAML writes and reads back)."""
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value


def _check_section(name: str, section: Any) -> None:
    """Check (and coerce) every field of a section against its type hint."""
    hints = typing.get_type_hints(type(section))
    for f in dataclasses.fields(section):
        value = getattr(section, f.name)
        if dataclasses.is_dataclass(value):
            continue  # a nested settings object checks itself (e.g. dagger.solver)
        setattr(section, f.name, _checked(f"{name}.{f.name}", value, hints[f.name]))


def _read_yaml(path: str) -> dict[str, Any]:
    if not os.path.isfile(path):
        raise FileNotFoundError(f"config file not found: {path}")
    with open(path) as f:
        try:
            data = yaml.safe_load(f) or {}
        except yaml.YAMLError as err:
            raise ValueError(f"config {path} is not valid YAML: {err}") from None
    if not isinstance(data, dict):
        raise ValueError(f"config {path} must be a mapping of env id to settings")
    return data


def _checked(name: str, value: Any, hint: Any) -> Any:
    """``value`` as the field type ``hint`` (ints become floats, seed text a list), or ValueError."""
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        hint = next(a for a in args if a is not type(None))
        origin = typing.get_origin(hint)
    number = isinstance(value, (int, float)) and not isinstance(value, bool)
    if hint is bool and isinstance(value, bool) or hint is str and isinstance(value, str):
        return value
    if hint is int and number and float(value).is_integer():
        return int(value)
    if hint is float and number:
        return float(value)
    if origin is dict and isinstance(value, dict):
        return dict(value)
    if origin is tuple and isinstance(value, (list, tuple)):
        return tuple(value)
    if origin is list:  # seed lists
        if isinstance(value, str):
            return parse_seeds(value)
        if isinstance(value, int) and not isinstance(value, bool):
            return [value]
        if isinstance(value, (list, tuple)) and all(isinstance(v, int) and not isinstance(v, bool) for v in value):
            return list(value)
    kinds = {bool: "true or false", int: "an integer", float: "a number", str: "a string"}
    kind = "a seed list" if origin is list else "a mapping" if origin is dict else kinds.get(hint, str(hint))
    raise ValueError(f"{name} must be {kind}, got {value!r}")


# ------------------------------------------------------------------------------- the algorithm
def algorithm_class(name: str) -> type:
    """The SB3 class of :data:`ALGOS` ``name``."""
    import stable_baselines3

    return getattr(stable_baselines3, name.upper())


def algo_parameters(name: str) -> list[str]:
    """The keyword arguments a config may give the algorithm ``name`` (SB3's, minus what the run sets)."""
    if name not in ALGOS:
        return []
    return [p for p in inspect.signature(algorithm_class(name).__init__).parameters if p not in ALGO_RESERVED]


def check_algo_keys(name: str, kwargs: dict[str, Any]) -> None:
    """Refuse unknown algorithm arguments, and text where the algorithm's default is a number."""
    unknown = sorted(set(kwargs) - set(algo_parameters(name)))
    if unknown:
        raise ValueError(f"unknown {name.upper()} hyperparameter(s) {', '.join(map(repr, unknown))}")
    check_numbers(algorithm_class(name).__init__, kwargs, f"{name.upper()} hyperparameter")


def check_numbers(function: Any, kwargs: dict[str, Any], what: str) -> None:
    """ValueError for a keyword argument of ``function`` whose default is a number but whose value is not."""
    parameters = inspect.signature(function).parameters
    for key, value in kwargs.items():
        default = parameters[key].default if key in parameters else None
        if isinstance(default, (int, float)) and not isinstance(default, bool) and (
                isinstance(value, bool) or not isinstance(value, (int, float))):
            raise ValueError(f"{what} {key} must be a number, got {value!r}")


# ---------------------------------------------------------------------- command line
def build_parser() -> argparse.ArgumentParser:
    """Flags left out keep the config's value (or, with ``--resume``, the run's own)."""
    from envs.cli import OneLineParser

    p = OneLineParser(prog="python -m train", description="Train an agent (SB3 PPO or SAC) on SpaceManipulator-v0 "
                                                          "to cut joint torque.")
    p.add_argument("--algo", default=None, choices=ALGOS, help="RL algorithm (config: algo.name)")
    p.add_argument("--env", default=None, help=f"environment id (default {DEFAULT_ENV})")
    p.add_argument("-n", "--timesteps", type=int, default=None,
                   help="env steps to train in this run (config: algo.n_timesteps)")
    p.add_argument("--seed", type=int, default=None,
                   help="random seed (config: run.seed; not an evaluation seed 1000-9999)")
    p.add_argument("--n-envs", type=int, default=None, help="parallel envs (config: env.n_envs)")
    p.add_argument("--task", choices=["reference", "random"], default=None, help="training task (config: env.task)")
    p.add_argument("--env-kwargs", nargs="+", action=KeyValueAction, default=None, metavar="K:V",
                   help="env settings (envs.settings.EnvSettings; config: env.kwargs)")
    p.add_argument("--hyperparams", "-params", nargs="+", action=KeyValueAction, default=None, metavar="K:V",
                   help="override settings: section.field (e.g. clone.epochs:2) or the algorithm's own arguments "
                        "(e.g. learning_rate:1e-4)")
    p.add_argument("--config", default=None, help="YAML of settings (default: train/configs/ppo.yml)")
    p.add_argument("-f", "--log-folder", default=None, help=f"where run folders go (default: {DEFAULT_LOG_FOLDER})")
    p.add_argument("-tb", "--tensorboard", default=None, help="tensorboard log folder (default: RUN/tb)")
    p.add_argument("--eval-freq", type=int, default=None, help="evaluate every N total env steps (≤ 0: never)")
    p.add_argument("--save-freq", type=int, default=None, help="checkpoint every N total env steps (≤ 0: never)")
    p.add_argument("--resume", default=None, metavar="RUN",
                   help="continue a run (its folder, model.zip or a checkpoint) with its own settings, in its folder")
    p.add_argument("--residual", action="store_true", default=None,
                   help="learn a residual on top of the expert (config: action.residual)")
    p.add_argument("--residual-expert", default=None, help="expert for --residual (config: action.expert)")
    p.add_argument("--bc-warmstart", type=int, default=None, metavar="N",
                   help="imitate the expert for N samples before the algorithm (config: expert.samples)")
    p.add_argument("--name", default=None, help="run folder name (default: ENV_N)")
    p.add_argument("--device", default="cpu", help="torch device")
    p.add_argument("--no-progress-bar", action="store_true", help="disable the progress bar")
    p.add_argument("-v", "--verbose", type=int, default=None, help="SB3 verbosity (config: run.verbose, default 1)")
    tune = p.add_argument_group("hyperparameter search (train.optimize; -n is each trial's budget in env steps)")
    tune.add_argument("--optimize", "-optimize", "--optimize-hyperparameters", action="store_true",
                      help="search the config's settings with Optuna instead of training one run")
    tune.add_argument("--n-trials", type=int, default=None, help="trials this invocation adds (default 10)")
    tune.add_argument("--n-jobs", type=int, default=None, help="worker processes sharing the study (default 1)")
    tune.add_argument("--storage", default=None, metavar="URL",
                      help="Optuna storage shared by the workers (default: sqlite:///LOG/optuna/STUDY/study.db)")
    tune.add_argument("--study-name", default=None, help="study name (default: ALGO_ENV)")
    tune.add_argument("--sampler", choices=SAMPLERS, default=None, help="Optuna sampler (default tpe)")
    tune.add_argument("--sampler-seed", type=int, default=None, help="the sampler's seed (default 0; worker k: +k)")
    tune.add_argument("--pruner", choices=PRUNERS, default=None,
                      help="Optuna pruner (default median)")
    tune.add_argument("--n-startup-trials", type=int, default=None,
                      help="trials before TPE and the median pruner act (default 5)")
    tune.add_argument("--n-evaluations", type=int, default=None,
                      help="evaluations per trial, each reported to the pruner (default 4)")
    tune.add_argument("--tuning-seeds", default=None, metavar="LIST",
                      help="validation seeds of the trials' evaluations (default 0-99)")
    return p


#: ``--optimize``'s flags and their defaults (given without ``--optimize``, they are refused); the tuning seeds
#: are validation seeds apart from the ``run.eval_seeds`` (900–949) that pick a shipped run's ``best/``.
OPTIMIZE_DEFAULTS = {"n_trials": 10, "n_jobs": 1, "storage": None, "study_name": None, "sampler": "tpe",
                     "sampler_seed": 0, "pruner": "median", "n_startup_trials": 5, "n_evaluations": 4,
                     "tuning_seeds": "0-99"}


def check_optimize_flags(args: argparse.Namespace) -> None:
    """Fill in ``--optimize``'s defaults and check them; ValueError (one line) for a bad or misplaced flag."""
    given = [_flag(dest) for dest in OPTIMIZE_DEFAULTS if getattr(args, dest) is not None]
    if not args.optimize:
        if given:
            raise ValueError(f"{', '.join(given)} only apply with --optimize")
        return
    if args.resume:
        raise ValueError("--optimize starts new trials; it cannot --resume a run")
    if args.name:
        raise ValueError("--optimize names its trials' folders itself (LOG/optuna/STUDY/trial_K); use --study-name")
    for dest, default in OPTIMIZE_DEFAULTS.items():
        if getattr(args, dest) is None:
            setattr(args, dest, default)
    for dest in ("n_trials", "n_jobs", "n_evaluations"):
        if getattr(args, dest) < 1:
            raise ValueError(f"{_flag(dest)} must be at least 1, got {getattr(args, dest)}")
    if args.n_startup_trials < 0:
        raise ValueError(f"--n-startup-trials must be non-negative, got {args.n_startup_trials}")
    if args.storage is not None and "://" not in args.storage:
        raise ValueError(f"--storage must be a database URL such as sqlite:///study.db, got {args.storage!r}")
    seeds = parse_seeds(args.tuning_seeds)
    if not seeds or any(s not in VALIDATION_SEEDS for s in seeds):
        raise ValueError(f"--tuning-seeds must be validation seeds ({VALIDATION_SEEDS.start}–"
                         f"{VALIDATION_SEEDS.stop - 1}), got {args.tuning_seeds!r}")
    if args.study_name is not None and (not args.study_name or os.sep in args.study_name):
        raise ValueError(f"--study-name must be a plain name (it names a folder), got {args.study_name!r}")


#: Flags that change what is trained; ``--resume`` refuses them (the run's config.yml decides).
RESUME_REFUSED = ("config", "env", "task", "env_kwargs", "hyperparams", "residual", "residual_expert",
                  "bc_warmstart", "name", "log_folder", "algo")
#: Flags that ``--resume`` applies on top of the run's settings: flag dest → setting.
OVERRIDES = {"timesteps": "algo.n_timesteps", "n_envs": "env.n_envs", "seed": "run.seed",
             "eval_freq": "run.eval_freq", "save_freq": "run.save_freq", "verbose": "run.verbose"}


def _flag(dest: str) -> str:
    return {"log_folder": "-f/--log-folder", "hyperparams": "--hyperparams"}.get(dest, "--" + dest.replace("_", "-"))


def resolve(args: argparse.Namespace, run_folder: str | None = None) -> RunConfig:
    """The run's settings: the config file (or, resuming, ``run_folder``'s) plus the flags given.

    Raises:
        FileNotFoundError, ValueError: for a missing file, a bad key or value, or a flag that
            ``--resume`` cannot honour.
    """
    overrides = {setting: getattr(args, dest) for dest, setting in OVERRIDES.items() if getattr(args, dest) is not None}
    if run_folder is not None:
        given = [_flag(dest) for dest in RESUME_REFUSED if getattr(args, dest) is not None]
        if given:
            raise ValueError(f"--resume continues the run with its own {CONFIG_FILE} and folder; "
                             f"{', '.join(given)} cannot change it (start a new run instead)")
        return RunConfig.from_run_folder(run_folder).replace(**overrides)
    env = args.env or DEFAULT_ENV
    base = RunConfig.from_file(args.config or DEFAULT_CONFIG, env, check_algo=False)  # checked once, below
    if args.task is not None:
        overrides["env.task"] = args.task
    if args.algo is not None:
        overrides["algo.name"] = args.algo
    if args.residual:
        overrides["action.residual"] = True
    if args.residual_expert is not None:
        overrides["action.expert"] = args.residual_expert
    if args.bc_warmstart is not None:
        overrides["expert.samples"] = args.bc_warmstart
    if args.env_kwargs:
        overrides["env.kwargs"] = {**base.env.kwargs, **args.env_kwargs}
    block = {**base.to_block(), **overrides}
    if args.hyperparams:
        # unknown keys, named as given (a bare name is checked against the run's algorithm, the config's or --algo's)
        nested({"algo.name": overrides.get("algo.name", base.algo.name), **args.hyperparams}, "--hyperparams")
        block.update(args.hyperparams)
    return RunConfig.from_block(block, env)


# ------------------------------------------------------------------------------- run folders
def next_run_folder(log_folder: str, algo: str, env_id: str) -> str:
    """``LOG_FOLDER/ALGO/ENV_N`` with N one more than the largest existing (rl-zoo3's layout)."""
    root = os.path.join(log_folder, algo)
    existing = [int(m.group(1)) for p in glob.glob(os.path.join(root, f"{env_id}_*"))
                if (m := re.search(r"_(\d+)$", p))]
    return os.path.join(root, f"{env_id}_{max(existing, default=0) + 1}")


def find_run_folder(path: str) -> str:
    """The run folder of ``path``: a run folder, or a model, ``best/`` or checkpoint inside one.

    Raises:
        FileNotFoundError: if ``path`` is missing or no folder above it holds a ``config.yml``.
    """
    path = os.path.abspath(os.path.expanduser(path))
    if not os.path.exists(path):
        raise FileNotFoundError(f"--resume path not found: {path}")
    folder = path if os.path.isdir(path) else os.path.dirname(path)
    for candidate in (folder, os.path.dirname(folder), os.path.dirname(os.path.dirname(folder))):
        if os.path.isfile(os.path.join(candidate, CONFIG_FILE)):
            return candidate
    raise FileNotFoundError(f"--resume: no {CONFIG_FILE} in or above {path}; resume needs a run folder "
                            f"written by python -m train")
