"""Gymnasium environment of a free-floating planar space manipulator.

Importing this package registers ``SpaceManipulator-v0``; ``gymnasium.make(
"envs:SpaceManipulator-v0")`` imports it for you. Its ``vector_entry_point`` is the batched
torch twin (:class:`envs.twin_vector.TwinVectorEnv`), so ``gymnasium.make_vec(
"envs:SpaceManipulator-v0", num_envs=N)`` builds that unless ``vectorization_mode`` is
"sync" or "async" (copies of the MuJoCo env).
"""

from gymnasium.envs.registration import register, registry

from envs.space_manipulator import SpaceManipulatorEnv

ENV_ID = "SpaceManipulator-v0"

if ENV_ID not in registry:
    register(id=ENV_ID, entry_point="envs.space_manipulator:SpaceManipulatorEnv",
             vector_entry_point="envs.twin_vector:TwinVectorEnv")

__all__ = ["ENV_ID", "SpaceManipulatorEnv"]
