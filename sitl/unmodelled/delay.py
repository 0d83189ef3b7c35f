"""A fractional delay line for effects sampled at a fixed step: what a latency of any length
(not only whole samples) does to a sampled signal."""

from __future__ import annotations

import math
from collections import deque

import numpy as np


class FractionalDelay:
    """Delays a sampled vector signal by ``delay`` samples, any non-negative real number.

    With ``delay = k + f`` (k whole, 0 ≤ f < 1) the output is the linear interpolation
    ``(1 − f) x[n − k] + f x[n − k − 1]`` between the two samples around the delayed instant:
    a first-order Lagrange fractional-delay filter. Before the line has filled, the first
    sample stands for the past (the signal was steady before the record began).
    """

    def __init__(self, delay: float):
        if not (delay >= 0.0 and math.isfinite(delay)):
            raise ValueError(f"delay must be a finite number of samples ≥ 0, got {delay}")
        self.whole = math.floor(delay)
        self.frac = float(delay - self.whole)
        self._line: deque[np.ndarray] = deque(maxlen=self.whole + 2)

    @property
    def delay(self) -> float:
        """The delay this line applies, in samples."""
        return self.whole + self.frac

    @property
    def empty(self) -> bool:
        return not self._line

    def prime(self, x) -> None:
        """Fill the line with ``x``: the signal's value before the first sample."""
        self._line.extend([np.array(x, dtype=float)] * (self.whole + 2))

    def __call__(self, x) -> np.ndarray:
        x = np.array(x, dtype=float)
        if not self._line:
            self.prime(x)
        self._line.append(x)
        # _line[-1] is x[n], _line[-1 - k] is x[n − k]
        newer = self._line[-1 - self.whole]
        if self.frac == 0.0:
            return newer.copy()
        older = self._line[-2 - self.whole]
        return (1.0 - self.frac) * newer + self.frac * older
