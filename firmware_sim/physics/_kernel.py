"""Time-stepping kernel of the wheel–rail interaction (see ``interaction.py``).

``_run_py`` and the helpers it calls (``_harmonics``, ``_advance_modes``,
``_hertz_contact``, inlined into it) are written in the subset of Python that
numba compiles and are compiled when numba is installed; without numba, ``_run_np`` (the same
arithmetic, vectorised over the modes with numpy, about 4× slower than the
JIT) is used instead. All arrays are preallocated by the caller; ``eta``,
``beta_prev`` and ``state`` are updated in place (they are the caller's private
copies).
"""

from __future__ import annotations

import importlib.util
import math
from collections.abc import Callable
from functools import cache
from typing import Any

import numpy as np

HAVE_NUMBA = importlib.util.find_spec("numba") is not None
"""numba is optional (a JIT for the per-step loop); it is imported on first use."""


def _harmonics(
    s: float,
    ring_length: float,
    spacing: float,
    q_lo: int,
    ph: np.ndarray,
    u: np.ndarray,
) -> None:
    """Fill the Bloch-block phases ``ph`` and the bay harmonics ``u`` at ring position s."""
    two_pi = 2.0 * math.pi
    a_l = two_pi * s / ring_length
    z_l = complex(math.cos(a_l), math.sin(a_l))
    ph[0] = 1.0
    for b in range(1, ph.shape[0]):
        ph[b] = ph[b - 1] * z_l
    a_d = two_pi * s / spacing
    z_d = complex(math.cos(a_d), math.sin(a_d))
    z_dc = z_d.conjugate()
    u0 = complex(1.0, 0.0)
    for _ in range(-q_lo):
        u0 = u0 * z_dc
    u[0] = u0
    for iq in range(1, u.shape[0]):
        u[iq] = u[iq - 1] * z_d


def _advance_modes(
    ph: np.ndarray,
    u: np.ndarray,
    mode_block: np.ndarray,
    iq0: np.ndarray,
    iq1: np.ndarray,
    E: np.ndarray,
    G0: np.ndarray,
    G1: np.ndarray,
    out_coef: np.ndarray,
    in_coef: np.ndarray,
    eta: np.ndarray,
    beta_prev: np.ndarray,
    gb: np.ndarray,
    F: float,
) -> tuple[float, float]:
    """Step every mode over h with the known force F; return R and S of y_r = R + S·F⁺.

    ``eta`` gets the part of the step that does not depend on the new force,
    ``beta_prev`` the input coefficients at the new position and ``gb`` the
    new force's gain per mode.
    """
    R = 0.0
    S = 0.0
    for m in range(E.shape[0]):
        cg = complex(0.0, 0.0)
        cb = complex(0.0, 0.0)
        for iq in range(iq0[m], iq1[m]):
            cg += out_coef[m, iq] * u[iq]
            cb += in_coef[m, iq] * u[iq].conjugate()
        p = ph[mode_block[m]]
        g = p * cg
        be = p.conjugate() * cb
        ep = E[m] * eta[m] + G0[m] * beta_prev[m] * F
        eta[m] = ep
        beta_prev[m] = be
        gbm = G1[m] * be
        gb[m] = gbm
        R += (g * ep).real
        S += (g * gbm).real
    return R, S


def _hertz_contact(D: float, sc: float, C_H: float, dl: float) -> tuple[float, float, bool]:
    """Solve δ + sc·C_H·δ^(3/2) = D by Newton from the last δ; return (δ, F, contact open)."""
    if D > 0.0:
        a = sc * C_H
        x = dl if dl > 0.0 else D
        for _it in range(60):
            r = math.sqrt(x)
            step = (x + a * x * r - D) / (1.0 + 1.5 * a * r)
            x -= step
            if abs(step) <= 1e-13 * x:
                break
        return x, C_H * x * math.sqrt(x), False
    return D, 0.0, True


def _run_py(
    s_ring: np.ndarray,
    yg: np.ndarray,
    n_sub: int,
    ring_length: float,
    spacing: float,
    n_blocks: int,
    q_lo: int,
    mode_block: np.ndarray,
    iq0: np.ndarray,
    iq1: np.ndarray,
    E: np.ndarray,
    G0: np.ndarray,
    G1: np.ndarray,
    out_coef: np.ndarray,
    in_coef: np.ndarray,
    eta: np.ndarray,
    beta_prev: np.ndarray,
    state: np.ndarray,
    M_w: float,
    C_H: float,
    Q: float,
    h: float,
    acc: np.ndarray,
    yw_o: np.ndarray,
    f_o: np.ndarray,
    dl_o: np.ndarray,
    yr_o: np.ndarray,
    lost_o: np.ndarray,
) -> None:
    """Integrate ``n_sub`` steps per output sample and record each sample's state."""
    n_modes = E.shape[0]
    nq = out_coef.shape[1]
    ph = np.empty(n_blocks, dtype=np.complex128)
    u = np.empty(nq, dtype=np.complex128)
    gb = np.empty(n_modes, dtype=np.complex128)
    yw = state[0]
    vw = state[1]
    F = state[2]
    dl = state[3]
    c_w = h * h / (6.0 * M_w)
    n_out = acc.shape[0]
    k = 0
    for i in range(1, n_out):
        lost = False
        yr = 0.0
        for _j in range(n_sub):
            k += 1
            _harmonics(s_ring[k], ring_length, spacing, q_lo, ph, u)
            R, S = _advance_modes(
                ph, u, mode_block, iq0, iq1, E, G0, G1, out_coef, in_coef, eta, beta_prev, gb, F
            )
            yw_pred = yw + h * vw + 2.0 * c_w * F - 0.5 * h * h * Q / M_w
            D = yg[k] + R - yw_pred
            sc = c_w - S
            if sc < 0.0:
                sc = 0.0
            dl, Fn, opened = _hertz_contact(D, sc, C_H, dl)
            if opened:
                lost = True
            for m in range(n_modes):
                eta[m] += gb[m] * Fn
            yw = yw_pred + c_w * Fn
            vw = vw + 0.5 * h * (F + Fn) / M_w - h * Q / M_w
            yr = R + S * Fn
            F = Fn
        acc[i] = (F - Q) / M_w
        yw_o[i] = yw
        f_o[i] = F
        dl_o[i] = dl
        yr_o[i] = yr
        lost_o[i] = lost
    state[0] = yw
    state[1] = vw
    state[2] = F
    state[3] = dl


def _run_np(
    s_ring: np.ndarray,
    yg: np.ndarray,
    n_sub: int,
    ring_length: float,
    spacing: float,
    n_blocks: int,
    q_lo: int,
    mode_block: np.ndarray,
    iq0: np.ndarray,
    iq1: np.ndarray,
    E: np.ndarray,
    G0: np.ndarray,
    G1: np.ndarray,
    out_coef: np.ndarray,
    in_coef: np.ndarray,
    eta: np.ndarray,
    beta_prev: np.ndarray,
    state: np.ndarray,
    M_w: float,
    C_H: float,
    Q: float,
    h: float,
    acc: np.ndarray,
    yw_o: np.ndarray,
    f_o: np.ndarray,
    dl_o: np.ndarray,
    yr_o: np.ndarray,
    lost_o: np.ndarray,
) -> None:
    """Numpy version of :func:`_run_py` (same arguments, same results)."""
    nq = out_coef.shape[1]
    q = np.arange(q_lo, q_lo + nq)
    p_of_mode = mode_block.astype(float)
    in_conj = in_coef
    yw, vw, F, dl = (float(v) for v in state)
    c_w = h * h / (6.0 * M_w)
    k = 0
    for i in range(1, acc.shape[0]):
        lost = False
        yr = 0.0
        for _j in range(n_sub):
            k += 1
            s = s_ring[k]
            ph = np.exp(2j * math.pi * s / ring_length * p_of_mode)
            u = np.exp(2j * math.pi * s / spacing * q)
            g = ph * (out_coef @ u)
            be = np.conj(ph) * (in_conj @ np.conj(u))
            eta *= E
            eta += G0 * beta_prev * F
            beta_prev[:] = be
            gb = G1 * be
            R = float(np.dot(g, eta).real)
            S = float(np.dot(g, gb).real)
            yw_pred = yw + h * vw + 2.0 * c_w * F - 0.5 * h * h * Q / M_w
            D = float(yg[k]) + R - yw_pred
            sc = max(c_w - S, 0.0)
            if D > 0.0:
                a = sc * C_H
                x = dl if dl > 0.0 else D
                for _it in range(60):
                    r = math.sqrt(x)
                    step = (x + a * x * r - D) / (1.0 + 1.5 * a * r)
                    x -= step
                    if abs(step) <= 1e-13 * x:
                        break
                dl = x
                Fn = C_H * x * math.sqrt(x)
            else:
                dl = D
                Fn = 0.0
                lost = True
            eta += gb * Fn
            yw = yw_pred + c_w * Fn
            vw = vw + 0.5 * h * (F + Fn) / M_w - h * Q / M_w
            yr = R + S * Fn
            F = Fn
        acc[i] = (F - Q) / M_w
        yw_o[i] = yw
        f_o[i] = F
        dl_o[i] = dl
        yr_o[i] = yr
        lost_o[i] = lost
    state[:] = (yw, vw, F, dl)


_RUN_PY_HELPERS = ("_harmonics", "_advance_modes", "_hertz_contact")
"""The functions ``_run_py`` calls, by the global names it calls them by."""


@cache
def get_run() -> Callable[..., Any]:
    """The kernel: ``_run_py`` compiled by numba (cached on disk), else ``_run_np``.

    numba resolves ``_run_py``'s calls through the module's globals when it
    compiles, so its helpers are replaced there by their compiled versions
    first (they still run from Python).
    """
    if not HAVE_NUMBA:  # pragma: no cover
        return _run_np
    import numba

    module = globals()
    for name in _RUN_PY_HELPERS:  # inlined in numba's IR: the same code as written in place
        module[name] = numba.njit(cache=True, fastmath=False, nogil=True, inline="always")(
            module[name]
        )
    return numba.njit(cache=True, fastmath=False, nogil=True)(_run_py)
