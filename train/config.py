"""Run settings (:class:`RunConfig`) and the command line of ``python -m train`` (rl-zoo3 conventions).

A config file holds one block per env id (rl-zoo3 style) of flat keys: the fields of
:class:`RunConfig`, and ``stable_baselines3.PPO``'s own keyword arguments. A run folder's
``config.yml`` is such a file with every setting spelled out, so ``--resume RUN``
continues that run with its own settings, and ``--config RUN/config.yml`` starts a new
run with them.
"""

from __future__ import annotations

import argparse
import dataclasses
import inspect
import os
import types
import typing
from dataclasses import dataclass, field
from typing import Any

import yaml

from envs.cli import KeyValueAction, parse_value  # noqa: F401  (parse_value: re-exported for tests)
from envs.tasks import VALIDATION_SEEDS, parse_seeds, require_not_evaluation
from policies import POLICY_NAMES
from policies.action_modes import ActionSpec
from train.dagger import DaggerConfig

DEFAULT_CONFIG = os.path.join(os.path.dirname(__file__), "configs", "ppo.yml")
DEFAULT_ENV = "SpaceManipulator-v0"
DEFAULT_LOG_FOLDER = "logs"
CONFIG_FILE = "config.yml"
#: Where PPO's samples come from (``RunConfig.vec_env``).
VEC_ENVS = ("mujoco", "twin")
#: PPO arguments that ``python -m train`` sets itself (from the run settings and flags).
PPO_RESERVED = ("self", "env", "seed", "verbose", "device", "tensorboard_log", "_init_setup_model")

_ACTION = ActionSpec()  # the action settings' defaults live in policies.action_modes
_DAGGER = DaggerConfig()  # the stages' defaults live with the stages


@dataclass
class RunConfig:
    """Settings of one training run; each key has its one default here.

    To add a setting, add a typed field with its default (config files and ``config.yml``
    pick it up, and unknown keys stay refused) and use it in ``train/trainer.py``.
    Field types are checked on construction: ``int``, ``float``, ``bool``, ``str``,
    ``dict``, ``X | None`` and ``list[int]`` (seed lists, also given as text "900-909").

    Env:
        env: Gymnasium env id (a config file's block key).
        task: training task, "reference" or "random".
        env_kwargs: extra env keyword arguments.
        n_envs: parallel envs (mujoco: SubprocVecEnv when > 1; twin: rows of one batch).
        vec_env: where PPO collects its samples: "mujoco" (copies of the MuJoCo env) or "twin"
            (``train.twin_vec_env.TwinVecEnv``, the compiled twin: many envs on one core;
            non-residual action modes and the env's own reward only). Evaluation is MuJoCo's.
        normalize: VecNormalize keyword arguments ({} or None: no normalization).
    Action (see :class:`policies.action_modes.ActionSpec`):
        action_mode, residual, residual_expert, residual_expert_kwargs, residual_scale,
        null_accel_step, knot_hold, drop_observations, task_features.
    Reward (see ``train.wrappers.RelativeTorqueReward``; relative_reward 0: the env's own):
        relative_reward, relative_baseline, relative_per_step, relative_normalizer.
    Behaviour cloning before PPO (``train.imitation``; bc_warmstart 0: none):
        bc_warmstart (samples), bc_expert, bc_expert_kwargs, bc_seeds, bc_noise, bc_epochs,
        bc_learning_rate.
    Learning from solved tasks before PPO (``train.stages``; dataset None: none):
        dataset: a profile set of training tasks (``python -m policies.solve_optimal --dataset``);
            dataset_tasks: use its first N (0: all); validation_dataset: a profile set of
            validation tasks (seeds 0–999) that scores each stage.
        clone_epochs, clone_batch, clone_learning_rate: cloning the replayed optima.
        dagger_rounds, dagger_tasks, dagger_epochs: DAgger on the solver's re-plans.
        stage_snapshots: save each stage's agent under RUN/stages/.
        critic_warmup: PPO updates with the actor held still (the critic learns the returns first).
    Run:
        seed: RNG seed of the model and the training envs (not an evaluation seed).
        n_timesteps: PPO env steps of this invocation (0: imitation only).
        eval_seeds: held-out validation tasks of EvalCallback, which picks ``best/``.
        eval_freq, save_freq: evaluate / checkpoint every N total env steps (≤ 0: never).
        verbose: SB3 verbosity.
        ppo_kwargs: ``stable_baselines3.PPO`` keyword arguments (flat keys in a config file).
    """

    env: str = DEFAULT_ENV
    task: str = "random"
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    n_envs: int = 1
    vec_env: str = "mujoco"
    normalize: dict[str, Any] | None = field(default_factory=lambda: {"norm_obs": True, "norm_reward": True})

    action_mode: str = _ACTION.action_mode
    residual: bool = _ACTION.residual
    residual_expert: str = _ACTION.expert
    residual_expert_kwargs: dict[str, Any] = field(default_factory=dict)
    residual_scale: float = _ACTION.residual_scale
    null_accel_step: float = _ACTION.null_accel_step
    knot_hold: int = _ACTION.knot_hold
    drop_observations: list[int] = field(default_factory=list)
    task_features: bool = _ACTION.task_features

    relative_reward: float = 0.0
    relative_baseline: str = "pinv"
    relative_per_step: bool = False
    relative_normalizer: float | None = None

    bc_warmstart: int = 0
    bc_expert: str = "dme"
    bc_expert_kwargs: dict[str, Any] = field(default_factory=dict)
    bc_seeds: list[int] = field(default_factory=list)
    bc_noise: float = 0.0
    bc_epochs: int = 30
    bc_learning_rate: float = 1e-3

    dataset: str | None = None
    dataset_tasks: int = 0
    validation_dataset: str | None = None
    clone_epochs: int = 40
    clone_batch: int = 1024
    clone_learning_rate: float = 1e-3
    dagger_rounds: int = 0
    dagger_tasks: int = _DAGGER.tasks
    dagger_epochs: int = 10
    stage_snapshots: bool = True
    critic_warmup: int = 0

    seed: int = 0
    n_timesteps: int = 100_000
    eval_seeds: list[int] = field(default_factory=lambda: list(range(900, 910)))
    eval_freq: int = 20_000
    save_freq: int = 50_000
    verbose: int = 1
    ppo_kwargs: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        hints = typing.get_type_hints(type(self))
        for f in dataclasses.fields(self):
            setattr(self, f.name, _checked(f.name, getattr(self, f.name), hints[f.name]))
        self.action_spec()  # validates the action settings
        if self.n_timesteps < 0 or (self.n_timesteps == 0 and self.bc_warmstart <= 0 and not self.dataset):
            raise ValueError(f"n_timesteps must be positive (0 only with bc_warmstart or a dataset: imitation "
                             f"only), got {self.n_timesteps}")
        expert = self.residual_expert.partition(":")[0].strip().lower()
        if expert not in POLICY_NAMES:
            raise ValueError(f"residual_expert: unknown policy {self.residual_expert!r}; expected one of "
                             f"{', '.join(POLICY_NAMES)}")
        if self.dataset and (self.action_mode != "null_speed" or self.residual):
            raise ValueError(f"the stages (dataset) teach the null_speed action mode, not residual; got action_mode "
                             f"{self.action_mode!r}{' residual' if self.residual else ''} (set dataset: null to skip "
                             f"them)")
        if self.dataset and not self.validation_dataset:
            raise ValueError("a dataset needs a validation_dataset (validation seeds 0–999) to score its stages")
        for name in ("dataset_tasks", "dagger_rounds", "clone_epochs", "dagger_epochs"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be non-negative, got {getattr(self, name)}")
        if "task" in self.env_kwargs:
            raise ValueError("env_kwargs must not set the task; use the task setting (--task)")
        if self.n_envs < 1:
            raise ValueError(f"n_envs must be at least 1, got {self.n_envs}")
        if self.vec_env not in VEC_ENVS:
            raise ValueError(f"vec_env must be one of {', '.join(VEC_ENVS)}, got {self.vec_env!r}")
        if self.vec_env == "twin" and (self.residual or (self.relative_reward and (
                self.relative_baseline != "pinv" or self.relative_per_step or self.relative_normalizer))):
            raise ValueError("vec_env 'twin' runs no residual actions, and its relative_reward is the plain one "
                             "against pinv (other experts and baselines read the MuJoCo simulator); use vec_env "
                             "'mujoco'")
        if self.bc_warmstart < 0:
            raise ValueError(f"bc_warmstart must be non-negative, got {self.bc_warmstart}")
        if self.seed < 0:
            raise ValueError(f"seed must be non-negative, got {self.seed}")
        require_not_evaluation([self.seed], "seed")
        require_not_evaluation(range(self.seed, self.seed + self.n_envs), "seed + env index (the training envs' seeds)")
        require_not_evaluation(self.bc_seeds, "bc_seeds")
        if not self.eval_seeds or any(s not in VALIDATION_SEEDS for s in self.eval_seeds):
            raise ValueError(f"eval_seeds must be validation seeds "
                             f"({VALIDATION_SEEDS.start}–{VALIDATION_SEEDS.stop - 1}), got {self.eval_seeds}")
        check_ppo_keys(self.ppo_kwargs)

    def action_spec(self) -> ActionSpec:
        """What the agent's action means (stored in the model's ``policy.json``)."""
        return ActionSpec(action_mode=self.action_mode, residual=self.residual, residual_scale=self.residual_scale,
                          expert=self.residual_expert, expert_kwargs=dict(self.residual_expert_kwargs),
                          null_accel_step=self.null_accel_step, knot_hold=self.knot_hold,
                          drop_observations=tuple(self.drop_observations), task_features=self.task_features)

    # ------------------------------------------------------------------ files
    @classmethod
    def from_block(cls, block: dict[str, Any], env: str = DEFAULT_ENV, source: str | None = None) -> RunConfig:
        """A config from one block of flat keys: run fields, and PPO kwargs for the rest.

        Raises:
            ValueError: for a key that is neither, or a bad value (the message names ``source``,
                the file, if given).
        """
        prefix = f"{source}: " if source else ""
        if not isinstance(block, dict):
            raise ValueError(f"{prefix}the {env!r} block must be a mapping of keys to values")
        run, ppo = split_keys(block, source or "settings")
        try:
            return cls(env=env, **run, ppo_kwargs=ppo)
        except (TypeError, ValueError) as err:
            raise ValueError(f"{prefix}{err}") from None

    @classmethod
    def from_file(cls, path: str, env: str = DEFAULT_ENV) -> RunConfig:
        """The ``env`` block (or a 'default' block) of a YAML config file."""
        data = _read_yaml(path)
        block = data.get(env, data.get("default"))
        if block is None:
            raise ValueError(f"config {path} has no block for {env!r} (and no 'default')")
        return cls.from_block(block, env, source=path)

    @classmethod
    def from_run_folder(cls, folder: str) -> RunConfig:
        """The settings a run was trained with, from its ``config.yml``.

        Also reads the layout of runs from before :class:`RunConfig` (``run:``, ``ppo:``,
        ``seed:`` and ``env:`` blocks).
        """
        path = os.path.join(folder, CONFIG_FILE)
        data = _read_yaml(path)
        if set(data) >= {"run", "ppo"}:  # the older layout
            block = {**data["run"], **data["ppo"], "seed": data.get("seed", 0)}
            return cls.from_block(block, data.get("env", DEFAULT_ENV), source=path)
        if len(data) != 1:
            raise ValueError(f"{path}: expected one block (the env id), got {', '.join(map(str, data)) or 'none'}")
        (env, block), = data.items()
        return cls.from_block(block, env, source=path)

    def to_block(self) -> dict[str, Any]:
        """Flat keys (run fields, then PPO kwargs), as in a config file."""
        values = dataclasses.asdict(self)
        values.pop("env")
        ppo = values.pop("ppo_kwargs")
        return {**values, **ppo}

    def save(self, folder: str) -> str:
        """Write ``folder/config.yml``; returns its path."""
        path = os.path.join(folder, CONFIG_FILE)
        with open(path, "w") as f:
            f.write("# Settings of this run (python -m train). --resume RUN continues it with them;\n"
                    "# --config RUN/config.yml starts a new run with them.\n")
            yaml.safe_dump({self.env: self.to_block()}, f, sort_keys=False)
        return path

    def replace(self, **changes: Any) -> RunConfig:
        """A copy with ``changes`` (validated again)."""
        return dataclasses.replace(self, **changes)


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


def ppo_parameters() -> list[str]:
    """The ``stable_baselines3.PPO`` keyword arguments a config may set."""
    from stable_baselines3 import PPO

    return [p for p in inspect.signature(PPO.__init__).parameters if p not in PPO_RESERVED]


def check_ppo_keys(kwargs: dict[str, Any]) -> None:
    """Refuse unknown PPO arguments, and text where PPO's default is a number."""
    from stable_baselines3 import PPO

    unknown = sorted(set(kwargs) - set(ppo_parameters()))
    if unknown:
        raise ValueError(f"unknown PPO hyperparameter(s) {', '.join(map(repr, unknown))}")
    check_numbers(PPO.__init__, kwargs, "PPO hyperparameter")


def check_numbers(function: Any, kwargs: dict[str, Any], what: str) -> None:
    """ValueError for a keyword argument of ``function`` whose default is a number but whose value is not."""
    parameters = inspect.signature(function).parameters
    for key, value in kwargs.items():
        default = parameters[key].default if key in parameters else None
        if isinstance(default, (int, float)) and not isinstance(default, bool) and (
                isinstance(value, bool) or not isinstance(value, (int, float))):
            raise ValueError(f"{what} {key} must be a number, got {value!r}")


def split_keys(block: dict[str, Any], source: str) -> tuple[dict[str, Any], dict[str, Any]]:
    """(run fields, PPO kwargs) of a flat block; ValueError for a key that is neither."""
    fields = {f.name for f in dataclasses.fields(RunConfig)} - {"env", "ppo_kwargs"}
    ppo_names = set(ppo_parameters())
    unknown = sorted(str(k) for k in block if k not in fields and k not in ppo_names)
    if unknown:
        raise ValueError(f"{source}: unknown key(s) {', '.join(map(repr, unknown))}: neither a run setting "
                         f"(train.config.RunConfig) nor a stable_baselines3.PPO argument")
    return ({k: v for k, v in block.items() if k in fields}, {k: v for k, v in block.items() if k not in fields})


# ---------------------------------------------------------------------- command line
def build_parser() -> argparse.ArgumentParser:
    """Flags left out keep the config's value (or, with ``--resume``, the run's own)."""
    p = argparse.ArgumentParser(prog="python -m train",
                                description="Train PPO on SpaceManipulator-v0 to cut joint torque.")
    p.add_argument("--algo", default="ppo", choices=["ppo"], help="RL algorithm (only PPO)")
    p.add_argument("--env", default=None, help=f"environment id (default {DEFAULT_ENV})")
    p.add_argument("-n", "--timesteps", type=int, default=None,
                   help="timesteps to train in this run (config: n_timesteps)")
    p.add_argument("--seed", type=int, default=None,
                   help="random seed (config: seed; not an evaluation seed 1000-9999)")
    p.add_argument("--n-envs", type=int, default=None, help="parallel envs; SubprocVecEnv when > 1")
    p.add_argument("--task", choices=["reference", "random"], default=None, help="training task")
    p.add_argument("--env-kwargs", nargs="+", action=KeyValueAction, default=None, metavar="K:V",
                   help="extra env keyword arguments")
    p.add_argument("--hyperparams", "-params", nargs="+", action=KeyValueAction, default=None, metavar="K:V",
                   help="override config keys: PPO hyperparameters or run settings")
    p.add_argument("--config", default=None, help="YAML of settings (default: train/configs/ppo.yml)")
    p.add_argument("-f", "--log-folder", default=None, help=f"where run folders go (default: {DEFAULT_LOG_FOLDER})")
    p.add_argument("-tb", "--tensorboard", default=None, help="tensorboard log folder (default: RUN/tb)")
    p.add_argument("--eval-freq", type=int, default=None, help="evaluate every N total env steps (≤ 0: never)")
    p.add_argument("--save-freq", type=int, default=None, help="checkpoint every N total env steps (≤ 0: never)")
    p.add_argument("--resume", default=None, metavar="RUN",
                   help="continue a run (its folder, model.zip or a checkpoint) with its own settings, in its folder")
    p.add_argument("--residual", action="store_true", default=None,
                   help="learn a residual on top of the expert")
    p.add_argument("--residual-expert", default=None, help="expert for --residual (default from config)")
    p.add_argument("--bc-warmstart", type=int, default=None, metavar="N",
                   help="imitate the expert for N samples before PPO")
    p.add_argument("--name", default=None, help="run folder name (default: ENV_N)")
    p.add_argument("--device", default="cpu", help="torch device")
    p.add_argument("--no-progress-bar", action="store_true", help="disable the progress bar")
    p.add_argument("-v", "--verbose", type=int, default=None, help="SB3 verbosity (config: verbose, default 1)")
    return p


#: Flags that change what is trained; ``--resume`` refuses them (the run's config.yml decides).
RESUME_REFUSED = ("config", "env", "task", "env_kwargs", "hyperparams", "residual", "residual_expert",
                  "bc_warmstart", "name", "log_folder")
#: Flags that ``--resume`` applies on top of the run's settings: flag dest → RunConfig field.
OVERRIDES = {"timesteps": "n_timesteps", "n_envs": "n_envs", "seed": "seed", "eval_freq": "eval_freq",
             "save_freq": "save_freq", "verbose": "verbose"}


def _flag(dest: str) -> str:
    return {"log_folder": "-f/--log-folder", "hyperparams": "--hyperparams"}.get(dest, "--" + dest.replace("_", "-"))


def resolve(args: argparse.Namespace, run_folder: str | None = None) -> RunConfig:
    """The run's settings: the config file (or, resuming, ``run_folder``'s) plus the flags given.

    Raises:
        FileNotFoundError, ValueError: for a missing file, a bad key or value, or a flag that
            ``--resume`` cannot honour.
    """
    overrides = {field_name: getattr(args, dest) for dest, field_name in OVERRIDES.items()
                 if getattr(args, dest) is not None}
    if run_folder is not None:
        given = [_flag(dest) for dest in RESUME_REFUSED if getattr(args, dest) is not None]
        if given:
            raise ValueError(f"--resume continues the run with its own {CONFIG_FILE} and folder; "
                             f"{', '.join(given)} cannot change it (start a new run instead)")
        return RunConfig.from_run_folder(run_folder).replace(**overrides)
    env = args.env or DEFAULT_ENV
    base = RunConfig.from_file(args.config or DEFAULT_CONFIG, env)
    if args.task is not None:
        overrides["task"] = args.task
    if args.residual:
        overrides["residual"] = True
    if args.residual_expert is not None:
        overrides["residual_expert"] = args.residual_expert
    if args.bc_warmstart is not None:
        overrides["bc_warmstart"] = args.bc_warmstart
    if args.env_kwargs:
        overrides["env_kwargs"] = {**base.env_kwargs, **args.env_kwargs}
    block = {**base.to_block(), **overrides}
    if args.hyperparams:
        split_keys(args.hyperparams, "--hyperparams")  # unknown keys, named as given
        block.update(args.hyperparams)
    return RunConfig.from_block(block, env)
