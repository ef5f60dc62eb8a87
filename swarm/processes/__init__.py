"""The processes besides the agents and the plant, which only wire I/O to the layers below.

- :mod:`~swarm.processes.router`: ``swarm router``, a Zenoh router.
- :mod:`~swarm.processes.recorder`: ``swarm record``, the bus to MCAP (and Rerun).
- :mod:`~swarm.processes.launcher`: ``swarm up``, every process of a run as children.

The agents (``swarm.agents``) and the plant (``swarm.plant``) live in the repository's
top-level ``agents/`` and ``plant/`` folders.
"""
