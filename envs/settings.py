"""``EnvSettings``: every setting of ``SpaceManipulator-v0``, each defined once with its default, unit and check.

The MuJoCo env, the twin, the vector env, the solver's task key and the scoreboard's metadata
all read these fields; adding a setting is one field here (its default, unit, description and
check), and every consumer picks it up::

    settings = EnvSettings(task="random", nu_max=0.5)     # checked on construction
    settings.replace(control_dt=0.05)                       # a changed copy, checked again
    EnvSettings.from_kwargs({"duration": 5.0})              # unknown names are refused by name

Units are SI (s, m, rad/s); ``xml_file`` is the MJCF of the plant (the robot's only source of
physical parameters). Values that depend on the MJCF (the control tick must be a multiple of its
time step) are checked where the model is read (:func:`envs.space_manipulator.compile_plant`).
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import os
from dataclasses import dataclass, field
from typing import Any, Callable, Iterable, Sequence

DEFAULT_XML = os.path.join(os.path.dirname(__file__), "assets", "space_manipulator.xml")
TASKS = ("reference", "random")
#: What the computed-torque controller's model of the robot is (``controller_model``).
CONTROLLER_MODELS = ("exact", "nominal", "estimated")
#: What the agent's action is (``action_mode``): the card's null-space joint velocity, the joint torques, or the
#: null-space velocity with a bounded correction of the hand's reference (``path``: along and across the line;
#: ``path_along``: along it only; ``envs.kernel.path``). The env's docstring has their action tables.
ACTION_MODES = ("null_speed", "torque", "path", "path_along")
#: The path correction's components per action mode (the compiled loop's ``path_axes``): 0 none, 1 along, 2 both.
PATH_AXES = {"path": 2, "path_along": 1}


def action_size(action_mode: str) -> int:
    """The env action's size in ``action_mode``: 3, plus one per path component."""
    return 3 + PATH_AXES.get(action_mode, 0)


# Checks, one per kind of value (each returns an error message or None).
Check = Callable[[str, Any], "str | None"]


def _positive(name: str, value: Any) -> str | None:
    if not _real(value) or not math.isfinite(value) or value <= 0:
        return f"{name} must be a positive finite number, got {value!r}"
    return None


def _non_negative(name: str, value: Any) -> str | None:
    if not _real(value) or not math.isfinite(value) or value < 0:
        return f"{name} must be a non-negative finite number, got {value!r}"
    return None


def _task(name: str, value: Any) -> str | None:
    return None if value in TASKS else f"unknown {name} {value!r}; expected one of {TASKS}"


def _path(name: str, value: Any) -> str | None:
    return None if isinstance(value, (str, os.PathLike)) else f"{name} must be a path, got {value!r}"


def _action_mode(name: str, value: Any) -> str | None:
    return None if value in ACTION_MODES else f"unknown {name} {value!r}; expected one of {ACTION_MODES}"


def _controller_model(name: str, value: Any) -> str | None:
    return None if value in CONTROLLER_MODELS else f"unknown {name} {value!r}; expected one of {CONTROLLER_MODELS}"


def _ratio_range(name: str, value: Any) -> str | None:
    if (not isinstance(value, (tuple, list)) or len(value) != 2 or not all(_real(v) and math.isfinite(v) and v > 0
                                                                            for v in value) or value[0] > value[1]):
        return f"{name} must be two positive finite numbers (low, high) with low ≤ high, got {value!r}"
    return None


def _torque_limit(name: str, value: Any) -> str | None:
    """One limit for every joint or a per-joint triple, each positive (inf: none); no nan, no string."""
    values = list(value) if isinstance(value, (tuple, list)) else [value]
    if (isinstance(value, (tuple, list)) and len(values) != 3) or not all(
            _real(v) and not math.isnan(v) and v > 0 for v in values):
        return f"{name} must be a positive number of N·m (inf: no limit) or three of them, one per joint, got {value!r}"
    return None


def torque_limits(value: "float | tuple[float, float, float]") -> tuple[float, float, float]:
    """The per-joint limits [3, N·m] of a ``torque_limit`` setting (one value or three)."""
    return tuple(float(v) for v in value) if isinstance(value, (tuple, list)) else (float(value),) * 3


def _real(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def setting(default: Any, unit: str, doc: str, check: Check, rollout: bool = True, model_error: bool = False,
            sparse: bool = False) -> Any:
    """A field of :class:`EnvSettings`: its default, unit, one-line description and check.

    ``rollout`` says whether the value changes what a fixed profile of actions does to the
    robot (the solver's task key covers those); the reward weights, for instance, do not.
    ``model_error`` marks what makes the plant or the controller's model differ from the MJCF's
    robot (:meth:`EnvSettings.nominal` resets them); at their defaults (none) they are left out of
    :meth:`EnvSettings.rollout_dict`, so a nominal robot's task keys do not depend on them; ``sparse`` does
    the same for a setting that is not model error (the action mode).
    """
    return field(default=default, metadata={"unit": unit, "doc": doc, "check": check, "rollout": rollout,
                                            "model_error": model_error, "sparse": sparse or model_error})


@dataclass(frozen=True)
class EnvSettings:
    """Every setting of ``SpaceManipulator-v0`` (see the module docstring); frozen and checked."""

    task: str = setting("reference", "", '"reference" (the paper\'s task) or "random" (seeded draws)', _task,
                        rollout=False)
    duration: float = setting(10.0, "s", "T, the motion time", _positive)
    agent_dt: float = setting(0.1, "s", "agent step", _positive)
    control_dt: float = setting(0.005, "s", "computed-torque tick (a multiple of the MJCF time step)", _positive)
    nu_max: float = setting(1.0, "rad/s", "null-space velocity per unit action", _positive)
    k_e: float = setting(5.0, "1/s", "Cartesian feedback gain K_e", _positive)
    k_p: float = setting(100.0, "1/s²", "joint position gain K_p", _positive)
    k_v: float = setting(20.0, "1/s", "joint velocity gain K_v", _positive)
    reach_margin: float = setting(0.5, "m", "random tasks keep the line this far inside the reachable annulus",
                                  _non_negative)
    divergence_error: float = setting(0.5, "m", "hand error that ends the episode (diverged)", _positive)
    success_final_error: float = setting(0.01, "m", "success: final hand error below this", _positive)
    success_max_error: float = setting(0.05, "m", "success: tracking error never above this", _positive)
    torque_weight: float = setting(1.0, "1/(N·m·s)", "reward weight of ∫Σ|τᵢ|dt", _non_negative, rollout=False)
    tracking_weight: float = setting(0.1, "", "reward weight of (hand error / 5 cm)²", _non_negative, rollout=False)
    failure_penalty: float = setting(20.0, "", "reward once, when an episode ends unsuccessfully", _non_negative,
                                     rollout=False)
    payload_mass: float = setting(0.0, "kg", "a point mass at the hand that MuJoCo carries (a captured object); "
                                  "``reset(options={'payload_mass': m})`` sets one episode's", _non_negative,
                                  model_error=True)
    controller_model: str = setting("exact", "", '"exact" (the controller\'s chain is the plant\'s, payload and '
                                    'perturbations included), "nominal" (the MJCF\'s robot) or "estimated" (the '
                                    "MJCF's robot with the payload estimated on-line, ``envs.estimator``)",
                                    _controller_model, model_error=True)
    mass_ratio_range: tuple[float, float] = setting((1.0, 1.0), "", "each robot body's mass × U(low, high), drawn "
                                                    "at reset (robosuite's DomainRandomizationWrapper style)",
                                                    _ratio_range, model_error=True)
    inertia_ratio_range: tuple[float, float] = setting((1.0, 1.0), "", "each robot body's inertia × U(low, high), "
                                                       "drawn at reset", _ratio_range, model_error=True)
    velocity_noise: float = setting(0.0, "", "relative std of the Gaussian noise on each base and joint velocity "
                                    "the payload estimator measures (seeded by reset)", _non_negative,
                                    model_error=True)
    torque_limit: float | tuple[float, float, float] = setting(
        math.inf, "N·m", "the joints' torque limit |τᵢ| ≤ limit (one value, or one per joint): the controller "
        "saturates at it and MuJoCo's actuators cannot exceed it (their ``forcerange``); inf: none, as the MJCF",
        _torque_limit, model_error=True)
    action_mode: str = setting("null_speed", "", '"null_speed" (the action is the null-space joint velocity '
                               "added to J*⁺v_d, the computed-torque loop tracking the reference), \"torque\" "
                               "(the action is the joint torque, held over the agent step, open loop), \"path\" "
                               "(the null-space velocity and a bounded correction δ of the hand's reference, along "
                               "and across the line) or \"path_along\" (δ along the line only)",
                               _action_mode, sparse=True)
    torque_scale: float = setting(1000.0, "N·m", "the ``torque`` mode's torque per unit action where "
                                  "``torque_limit`` is inf (with a limit, one unit is the limit)", _positive,
                                  sparse=True)
    path_margin: float = setting(0.045, "m", "the ``path`` modes' bound on the reference correction |δ| (inside "
                                 "``success_max_error``'s tube, leaving the rest to tracking)", _positive, sparse=True)
    path_final: float = setting(0.005, "m", "the ``path`` modes' bound on |δ| at t = T (inside "
                                "``success_final_error``)", _positive, sparse=True)
    path_settle: float = setting(1.0, "s", "the ``path`` modes' bound shrinks from ``path_margin`` to ``path_final`` "
                                 "over the episode's last ``path_settle`` (a minimum-jerk blend)", _positive,
                                 sparse=True)
    path_rate: float = setting(2.0, "1/s", "the ``path`` modes' rate of the correction's state z per unit action",
                               _positive, sparse=True)
    xml_file: str = setting(DEFAULT_XML, "", "the MJCF of the robot (every physical parameter)", _path)

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            message = f.metadata["check"](f.name, getattr(self, f.name))
            if message:
                raise ValueError(message)
            if f.metadata["model_error"] and isinstance(f.default, (float, tuple)):  # 100 and 100.0 key alike;
                value = getattr(self, f.name)  # a list (command line, JSON) is a tuple: hashable, as the default
                value = tuple(float(v) for v in value) if isinstance(value, (tuple, list)) else float(value)
                if f.name == "torque_limit" and isinstance(value, tuple) and len(set(value)) == 1:
                    value = value[0]  # three equal limits are one
                object.__setattr__(self, f.name, value)
        _multiple("agent_dt", self.agent_dt, "control_dt", self.control_dt)
        _multiple("duration", self.duration, "agent_dt", self.agent_dt)
        if self.action_mode in PATH_AXES:
            self._check_path()

    def _check_path(self) -> None:
        """The ``path`` modes' bounds sit inside the success rules' (``envs.kernel.path``)."""
        if not self.path_final < self.path_margin <= self.success_max_error:
            raise ValueError(f"path_final < path_margin <= success_max_error must hold (the correction stays inside "
                             f"the success tube), got {self.path_final}, {self.path_margin}, {self.success_max_error}")
        if not self.path_final < self.success_final_error:
            raise ValueError(f"path_final ({self.path_final}) must be below success_final_error "
                             f"({self.success_final_error})")
        if not self.path_settle <= self.duration:
            raise ValueError(f"path_settle ({self.path_settle}) must not exceed duration ({self.duration})")

    # ------------------------------------------------------------------ derived
    @property
    def n_steps(self) -> int:
        """Agent steps per episode."""
        return int(round(self.duration / self.agent_dt))

    @property
    def n_ticks(self) -> int:
        """Control ticks per agent step."""
        return int(round(self.agent_dt / self.control_dt))

    # ------------------------------------------------------------------ copies
    def replace(self, **changes: Any) -> "EnvSettings":
        """A checked copy with ``changes`` (names as the fields)."""
        return dataclasses.replace(self, **changes)

    def with_tick(self, control_dt: float) -> "EnvSettings":
        """These settings with a control tick of about ``control_dt`` [s] that divides the agent step
        (at least one tick per step); e.g. 0.05 gives the solver's and planner's coarse twin."""
        return self.replace(control_dt=self.agent_dt / max(1, int(round(self.agent_dt / control_dt))))

    @classmethod
    def from_kwargs(cls, kwargs: dict[str, Any], base: "EnvSettings | None" = None) -> "EnvSettings":
        """``base`` (default: the defaults) with the named settings changed.

        Raises:
            ValueError: for a name that is not a setting, or a bad value.
        """
        cls.check_names(kwargs)
        return dataclasses.replace(base or cls(), **kwargs)

    @classmethod
    def check_names(cls, names: Iterable[str], others: Sequence[str] = ()) -> None:
        """Refuse a name that is neither a setting nor one of ``others`` (keyword arguments the env passes on).

        Raises:
            ValueError: naming the env, each unknown name with its closest setting, and the settings.
        """
        known = (*cls.names(), *others)
        unknown = sorted(set(names) - set(known))
        if unknown:
            guesses = [f"{name!r}" + (f" (did you mean {close[0]!r}?)" if (close := difflib.get_close_matches(
                name, known, n=1)) else "") for name in unknown]
            extra = f" (and the keyword arguments {', '.join(others)})" if others else ""
            raise ValueError(f"SpaceManipulator-v0 has no setting {', '.join(guesses)}; its settings are "
                             f"{', '.join(cls.names())}{extra}")

    @classmethod
    def names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in dataclasses.fields(cls))

    def as_dict(self) -> dict[str, Any]:
        return {name: getattr(self, name) for name in self.names()}

    def nominal(self) -> "EnvSettings":
        """These settings without model error: the MJCF's robot, unloaded and without a torque limit, and a
        controller that knows it."""
        return self.replace(**{f.name: f.default for f in dataclasses.fields(self) if f.metadata["model_error"]})

    def rollout_dict(self) -> dict[str, Any]:
        """The settings that change a rollout (``rollout=True``), for keys and metadata, the model-error
        ones only where they are not at their defaults; the MJCF as its path relative to the package when
        it is the bundled one."""
        out = {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.metadata["rollout"]
               and not (f.metadata["sparse"] and getattr(self, f.name) == f.default)}
        out["xml_file"] = "bundled" if os.path.abspath(self.xml_file) == DEFAULT_XML else os.path.abspath(
            os.path.expanduser(str(self.xml_file)))
        return out

    @classmethod
    def markdown_table(cls) -> str:
        """The settings as a markdown table (name, default, unit, description): the env's docstring."""
        rows = ["| Setting | Default | Unit | Description |", "|---|---|---|---|"]
        for f in dataclasses.fields(cls):
            default = "bundled MJCF" if f.name == "xml_file" else repr(f.default)
            rows.append(f"| `{f.name}` | {default} | {f.metadata['unit']} | {f.metadata['doc']} |")
        return "\n".join(rows)


def _multiple(name: str, value: float, base_name: str, base: float) -> None:
    """Raise ``ValueError`` unless ``value`` is a positive integer multiple of ``base``."""
    n = value / base
    if round(n) < 1 or abs(n - round(n)) > 1e-6 * max(1.0, n):
        raise ValueError(f"{name} ({value}) must be a positive integer multiple of {base_name} ({base})")
