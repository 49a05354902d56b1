"""shelfpick: a simulated humanoid that picks a named item out of a narrow shelf bin."""

__version__ = "0.1.0"
