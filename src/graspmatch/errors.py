"""One exception root for graspmatch, with specific subclasses.

Every error a user can cause (a bad file, a bad option, an object out of scale) is raised as a
subclass of :class:`GraspmatchError` with a message that names the file or value and says what to
do.  The command line catches :class:`GraspmatchError` and prints the message, never a traceback.
"""

from __future__ import annotations


class GraspmatchError(Exception):
    """Root of every error raised on purpose by graspmatch."""


class InputFileError(GraspmatchError):
    """A file given by the user cannot be read or does not hold what it should."""

    def __init__(self, path: object, problem: str) -> None:
        self.path = str(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}")


class MeshError(InputFileError):
    """A mesh file is unreadable, empty, non-finite, out of hand scale or not closed."""


class GraspFileError(InputFileError):
    """A grasp JSON file does not validate."""


class TaskError(InputFileError):
    """A task file (JSON list of wrenches) does not validate."""


class DatabaseError(GraspmatchError):
    """A grasp database folder is missing, inconsistent or corrupt."""


class OptionError(GraspmatchError, ValueError):
    """An option has a value outside its valid choices."""


class NoGraspError(GraspmatchError):
    """The pipeline removed every candidate; the message says which stage and how many.

    ``candidates`` holds the per-pose stage counts (the same dicts as ``grasps.json``'s
    ``candidates``) when the pipeline raised it.
    """

    def __init__(self, message: str, candidates: list | None = None) -> None:
        super().__init__(message)
        self.candidates = list(candidates or [])


class SimulationError(GraspmatchError):
    """A physics simulation cannot be set up or run (no volume, no decomposition, divergence)."""
