"""Pad-friction estimators: map the adapted q-hat to K_D-hat and mu-hat (eq 52-62).

The adaptive SMC integrates ``dq_hat/dt = -eps s theta_M`` (eq 50). Both estimators here are
algebraic maps of that single adaptive state, so integrating eq 62 alongside q-hat is not
needed: with ``q_hat(0) = q(mu_0)`` the Taylor map below *is* the integral of eq 60-62.

* :class:`TaylorMuEstimator`: the paper's first-order Taylor form (eq 56-62) about mu_0.
* :class:`ExactMuEstimator`: inverts eq 52-54 exactly (no linearisation error; not in the paper).
"""

from __future__ import annotations

import math

from ewb_plant.model import clamp_force_for_motor_angle, k_drive, reduced_coefficients
from ewb_plant.params import EWBParams

#: Estimator names: the paper's first-order Taylor form, or exact inversion of eq 52-54.
ESTIMATORS = ('taylor', 'exact')

__all__ = ['ESTIMATORS', 'MuEstimator', 'TaylorMuEstimator', 'ExactMuEstimator',
           'make_estimator']


class MuEstimator:
    """Common part: the design-point quantities and the encoder-only force estimates."""

    name = 'base'

    def __init__(self, params: EWBParams, pad_mu_origin: float | None = None) -> None:
        self.params = params
        self.pad_mu_origin = params.pad_mu_nominal if pad_mu_origin is None else pad_mu_origin
        coeffs = reduced_coefficients(params, self.pad_mu_origin)
        self.ell = coeffs.ell                      # controller's eta (eq 52)
        self.k_drive_origin = coeffs.k_drive       # K_D(mu_0)
        self.q_origin = coeffs.q                   # q(mu_0), the adaptation's start value
        self._kc_tan = params.caliper_stiffness_N_m * params.tan_alpha
        self._ka = params.axial_stiffness_N_m

    def k_drive_from_q(self, q_hat: float) -> float:
        raise NotImplementedError

    def q_from_mu(self, pad_mu: float) -> float:
        """Inverse map, used to turn the configured [mu_min, mu_max] into bounds on q-hat."""
        raise NotImplementedError

    def mu_from_q(self, q_hat: float) -> float:
        """mu-hat from eq 53: ``mu = tan(alpha) - K_D / (K_C tan(alpha))``."""
        return self.params.tan_alpha - self.k_drive_from_q(q_hat) / self._kc_tan

    def clamp_force_estimate(self, q_hat: float, motor_angle_rad: float) -> float:
        """Encoder-only clamp force ``F_N-hat`` from eq 35 and eq 5 with K_D-hat, in N."""
        return clamp_force_for_motor_angle(self.params, self.k_drive_from_q(q_hat),
                                           motor_angle_rad)


class TaylorMuEstimator(MuEstimator):
    """First-order Taylor form about mu_0 (eq 56-62)."""

    name = 'taylor'

    def __init__(self, params: EWBParams, pad_mu_origin: float | None = None) -> None:
        super().__init__(params, pad_mu_origin)
        kd0, ka = self.k_drive_origin, self._ka
        self._f0 = kd0 * ka / (kd0 + ka)                 # f(K_D(mu_0)), eq 54
        self._df0 = ka ** 2 / (kd0 + ka) ** 2            # df/dK_D at mu_0, eq 57

    def k_drive_from_q(self, q_hat: float) -> float:
        # eq 58 solved for K_D-hat; its time derivative is eq 60.
        return self.k_drive_origin + (q_hat / self.ell - self._f0) / self._df0

    def q_from_mu(self, pad_mu: float) -> float:
        kd = k_drive(self.params, pad_mu)
        return self.ell * (self._f0 + self._df0 * (kd - self.k_drive_origin))


class ExactMuEstimator(MuEstimator):
    """Exact inversion of ``q = ell K_D K_A / (K_D + K_A)`` (eq 52-54)."""

    name = 'exact'

    def k_drive_from_q(self, q_hat: float) -> float:
        y = q_hat / self.ell
        ka = self._ka
        # f(K) = K K_A / (K + K_A) is monotone with f -> K_A as K -> inf; q-hat is kept below that
        # by the projection in the adaptive law, so the division cannot vanish.
        if y >= ka:
            return math.inf
        return y * ka / (ka - y)

    def q_from_mu(self, pad_mu: float) -> float:
        kd = k_drive(self.params, pad_mu)
        return self.ell * kd * self._ka / (kd + self._ka)


def make_estimator(name: str, params: EWBParams) -> MuEstimator:
    """Estimator by name: ``taylor`` (the paper's) or ``exact``."""
    if name == 'taylor':
        return TaylorMuEstimator(params)
    if name == 'exact':
        return ExactMuEstimator(params)
    raise ValueError(f'estimator={name!r}: expected one of {", ".join(ESTIMATORS)}')
