"""The project's exceptions: one root, :class:`StessError`, so ``except st.StessError`` catches them all.

Each also derives from the built-in exception a caller would expect
(``ValueError`` for bad input, ``RuntimeError`` for a failed solve), so code
written against those keeps working.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

__all__ = ["config_context", "StessError", "InputError", "ConfigError", "CheckpointError", "SolverError",
           "SafetyViolation", "UnknownLinkError", "JointLimitError", "UrdfError"]


class StessError(Exception):
    """Root of every error stess_torch raises on purpose."""


class InputError(StessError, ValueError):
    """An argument the function cannot take (shape, range, name); the message names it and what was expected."""


class ConfigError(InputError):
    """A configuration that cannot be run; the message names the culprit (config key, link, obstacle)."""


class CheckpointError(InputError):
    """A run directory's file that cannot be read back (missing, from another config, damaged, unsafe)."""


class UrdfError(InputError):
    """A URDF file that cannot be read or parsed; the message names the file (and the element at fault)."""


class SafetyViolation(StessError, RuntimeError):
    """A safety level's rows could not be met (non-zero slack) in strict mode."""


class UnknownLinkError(InputError, KeyError):
    """A link name that is not in the robot's chain (an InputError, hence a ValueError, and a KeyError)."""

    def __str__(self) -> str:  # KeyError would print the message in quotes
        return str(self.args[0]) if self.args else ""


class JointLimitError(InputError):
    """q left the URDF joint limits by more than the simulator's tolerance."""


class SolverError(StessError, RuntimeError):
    """A level's QP did not reach an optimal solution.

    ``level`` is the 0-based level index (highest priority first),
    ``batch_index`` the batch element, ``status`` the solver's own status.
    """

    def __init__(self, level: int, batch_index: int, status: object, backend: str = "", detail: str = "") -> None:
        self.level = level
        self.batch_index = batch_index
        self.status = status
        self.backend = backend
        msg = f"{backend or 'cascade'}: level {level} (0-based), batch element {batch_index}: solver status {status}"
        super().__init__(msg + (f" ({detail})" if detail else ""))


@contextlib.contextmanager
def config_context(what: str) -> Iterator[None]:
    """Turn a ValueError/KeyError raised while building ``what`` into a ConfigError that says so."""
    try:
        yield
    except ConfigError:
        raise
    except (ValueError, KeyError) as e:
        raise ConfigError(f"{what}: {e}") from e
