"""corrmeas: rail corrugation from axle-box acceleration.

The Python API of a replay is :func:`replay` (:func:`corrmeas.offline.replay`)::

    import corrmeas
    r = corrmeas.replay("logs/tram-urban.mcap")
    r.summary.distance_m, r.findings_table()
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

__version__ = "0.1.0"

if TYPE_CHECKING:
    from corrmeas.offline import ReplayResult


def replay(run: Any, vehicle: Any = None, **options: Any) -> ReplayResult:
    """Replay a recorded run; see :func:`corrmeas.offline.replay` (imported on first use,
    so that ``import corrmeas`` stays light)."""
    from corrmeas.offline import replay as _replay

    return _replay(run, vehicle, **options)
