"""The physical limit of a task: the least joint torque any control achieves, beyond the action space.

* :mod:`~policies.limit.model`: the free-floating 6-dof Lagrangian of the MJCF's robot in CasADi;
* :mod:`~policies.limit.ocp`: the multiple-shooting OCP (IPOPT); :mod:`~policies.limit.config` its options;
* :mod:`~policies.limit.replay`: torques replayed open loop through the env's ``torque`` action mode;
* :mod:`~policies.limit.cache`: the named problems (``tube``, ``exact``, ``tube@L``) and the JSON cache;
* :mod:`~policies.limit.build`: ``python -m policies.limit.build``, the cache of every scoreboard task;
* :mod:`~policies.limit.policy`: :class:`LimitPolicy`, the ``limit`` policy that replays the cache.

CasADi is needed to solve only (``model``, ``ocp``; the ``limit`` extra): ``import policies.limit`` and the
``limit`` policy replaying the shipped cache do not import it.
"""
