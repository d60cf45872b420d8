"""Conventional norm minimization: the pseudo-inverse controller (paper, ref. [5])."""

from __future__ import annotations

import numpy as np

from policies.base import Policy


class PseudoInverse(Policy):
    """Zero null-space velocity, so q̇_d = J*⁺ v_d: the minimum-norm joint rates.

    This is the paper's "conventional norm (of joint angles) minimization" row.
    """

    name = "pinv"

    def _action(self, observation: np.ndarray) -> np.ndarray:
        return np.zeros(3)  # needs nothing from the env
