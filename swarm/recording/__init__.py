"""MCAP recordings: writing, reading, recovering, and runs as arrays.

- :mod:`~swarm.recording.writer`: :class:`~swarm.recording.writer.McapRecorder`, the one writer.
- :mod:`~swarm.recording.foxglove`: Foxglove pose messages beside the swarm's own.
- :mod:`~swarm.recording.reader`: messages and metadata of a file, finalised or truncated.
- :mod:`~swarm.recording.recover`: ``swarm recover``.
- :mod:`~swarm.recording.outputs`: ``swarm sim``'s ``.npz`` and ``.mcap``.
- :mod:`~swarm.recording.arrays`: any recording as per-tick arrays, and its summary.
"""
