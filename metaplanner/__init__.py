"""metaplanner: race different sampling-based planners, learn which is fast, serve paths."""

__version__ = "0.1.0"
