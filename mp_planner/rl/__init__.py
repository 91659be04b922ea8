"""A learned planner beside the MPC: PPO trained with TorchRL on the same scenarios.

:mod:`~mp_planner.rl.features` (the observation vector), :mod:`~mp_planner.rl.env` (action,
reward, the gymnasium wrapper), :mod:`~mp_planner.rl.agent` (networks, checkpoint),
:mod:`~mp_planner.rl.train` (the PPO loop) and :mod:`~mp_planner.rl.cli`
(``python -m mp_planner.rl train``); the ``rl-ppo`` policy drives a checkpoint
(:mod:`policies.rl`).
"""
