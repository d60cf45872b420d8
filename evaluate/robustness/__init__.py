"""``python -m evaluate.robustness``: every policy under model error, a payload at the hand, from one command.

    python -m evaluate.robustness                     # the README's board: about an hour on 2 cores
    python -m evaluate.robustness --seeds 1000-1004 --payloads 0,100 --policies pinv,mpc --out /tmp/rb

MuJoCo carries a point mass at the hand (``payload_mass``: 0, 25, 50, 100 and 200 kg) on the
evaluation tasks 1000–1099, and the computed-torque controller's model of the robot is

* ``exact``: the plant's, the payload known;
* ``nominal``: the MJCF's robot, the payload unknown;
* ``estimated``: the MJCF's robot with the payload estimated on-line (``envs.estimator``), from
  velocities measured with ``--velocity-noise`` relative noise.

Every policy runs under each: ``pinv``, ``dme``, ``rns``, ``ppo`` and ``mpc`` (which plans on the
twin of the controller's model, so with the estimate), ``optimal`` (the shipped cache's optimum of
the unloaded robot, the plan that goes stale) and ``optimal-plant``, the optimum solved for the true
plant at each payload (the solver on the twin whose chain carries the payload, replayed in MuJoCo
with it), cached in ``OUT/optimal_plant_cache.json`` and solved here where missing (at 0 kg it is
the shipped cache's). At 0 kg the nominal model is the plant's, bit for bit, so the exact model's
episodes stand for it. Torques are MuJoCo's, on successful episodes only.

Then the estimator's error over time: ``pinv`` episodes with ``controller_model="estimated"`` at
each payload above 0, without noise and with ``--velocity-noise``.

Writes to ``--out`` ``board.json`` (the table, the comparisons, the estimator's errors and every
episode), ``board.csv`` (one line per episode), ``board.txt`` (what it prints), ``robustness.png``
(torque and success against payload, a column per controller model) and ``estimator.png`` (the
estimate's error against time); ``run_metadata.json`` (timings, not committed).
``--aggregate-only`` rewrites all but the last from ``board.json``, running nothing.

One module a job: :mod:`.settings` (the board's envs and policies), :mod:`.run` (solving the plant's
optima, the estimator's traces, the episodes), :mod:`.aggregate` (the table and comparisons),
:mod:`.text` (the printed board), :mod:`.plots` (the figures), :mod:`.cli` (the command line, the files).
"""

from evaluate.robustness.cli import main

__all__ = ["main"]
