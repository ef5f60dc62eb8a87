"""The plant model and its measures, pure numpy.

- :mod:`~swarm.model.unicycle`: the unicycle, its exact and Runge-Kutta steps, input limits.
- :mod:`~swarm.model.tracking`: the body-frame tracking error to the reference and its
  linearised discrete model (Ā, B̄).
- :mod:`~swarm.model.reference`: reference trajectories r(t) and the scenario's.
- :mod:`~swarm.model.disturbance`: input disturbances d(t).
- :mod:`~swarm.model.world`: the true states of every UAV, integrated with disturbances.
- :mod:`~swarm.model.metrics`: RMS errors, saturation, separation: a run's summary.
"""
