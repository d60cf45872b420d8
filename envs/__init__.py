"""Gymnasium environment of a free-floating planar space manipulator.

Importing this package registers ``SpaceManipulator-v0``; ``gymnasium.make(
"envs:SpaceManipulator-v0")`` imports it for you.
"""

from gymnasium.envs.registration import register, registry

from envs.space_manipulator import SpaceManipulatorEnv

ENV_ID = "SpaceManipulator-v0"

if ENV_ID not in registry:
    register(id=ENV_ID, entry_point="envs.space_manipulator:SpaceManipulatorEnv")

__all__ = ["ENV_ID", "SpaceManipulatorEnv"]
