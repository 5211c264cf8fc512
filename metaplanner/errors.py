"""Errors for user mistakes: they name the file, the key and what is wrong, so the CLI can
print one line instead of a traceback."""

from __future__ import annotations


class MetaplannerError(Exception):
    """Base for every error that a user (not a programmer) can cause."""


class ModelError(MetaplannerError):
    """A robot, scene or scenario description is malformed."""

    def __init__(self, source: str, key: str, problem: str) -> None:
        self.source, self.key, self.problem = source, key, problem
        super().__init__(f"{source}: {key}: {problem}")


class ParamError(MetaplannerError):
    """An arm parameter is unknown or out of its declared range."""


class UnknownArmError(MetaplannerError):
    """No arm has that name."""
