"""Independent physics tier of the simulator.

A non-linear Hertz wheel (eq. 2.40) rolling over sampled rail geometry on a
discretely supported track (Fig. 17c, section 3.4.5): the time-domain model the
measuring side's continuous, linear H_ÿ (eq. 2.53) is validated against.
See :mod:`firmware_sim.physics.track` (the ring of sleeper bays and its Bloch
modes) and :mod:`firmware_sim.physics.interaction` (the integrator).

numba, when installed, compiles the time-stepping loop on first use; without it
a numpy loop gives the same results several times slower.
"""

from firmware_sim.physics.interaction import (
    InteractionResult,
    rail_contact_frequency_hz,
    rail_contact_mass,
    simulate,
    step_map_spectral_radius,
)
from firmware_sim.physics.track import (
    DiscreteTrack,
    discrete_receptance,
    modal_receptance,
)

__all__ = [
    "DiscreteTrack",
    "InteractionResult",
    "discrete_receptance",
    "modal_receptance",
    "rail_contact_frequency_hz",
    "rail_contact_mass",
    "simulate",
    "step_map_spectral_radius",
]
