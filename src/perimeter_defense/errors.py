"""The one exception type the package raises for bad user input.

The CLI turns it into a one-line message and exit code 2; library users can catch it
as a ``ValueError``.
"""

from __future__ import annotations

import numpy as np


class PerimeterDefenseError(ValueError):
    """A user-facing error: bad input, a malformed file, an unknown name."""


class MissingExtraError(PerimeterDefenseError):
    """A feature needs an optional dependency that is not installed (its extra named)."""

    def __init__(self, feature: str, module: str, extra: str) -> None:
        super().__init__(f'{feature} needs {module}: pip install -e ".[{extra}]"')
        self.module = module
        self.extra = extra


def check_finite(name: str, values: np.ndarray) -> None:
    """Raise if ``values`` holds NaN or an infinity, naming the first bad entry."""
    bad = ~np.isfinite(values)
    if bad.any():
        index = tuple(int(i) for i in np.argwhere(bad)[0])
        raise PerimeterDefenseError(f"{name} must be finite; entry {index} is {values[index]!r}")


def check_shape(name: str, values: np.ndarray, last: int) -> None:
    """Raise unless ``values`` has at least two dimensions and a last one of size ``last``."""
    if values.ndim < 2 or values.shape[-1] != last:
        raise PerimeterDefenseError(
            f"{name} must have shape (..., n, {last}); got {tuple(values.shape)}"
        )


def check_positive(name: str, value: float) -> None:
    """Raise unless ``value`` is a finite number greater than zero."""
    if not np.isfinite(value) or value <= 0:
        raise PerimeterDefenseError(f"{name} must be a positive finite number; got {value!r}")


def check_number(name: str, value: object, positive: bool = False) -> float:
    """``value`` as a float once it is a real number (not a bool), finite and at least zero
    (above zero with ``positive``); else raise naming it."""
    if (
        isinstance(value, bool)
        or not isinstance(value, int | float)
        or not np.isfinite(value)
        or value < 0
        or (positive and value == 0)
    ):
        kind = "positive" if positive else "non-negative"
        raise PerimeterDefenseError(f"{name} must be a {kind} finite number; got {value!r}")
    return float(value)
