"""Chainage: where on the line a point of the run is.

A run measures distance ``x`` along the rail from where it starts (the odometer's path
distance, always increasing). Chainage is the line's own coordinate: it starts at
``start_m`` where the run starts and runs with (``sign = +1``) or against (``-1``) the
travelled distance::

    chainage = start_m + sign·x          x = sign·(chainage − start_m)

This module is the one place the relation is written; the configuration's ``[run]``
table (:class:`corrmeas.config.Chainage`), the profile, the pipeline and the reports use
it. The simulator (``firmware_sim``) writes the relation out on its own, so that a
mistake here cannot cancel in the accuracy tests.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray


def chainage_at(x_m: ArrayLike, start_m: float, sign: int) -> NDArray[np.float64]:
    """Chainage [m] of run distance ``x_m`` [m]: ``start_m + sign·x_m``."""
    return start_m + sign * np.asarray(x_m, dtype=np.float64)


def distance_at(chainage_m: ArrayLike, start_m: float, sign: int) -> NDArray[np.float64]:
    """Run distance [m] of chainage ``chainage_m`` [m] (the inverse of :func:`chainage_at`)."""
    return sign * (np.asarray(chainage_m, dtype=np.float64) - start_m)
