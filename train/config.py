"""Run settings of ``python -m train``: :class:`RunConfig`, typed and nested by concern, its YAML files and checks.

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

Every field has its one default in its section's dataclass. A block may also name a setting as
``section.field: value``, and a bare name is one of the algorithm's (SB3's) own keyword arguments
(:mod:`train.algorithms`). A run folder's ``config.yml`` spells every setting out, so ``--resume RUN``
continues that run with its own settings and ``--config RUN/config.yml`` starts a new run with them.
The command line that overrides these settings is :mod:`train.cli`.
"""

from __future__ import annotations

import dataclasses
import os
import types
import typing
from dataclasses import InitVar, dataclass, field
from typing import Any

import yaml

from envs.seeds import TRAINING_SEED_START, VALIDATION_SEEDS, parse_seeds, require_not_evaluation
from envs.settings import EnvSettings
from policies import POLICY_NAMES
from policies.action_modes import ActionSpec
from policies.optimal.config import SolverConfig
from train.algorithms import ALGOS, algo_parameters, check_algo_keys

DEFAULT_CONFIG = os.path.join(os.path.dirname(__file__), "configs", "ppo.yml")
DEFAULT_ENV = "SpaceManipulator-v0"
CONFIG_FILE = "config.yml"
#: Where the agent's samples come from (``EnvConfig.vec_env``).
VEC_ENVS = ("mujoco", "twin")
#: Who labels DAgger's states (``DaggerConfig.expert``).
DAGGER_EXPERTS = ("solver", "mpc")
#: What picks a run's ``best/`` (``RunSettings.best_metric``; ``train.evaluation.TorqueEvalCallback``).
BEST_METRICS = ("reward", "median_ratio")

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
        _check_learning(self)
        _check_env(self.env, self.action, self.reward)
        _check_run(self.run, self.expert)
        if check_algo:
            check_algo_keys(self.algo.name, self.algo.kwargs)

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
        """A config from one block: section mappings, dotted ``section.field`` names, or algorithm kwargs.

        Raises:
            ValueError: for a key that is none of these, or a bad value (the message names ``source``,
                the file, if given).
        """
        prefix = f"{source}: " if source else ""
        if not isinstance(block, dict):
            raise ValueError(f"{prefix}the {env!r} block must be a mapping of keys to values")
        try:
            sections = nested(block)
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
        """The settings a run was trained with, from its ``config.yml``."""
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
        """A copy with ``changes`` (dotted names, ``section.field``), checked again."""
        sections = self.to_block()
        sections["env"]["id"] = self.env.id
        for key, value in changes.items():
            name, _, rest = key.partition(".")
            if name not in SECTIONS or not rest:
                raise ValueError(f"unknown setting {key!r}")
            sections[name][rest] = value
        return RunConfig(**{name: build_section(name, values) for name, values in sections.items()})


def nested(block: dict[str, Any], source: str | None = None) -> dict[str, dict[str, Any]]:
    """{section: {field: value}} of a block; a key that is neither a section, a dotted ``section.field``
    nor an algorithm kwarg is refused by name."""
    where = f"{source}: " if source else ""
    sections: dict[str, dict[str, Any]] = {}
    loose: dict[str, Any] = {}
    for key, value in block.items():
        key = str(key)
        if key in SECTIONS and isinstance(value, dict):
            sections.setdefault(key, {}).update(value)
        elif "." in key:
            name, _, rest = key.partition(".")
            if name not in SECTIONS:
                raise ValueError(f"{where}unknown section {name!r} in {key!r}; sections are {', '.join(SECTIONS)}")
            sections.setdefault(name, {})[rest] = value
        else:
            loose[key] = value
    if loose:
        algo = str(sections.get("algo", {}).get("name", AlgoConfig.name))
        unknown = sorted(set(loose) - set(algo_parameters(algo)))
        if unknown:
            raise ValueError(f"{where}unknown key(s) {', '.join(map(repr, unknown))}: neither a section "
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


# ------------------------------------------------------------------------------- checks
#: The agent action modes the stages (cloning, DAgger) teach: a set solved in the env's mode of the same name.
STAGE_MODES = ("null_speed", "path", "path_along")


def _check_learning(cfg: RunConfig) -> None:
    """The algorithm, the expert and the stages before it (raises ValueError)."""
    action, expert, clone, dagger, algo = cfg.action, cfg.expert, cfg.clone, cfg.dagger, cfg.algo
    if algo.name not in ALGOS:
        raise ValueError(f"algo.name must be one of {', '.join(ALGOS)}, got {algo.name!r}")
    if algo.n_timesteps < 0 or (algo.n_timesteps == 0 and expert.samples <= 0 and not clone.dataset):
        raise ValueError(f"algo.n_timesteps must be positive (0 only with expert.samples or a clone.dataset: "
                         f"imitation only), got {algo.n_timesteps}")
    policy = action.expert.partition(":")[0].strip().lower()
    if policy not in POLICY_NAMES:
        raise ValueError(f"action.expert: unknown policy {action.expert!r}; expected one of {', '.join(POLICY_NAMES)}")
    if clone.dataset and (action.mode not in STAGE_MODES or action.residual):
        raise ValueError(f"the stages (clone.dataset) teach the {', '.join(STAGE_MODES)} action modes, not residual; "
                         f"got action.mode {action.mode!r}{' residual' if action.residual else ''} (set "
                         f"clone.dataset: null to skip them)")
    if clone.dataset and dagger.rounds and dagger.expert == "mpc" and action.mode != "null_speed":
        raise ValueError(f"dagger.expert 'mpc' labels the null_speed action mode; use 'solver' in {action.mode!r}")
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


def _check_env(env: EnvConfig, action: ActionConfig, reward: RewardConfig) -> None:
    """The training envs and their settings, every one checked by ``EnvSettings`` before MuJoCo loads."""
    if "task" in env.kwargs:
        raise ValueError("env.kwargs must not set the task; use env.task (--task)")
    try:
        EnvSettings.from_kwargs(env.kwargs)
    except ValueError as err:
        raise ValueError(f"env.kwargs: {err}") from None
    if env.n_envs < 1:
        raise ValueError(f"env.n_envs must be at least 1, got {env.n_envs}")
    if env.vec_env not in VEC_ENVS:
        raise ValueError(f"env.vec_env must be one of {', '.join(VEC_ENVS)}, got {env.vec_env!r}")
    if env.vec_env == "twin" and (action.residual or (reward.relative and (
            reward.baseline != "pinv" or reward.per_step or reward.normalizer))):
        raise ValueError("env.vec_env 'twin' runs no residual actions, and its reward.relative is the plain one "
                         "against pinv (other experts and baselines read the MuJoCo simulator); use vec_env "
                         "'mujoco'")


def _check_run(run: RunSettings, expert: ExpertConfig) -> None:
    """Seeds (none from the evaluation range) and what picks ``best/``."""
    if run.seed < 0:
        raise ValueError(f"run.seed must be non-negative, got {run.seed}")
    require_not_evaluation([run.seed], "run.seed")
    require_not_evaluation(expert.seeds, "expert.seeds")
    if run.best_metric not in BEST_METRICS:
        raise ValueError(f"run.best_metric must be one of {', '.join(BEST_METRICS)}, got {run.best_metric!r}")
    if not run.eval_seeds or any(s not in VALIDATION_SEEDS for s in run.eval_seeds):
        raise ValueError(f"run.eval_seeds must be validation seeds "
                         f"({VALIDATION_SEEDS.start}–{VALIDATION_SEEDS.stop - 1}), got {run.eval_seeds}")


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
