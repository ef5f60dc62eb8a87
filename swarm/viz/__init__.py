"""Viewing: the only subpackage that imports rerun or matplotlib.

- :mod:`~swarm.viz.view`: the Rerun blueprint, logging a recording, the live view.
- :mod:`~swarm.viz.replay`: ``swarm replay``.
- :mod:`~swarm.viz.report`: ``swarm report``, the paper's figures and a metrics table.
"""
