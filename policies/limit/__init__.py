"""The physical limit of a task: the least joint torque any control achieves, beyond the action space.

* :mod:`~policies.limit.model`: the free-floating 6-dof Lagrangian of the MJCF's robot in CasADi;
* :mod:`~policies.limit.ocp`: the multiple-shooting OCP (IPOPT), its options :class:`LimitConfig`;
* :mod:`~policies.limit.replay`: torques replayed open loop in the env's MuJoCo model, by the env's rules.

CasADi is needed by ``model`` and ``ocp`` only (the ``limit`` extra); ``import policies.limit`` alone does
not import it.
"""
