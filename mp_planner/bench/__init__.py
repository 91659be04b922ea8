"""Benchmarks: ``python -m mp_planner.bench [--quick] [--json OUT] [--data DIR --cvae CKPT]``.

Every speed and scale claim of the product, measured in one run on the machine at hand
(medians; ratios side by side in the same run):

- ``env`` (:mod:`.sim`): ms per step of :class:`envs.DrivingEnv` against the bare highway-env
  env of the same config, stepped in lockstep on the same seeds and actions, per scenario;
- ``policy`` (:mod:`.sim`): a whole ego policy step (observe + predict + plan; default
  ``mpc-multipath``) with its predict and plan parts, against the bare highway-env step of the
  same traffic, per scenario;
- ``raster`` (:mod:`.prediction`): ms to rasterize a highway scene with 10 and 20 agents;
- ``prediction`` (:mod:`.prediction`): one MultiPath forward pass per scene (all agents) with
  1, 5, 10, 20, 40 agents, and how the cost scales;
- ``sampling`` (:mod:`.prediction`): how many CVAE samples reach MultiPath's minADE at K = 16
  on the same test samples (needs ``--data`` and ``--cvae``);
- ``planner`` (:mod:`.planner`): the whole of ``plan`` and the QP solve alone (median, p99)
  per scenario for each solver path (PIQP, the default, and OSQP warm-started, both updated in
  place) on the same problems, with failed solves and their agreement;
- ``collector`` (:mod:`.sim`): TorchRL ``Collector`` frames/s with 1 worker against
  ``MultiSyncCollector`` with 2;
- ``rollouts`` (:mod:`.rollouts`): episodes per second of the same seeded episodes in one
  process, on 2 local workers and as Ray tasks on a local 2-CPU head;
- ``training`` (:mod:`.training`): training steps in process, and with ``--data`` one
  process against ``torchrun`` with two;
- ``width`` (:mod:`.training`): the shipped config at ResNet width 16 and 32 (untrained):
  parameters, training agent samples/s and closed-loop predict ms for 20 agents in range;
- ``memory`` (:mod:`.memory`): peak resident memory of a 100-episode rollout and (with
  ``--data``) of one training epoch, each a child process;
- ``soak`` (:mod:`.soak`): resident memory over 500 short episodes in one process (growth from
  after the first episode to the end; target <= 50 MB). For a clean figure run it alone:
  ``--only soak``.
"""

from mp_planner.bench.cli import main

__all__ = ["main"]
