"""Exact zero-order-hold discretisation of the full model via the matrix exponential.

The wedge mode (~1.6 kHz) and the electrical pole (~3.9e3 rad/s) are far above a 1 kHz control
rate, so an explicit fixed-step scheme would need a tiny step; with the input held constant over
a period the exact solution is one matrix-vector product (docs/design.md section 3).
"""

from __future__ import annotations

import dataclasses
from collections import OrderedDict

import numpy as np
from ewb_plant.model import full_model
from ewb_plant.params import EWBParams

__all__ = ['DiscreteStep', 'zoh_discretize', 'ZohCache', 'warm_up']


def warm_up() -> None:
    """Import the matrix exponential now. scipy.linalg costs ~0.25 s to import; a node imports
    it lazily so that it is on the ROS graph that much sooner, and warms up before its run."""
    import scipy.linalg  # noqa: F401


@dataclasses.dataclass(frozen=True)
class DiscreteStep:
    """One exact ZOH step: ``x+ = Ad x + Bd u`` and ``int_0^dt x dt = Aint x + Bint u``."""

    Ad: np.ndarray
    Bd: np.ndarray
    Aint: np.ndarray
    Bint: np.ndarray


def zoh_discretize(A: np.ndarray, B: np.ndarray, dt: float) -> DiscreteStep:
    """Discretise ``x' = A x + B u`` exactly for a held input over ``dt`` seconds.

    Uses one exponential of the block matrix ``[[A, 0, B], [I, 0, 0], [0, 0, 0]]`` so that the
    state integral over the step (needed for the exact input energy ``int u i dt``) comes out
    of the same computation.
    """
    from scipy.linalg import expm
    if not dt > 0.0:
        raise ValueError(f'dt={dt!r}: must be > 0')
    n = A.shape[0]
    m = B.shape[1]
    M = np.zeros((2 * n + m, 2 * n + m))
    M[:n, :n] = A
    M[:n, 2 * n:] = B
    M[n:2 * n, :n] = np.eye(n)
    E = expm(M * dt)
    return DiscreteStep(Ad=E[:n, :n], Bd=E[:n, 2 * n:], Aint=E[n:2 * n, :n],
                        Bint=E[n:2 * n, 2 * n:])


class ZohCache:
    """LRU cache of discretised full models keyed by (mu, eta, dt).

    A constant pad friction costs one exponential for the whole run; a time-varying one costs
    one per step, which is still exact.
    """

    def __init__(self, params: EWBParams, maxsize: int = 64) -> None:
        self._params = params
        self._maxsize = maxsize
        self._entries: OrderedDict[tuple[float, float, float], DiscreteStep] = OrderedDict()

    def get(self, pad_mu: float, screw_efficiency: float, dt: float) -> DiscreteStep:
        key = (float(pad_mu), float(screw_efficiency), float(dt))
        step = self._entries.get(key)
        if step is None:
            model = full_model(self._params, pad_mu, screw_efficiency)
            step = zoh_discretize(model.A, model.B, dt)
            self._entries[key] = step
            if len(self._entries) > self._maxsize:
                self._entries.popitem(last=False)
        else:
            self._entries.move_to_end(key)
        return step
