"""The act-phys exception tree.

Every error act-phys raises for bad input derives from :class:`ActPhysError`, so a
pipeline can catch one type. Messages name the file and line, the joint or the frame,
and say what was expected.

Implausible motion is never an error: checks return data. Raising is for input that
cannot be interpreted.
"""

from __future__ import annotations

from collections.abc import Mapping
from os import PathLike

__all__ = [
    "ActPhysError",
    "FormatError",
    "InputError",
    "MappingError",
    "ModelBuildError",
    "MotionError",
    "SkeletonError",
    "SolverError",
]


class ActPhysError(Exception):
    """Root of every error act-phys raises on purpose."""


class FormatError(ActPhysError):
    """A file could not be parsed: carries the path and, where known, the 1-based line."""

    def __init__(
        self,
        message: str,
        *,
        path: str | PathLike[str] | None = None,
        line: int | None = None,
    ) -> None:
        self.path = None if path is None else str(path)
        self.line = line
        self.reason = message
        where = ""
        if self.path is not None:
            where = self.path if line is None else f"{self.path}:{line}"
        elif line is not None:
            where = f"line {line}"
        super().__init__(f"{where}: {message}" if where else message)


class SkeletonError(ActPhysError):
    """A skeleton is malformed: cycle, forest, duplicate or empty names, bad offsets."""


class MotionError(ActPhysError):
    """Motion data do not fit their skeleton (shapes, non-finite values, bad fps)."""


class InputError(ActPhysError):
    """Arguments that do not fit together (frame counts, models, tracks, options)."""


class ModelBuildError(ActPhysError):
    """MuJoCo refused a model built from a skeleton; names the source joint if known."""

    def __init__(self, message: str, *, joint: str | None = None) -> None:
        self.joint = joint
        super().__init__(f"joint {joint!r}: {message}" if joint else message)


class MappingError(ActPhysError):
    """A retargeting map names bodies or joints that do not exist."""


class SolverError(ActPhysError):
    """An optimiser failed; carries its status and the last iterate's residuals."""

    def __init__(
        self,
        message: str,
        *,
        status: str = "",
        residuals: Mapping[str, float] | None = None,
    ) -> None:
        self.status = status
        self.residuals = dict(residuals or {})
        detail = ""
        if status:
            detail += f" (status: {status})"
        if self.residuals:
            detail += "; residuals: " + ", ".join(
                f"{k}={v:.3g}" for k, v in sorted(self.residuals.items())
            )
        super().__init__(message + detail)
