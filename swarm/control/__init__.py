"""The onboard controller of one UAV, pure numpy (no I/O).

- :mod:`~swarm.control.mpc`: the MPC QP in the increments Δu with slack (build, fill).
- :mod:`~swarm.control.observer`: the disturbance observer and its compensation.
- :mod:`~swarm.control.approach`: the approach law far from the reference.
- :mod:`~swarm.control.controller`: one control step (observer, QP, solve, input).
- :mod:`~swarm.control.kernels`: the compiled step kernels of the controller.
- :mod:`~swarm.control.formation`: the predecessor's delayed state as a follower's reference.
- :mod:`~swarm.control.pilot`: safe mode when the predecessor falls silent.
- :mod:`~swarm.control.command_hold`: what the plant flies when a command is missing.
"""
