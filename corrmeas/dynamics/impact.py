"""Wheel/rail impact forces P1 and P2 at a dipped joint or weld (Esveld 1997, 3.3).

Symbols (Esveld's list, with the units and meanings used here):

=======  ================================================================
2α       total dip angle, rad (sum of the slopes on either side of the dip)
Q_st     static wheel load, N
m_u      vehicle unsprung mass per wheel, kg
m_t      effective track mass under one wheel, kg (Esveld's list says
         "rail mass per unit length"; in P2 it is an effective *lumped*
         mass, as in Jenkins et al. 1974)
m_e      effective track (rail) mass taking part in the P1 impact, kg
k_H      linearised Hertzian spring stiffness, N/m (eq. 2.41)
k_t      effective track stiffness under one wheel, N/m
c_t      effective track damping under one wheel, N·s/m
v        vehicle speed, m/s
=======  ================================================================

P1 (eq. 2.15), the high-frequency force (≈ 0.25–1 ms after the dip): the wheel
and the effective rail mass collide through the Hertz spring. With the closing
velocity 2α·v and the reduced mass μ = m_e/(1 + m_e/m_u) = m_u·m_e/(m_u + m_e)
the peak spring force of the two-mass oscillator is 2α·v·sqrt(k_H·μ)::

    P1 = Q_st + 2α·v·sqrt(k_H·m_e / (1 + m_e/m_u))

P2 (eq. 2.16), the lower-frequency force (≈ 5–10 ms): wheel and track mass move
together on the track spring. The printed formula is garbled; the form quoted
from Jenkins et al. (1974) and used here is::

    P2 = Q_st + 2α·v·sqrt(m_u/(m_u + m_t))·[1 − c_t·π / (4·sqrt(k_t·(m_u + m_t)))]·sqrt(k_t·m_u)

It is the peak spring force of a mass m_u + m_t on k_t, c_t given the common
velocity m_u·2α·v/(m_u + m_t) after the (plastic) impact, to first order in the
damping ratio; the tests check both against a direct integration.
"""

from __future__ import annotations

import math

from corrmeas.dynamics._validate import non_negative, positive


def p1_force(
    two_alpha_rad: float, v_ms: float, Q_st: float, m_u: float, m_e: float, k_H: float
) -> float:
    """P1 force in N (eq. 2.15)."""
    two_alpha = non_negative("2α", two_alpha_rad)
    v = non_negative("v", v_ms)
    q = non_negative("Q_st", Q_st)
    m_u, m_e, k_H = positive("m_u", m_u), positive("m_e", m_e), positive("k_H", k_H)
    return q + two_alpha * v * math.sqrt(k_H * m_e / (1.0 + m_e / m_u))


def p2_force(
    two_alpha_rad: float,
    v_ms: float,
    Q_st: float,
    m_u: float,
    m_t: float,
    k_t: float,
    c_t: float,
) -> float:
    """P2 force in N (eq. 2.16, in the form of Jenkins et al. 1974)."""
    two_alpha = non_negative("2α", two_alpha_rad)
    v = non_negative("v", v_ms)
    q = non_negative("Q_st", Q_st)
    m_u, m_t, k_t = positive("m_u", m_u), positive("m_t", m_t), positive("k_t", k_t)
    c_t = non_negative("c_t", c_t)
    damping = 1.0 - c_t * math.pi / (4.0 * math.sqrt(k_t * (m_u + m_t)))
    return q + two_alpha * v * math.sqrt(m_u / (m_u + m_t)) * damping * math.sqrt(k_t * m_u)
