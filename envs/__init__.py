"""Gymnasium environment of a free-floating planar space manipulator.

Importing this package registers ``SpaceManipulator-v0`` (cheaply: MuJoCo and the compiled kernel
load when an env is made); ``gymnasium.make("envs:SpaceManipulator-v0")`` imports it for you, and
``gymnasium.make("SpaceManipulator-v0")`` works after ``import envs``. Its ``vector_entry_point`` is
the twin vector env (:class:`envs.twin_vector.TwinVectorEnv`, every row stepped in compiled code),
so ``gymnasium.make_vec("envs:SpaceManipulator-v0", num_envs=N)`` builds that unless
``vectorization_mode`` is "sync" or "async" (copies of the MuJoCo env).
"""

from typing import Any

from gymnasium.envs.registration import register, registry

ENV_ID = "SpaceManipulator-v0"

if ENV_ID not in registry:
    register(id=ENV_ID, entry_point="envs.space_manipulator:SpaceManipulatorEnv",
             vector_entry_point="envs.twin_vector:TwinVectorEnv")


def __getattr__(name: str) -> Any:
    if name == "SpaceManipulatorEnv":  # MuJoCo and numba only when the class is asked for
        from envs.space_manipulator import SpaceManipulatorEnv

        return SpaceManipulatorEnv
    raise AttributeError(f"module 'envs' has no attribute {name!r}")


__all__ = ["ENV_ID", "SpaceManipulatorEnv"]
