"""The simulated arm: the pybullet KUKA iiwa, its compliant controller and the closed loop.

The lowest layer (numpy and pybullet only, no other dsbench module): :mod:`dsbench.sim.arm` (the
model in a DIRECT client, 1 ms physics), :mod:`dsbench.sim.controller` (inertia-shaped joint
impedance with gravity compensation, the task-to-joint mapping), :mod:`dsbench.sim.loop` (the
5 ms loop and its statuses), :mod:`dsbench.sim.ik` (start configurations). The robot data sets
(:mod:`dsbench.data.robot`) are recorded with it and the closed-loop scenarios
(:mod:`dsbench.scoring.closed_loop`, the runner's `robot` task) run on it.
"""
