"""swarm: placeholder front, replaced by the public API."""

__version__ = "0.2.0"
