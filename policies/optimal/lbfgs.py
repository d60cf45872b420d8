"""L-BFGS on B independent problems at once (NumPy), each with its own memory and line search."""

from __future__ import annotations

import numpy as np


class BatchedLBFGS:
    """L-BFGS on B independent problems at once, each with its own memory and line search.

    Ask/tell: :meth:`ask` gives every row's next trial point [B×n]; :meth:`tell` takes the objective
    [B] and gradient [B×n] there. A row accepts its trial when it satisfies the Armijo condition and
    then takes a new L-BFGS direction (two-loop recursion on its own last ``memory`` pairs); otherwise
    it backtracks with a safeguarded quadratic step. So every evaluation of the batch serves every
    row, whatever stage its search is at. The iterates stay in the box [−bound, bound] by projection,
    and a coordinate held at a bound (its descent would leave the box) drops out of the direction, so
    that the free ones still take full steps.

    Attributes:
        x, f, g: each row's best (accepted) point, objective and gradient.
        accepted: [B] accepted steps so far.
    """

    def __init__(self, x0: np.ndarray, f0: np.ndarray, g0: np.ndarray, memory: int = 8, bound: float = 1.0,
                 first_step: float = 0.05, max_step: float = 0.3) -> None:
        B, n = x0.shape
        self.x, self.f, self.g = x0.astype(float).copy(), f0.astype(float).copy(), g0.astype(float).copy()
        self.bound, self.first_step, self.max_step = float(bound), float(first_step), float(max_step)
        self.m = int(memory)
        self.S = np.zeros((B, self.m, n))
        self.Y = np.zeros_like(self.S)
        self.rho = np.zeros((B, self.m))
        self.count = np.zeros(B, dtype=np.int64)
        self.head = np.zeros(B, dtype=np.int64)
        self.accepted = np.zeros(B, dtype=np.int64)
        self.alpha = np.ones(B)
        self.d = self._direction(self.g)
        self.gtd = (self.g * self.d).sum(1)
        self._trial: np.ndarray | None = None

    def _direction(self, g: np.ndarray) -> np.ndarray:
        """−H g by the two-loop recursion over each row's stored pairs, capped at ``max_step``; zero in
        the coordinates held at a bound (of ``self.x``)."""
        rows = np.arange(g.shape[0])
        held = ((self.x >= self.bound) & (g < 0)) | ((self.x <= -self.bound) & (g > 0))
        g = np.where(held, 0.0, g)
        q = g.copy()
        alphas = []
        for j in range(self.m):  # newest to oldest
            slot = (self.head - 1 - j) % self.m
            valid = (j < self.count).astype(float)
            s, y = self.S[rows, slot], self.Y[rows, slot]
            a = valid * self.rho[rows, slot] * (s * q).sum(1)
            q = q - a[:, None] * y
            alphas.append((a, s, y, valid, slot))
        newest = (self.head - 1) % self.m
        s, y = self.S[rows, newest], self.Y[rows, newest]
        with np.errstate(divide="ignore", invalid="ignore"):
            gamma = np.where(self.count > 0, (s * y).sum(1) / np.maximum((y * y).sum(1), 1e-300),
                             self.first_step / np.maximum(np.abs(g).max(1), 1e-12))
        r = gamma[:, None] * q
        for a, s, y, valid, slot in reversed(alphas):  # oldest to newest
            b = valid * self.rho[rows, slot] * (y * r).sum(1)
            r = r + (a - b)[:, None] * s
        d = np.where(held, 0.0, -r)
        scale = np.minimum(self.max_step / np.maximum(np.abs(d).max(1), 1e-300), 1.0)
        return d * scale[:, None]

    def ask(self) -> np.ndarray:
        """Every row's trial point [B×n]."""
        self._trial = np.clip(self.x + self.alpha[:, None] * self.d, -self.bound, self.bound)
        return self._trial

    def tell(self, f: np.ndarray, g: np.ndarray) -> None:
        """Objective [B] and gradient [B×n] at the last :meth:`ask`."""
        x_t = self._trial
        finite = np.isfinite(f) & np.isfinite(g).all(1)
        with np.errstate(invalid="ignore"):
            ok = finite & (f <= self.f + 1e-4 * self.alpha * self.gtd)
        # accepted rows: store the pair, move, take a new direction
        s, y = x_t - self.x, np.where(finite[:, None], g, 0.0) - self.g
        sy = (s * y).sum(1)
        store = ok & (sy > 1e-12 * np.linalg.norm(s, axis=1) * np.linalg.norm(y, axis=1))
        rows = np.flatnonzero(store)
        slot = self.head[store]
        self.S[rows, slot], self.Y[rows, slot], self.rho[rows, slot] = s[store], y[store], 1.0 / sy[store]
        self.head = np.where(store, (self.head + 1) % self.m, self.head)
        self.count = np.where(store, np.minimum(self.count + 1, self.m), self.count)
        self.x = np.where(ok[:, None], x_t, self.x)
        self.f = np.where(ok, f, self.f)
        self.g = np.where(ok[:, None], g, self.g)
        self.accepted += ok
        d_new = self._direction(self.g)
        gtd_new = (self.g * d_new).sum(1)
        uphill = gtd_new >= 0  # a bad curvature pair: forget the memory, steepest descent
        if (ok & uphill).any():
            reset = ok & uphill
            self.count = np.where(reset, 0, self.count)
            d_new = np.where(reset[:, None], self._direction(self.g), d_new)
            gtd_new = (self.g * d_new).sum(1)
        self.d = np.where(ok[:, None], d_new, self.d)
        self.gtd = np.where(ok, gtd_new, self.gtd)
        # rejected rows: backtrack (quadratic interpolation, kept within [0.1, 0.5] of the step)
        f_safe = np.where(finite, f, self.f + 1.0)
        with np.errstate(invalid="ignore"):  # rows whose start diverged (f = +inf): the NaN is replaced below
            denom = 2.0 * (f_safe - self.f - self.alpha * self.gtd)
            quad = -self.gtd * self.alpha**2 / np.maximum(denom, 1e-300)
        shrunk = np.clip(quad, 0.1 * self.alpha, 0.5 * self.alpha)
        shrunk = np.where(finite, shrunk, 0.1 * self.alpha)
        self.alpha = np.where(ok, 1.0, shrunk)
