"""Plan hypotheses: a network from the task to K whole-episode null-speed plans, one head per branch.

The optimum branches (different final arm configurations and base rotations), so one regression
from the task to the optimum's coefficients averages branches into a plan that belongs to none.
:class:`PlanHeads` predicts K plans (K × n_coef coefficients of the optimum's B-spline family,
``policies.optimal.basis``) from the task as the learned agent sees it (cos and sin of q(0), the
hand's displacement / 2 m: ``policies.action_modes.task_features``); trained winner-takes-all
(``python -m train.plan_heads``), each head becomes the plan of the tasks it fits best. The twin
picks among them (``ppo-checked``): K whole-episode rollouts cost about 0.04 ms each on the 50 ms twin.

Inference is NumPy (a tanh MLP); the weights ship as one ``.npz``.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from policies.action_modes import task_features

#: The shipped heads (``python -m train.plan_heads`` writes them).
DEFAULT_HEADS = os.path.join(os.path.dirname(os.path.abspath(__file__)), "pretrained", "plan_heads.npz")


@dataclass(frozen=True)
class PlanHeads:
    """K plans per task from a tanh MLP.

    Attributes:
        weights, biases: the layers [out × in], [out]; the last layer's out is heads × n_coef.
        input_mean, input_std: normalization of the 8 task features.
        output_mean, output_std: the coefficients' scale [n_coef] (rad/s).
        heads: K.
    """

    weights: tuple[np.ndarray, ...]
    biases: tuple[np.ndarray, ...]
    input_mean: np.ndarray
    input_std: np.ndarray
    output_mean: np.ndarray
    output_std: np.ndarray
    heads: int

    @property
    def n_coef(self) -> int:
        return len(self.output_mean)

    def coefficients(self, q_start: np.ndarray, displacement: np.ndarray) -> np.ndarray:
        """Plans [B × K × n_coef] (rad/s) for tasks' start angles [B × 3] (rad) and displacements [B × 2] (m)."""
        h = (task_features(np.atleast_2d(q_start), np.atleast_2d(displacement)) - self.input_mean) / self.input_std
        for i, (W, b) in enumerate(zip(self.weights, self.biases)):
            h = h @ W.T + b
            if i < len(self.weights) - 1:
                h = np.tanh(h)
        return h.reshape(len(h), self.heads, self.n_coef) * self.output_std + self.output_mean

    def save(self, path: str) -> None:
        arrays = {f"w{i}": w for i, w in enumerate(self.weights)} | {f"b{i}": b for i, b in enumerate(self.biases)}
        np.savez(path, input_mean=self.input_mean, input_std=self.input_std, output_mean=self.output_mean,
                 output_std=self.output_std, heads=self.heads, layers=len(self.weights), **arrays)

    @classmethod
    def load(cls, path: str = DEFAULT_HEADS) -> "PlanHeads":
        """Raises FileNotFoundError, or ValueError for a file that is not a set of heads."""
        if not os.path.isfile(path):
            raise FileNotFoundError(f"plan heads not found: {path}")
        try:
            with np.load(path) as data:
                layers = int(data["layers"])
                return cls(weights=tuple(data[f"w{i}"] for i in range(layers)),
                           biases=tuple(data[f"b{i}"] for i in range(layers)),
                           input_mean=data["input_mean"], input_std=data["input_std"],
                           output_mean=data["output_mean"], output_std=data["output_std"], heads=int(data["heads"]))
        except (KeyError, ValueError, OSError) as err:
            raise ValueError(f"{path} is not a set of plan heads: {err}") from None
