"""Pad-friction estimators: map the adapted q-hat to K_D-hat and mu-hat (eq 52-62).

The adaptive SMC integrates ``dq_hat/dt = -eps s theta_M`` (eq 50). Both estimators here are
algebraic maps of that single adaptive state, so integrating eq 62 alongside q-hat is not
needed: with ``q_hat(0) = q(mu_0)`` the Taylor map below *is* the integral of eq 60-62.

* :class:`TaylorMuEstimator`: the paper's first-order Taylor form (eq 56-62) about mu_0.
* :class:`ExactMuEstimator`: inverts eq 52-54 exactly (no linearisation error; not in the paper).

Array-native (:mod:`ewb_controller.base`): built from one ``EWBParams`` every map takes and
returns floats; built from a sequence of N it takes and returns ndarrays of shape (N,), each
scenario with its own design values.
"""

from __future__ import annotations

import math
from typing import Any, Sequence

from ewb_controller.base import ops_for, per_scenario
from ewb_plant.model import reduced_coefficients
from ewb_plant.params import EWBParams

#: Estimator names: the paper's first-order Taylor form, or exact inversion of eq 52-54.
ESTIMATORS = ('taylor', 'exact')
_TWO_PI = 2.0 * math.pi

__all__ = ['ESTIMATORS', 'MuEstimator', 'TaylorMuEstimator', 'ExactMuEstimator',
           'make_estimator']


class MuEstimator:
    """Common part: the design-point quantities and the encoder-only force estimates.

    Parameters
    ----------
    params : EWBParams or sequence of EWBParams
        Design parameters (one run, or one set per scenario).
    pad_mu_origin : float, optional
        mu_0, the expansion origin; default each design's ``pad_mu_nominal``.
    """

    name = 'base'

    def __init__(self, params: EWBParams | Sequence[EWBParams],
                 pad_mu_origin: float | None = None) -> None:
        self.params = params
        self._ops = ops_for(params)

        def design(p: EWBParams) -> tuple[float, ...]:
            mu0 = p.pad_mu_nominal if pad_mu_origin is None else pad_mu_origin
            c = reduced_coefficients(p, mu0)
            t = p.tan_alpha
            kc_tan = p.caliper_stiffness_N_m * t
            return (mu0, c.ell, c.k_drive, c.q, kc_tan, p.axial_stiffness_N_m, t,
                    p.screw_lead_m * p.caliper_stiffness_N_m * t, p.screw_lead_m,
                    kc_tan * p.axial_stiffness_N_m)
        (self.pad_mu_origin, self.ell, self.k_drive_origin, self.q_origin, self._kc_tan,
         self._ka, self._tan, self._lead_kc_tan, self._lead,
         self._kc_ka) = per_scenario(params, design)
        # ell is the controller's eta (eq 52); k_drive_origin K_D(mu_0); q_origin q(mu_0), the
        # adaptation's start value.

    def k_drive_from_q(self, q_hat: Any) -> Any:
        raise NotImplementedError

    def q_from_mu(self, pad_mu: Any) -> Any:
        """Inverse map, used to turn the configured [mu_min, mu_max] into bounds on q-hat."""
        raise NotImplementedError

    def k_drive(self, pad_mu: Any) -> Any:
        """``K_D = K_C tan(alpha) (tan(alpha) - mu)`` of the design (eq 32), N/m."""
        return self._kc_tan * (self._tan - pad_mu)

    def mu_from_q(self, q_hat: Any) -> Any:
        """mu-hat from eq 53: ``mu = tan(alpha) - K_D / (K_C tan(alpha))``."""
        return self.mu_from_k_drive(self.k_drive_from_q(q_hat))

    def mu_from_k_drive(self, k_drive_N_m: Any) -> Any:
        """eq 53 for a K_D-hat already at hand."""
        return self._tan - k_drive_N_m / self._kc_tan

    def motor_angle_for_force(self, k_drive_N_m: Any, clamp_force_N: Any) -> Any:
        """Motor angle set-point ``theta_Md`` in rad for a clamp force in N (eq 41)."""
        return (clamp_force_N * (k_drive_N_m + self._ka) / self._ka * 2.0 * math.pi
                / self._lead_kc_tan)

    def motor_angle_per_newton(self, k_drive_N_m: Any) -> Any:
        """:meth:`motor_angle_for_force` at 1 N, rad/N: the same numbers in two operations
        fewer (a product by 1 and the doubling of 2 pi are exact)."""
        return (k_drive_N_m + self._ka) / self._ka * _TWO_PI / self._lead_kc_tan

    def clamp_force_for_angle(self, k_drive_N_m: Any, motor_angle_rad: Any) -> Any:
        """``F_N = K_C tan(alpha) K_A/(K_D+K_A) L/(2 pi) theta`` in N (eq 5, 35)."""
        return (self._kc_ka / (k_drive_N_m + self._ka) * self._lead / _TWO_PI
                * motor_angle_rad)

    def clamp_force_estimate(self, q_hat: Any, motor_angle_rad: Any) -> Any:
        """Encoder-only clamp force ``F_N-hat`` from eq 35 and eq 5 with K_D-hat, in N."""
        return self.clamp_force_for_angle(self.k_drive_from_q(q_hat), motor_angle_rad)


class TaylorMuEstimator(MuEstimator):
    """First-order Taylor form about mu_0 (eq 56-62)."""

    name = 'taylor'

    def __init__(self, params: EWBParams | Sequence[EWBParams],
                 pad_mu_origin: float | None = None) -> None:
        super().__init__(params, pad_mu_origin)

        def design(p: EWBParams) -> tuple[float, float]:
            # Each design's constants in float arithmetic, one run's and a batch's alike.
            mu0 = p.pad_mu_nominal if pad_mu_origin is None else pad_mu_origin
            kd0, ka = reduced_coefficients(p, mu0).k_drive, p.axial_stiffness_N_m
            return (kd0 * ka / (kd0 + ka),               # f(K_D(mu_0)), eq 54
                    ka ** 2 / (kd0 + ka) ** 2)           # df/dK_D at mu_0, eq 57
        self._f0, self._df0 = per_scenario(params, design)

    def k_drive_from_q(self, q_hat: Any) -> Any:
        # eq 58 solved for K_D-hat; its time derivative is eq 60.
        return self.k_drive_origin + (q_hat / self.ell - self._f0) / self._df0

    def q_from_mu(self, pad_mu: Any) -> Any:
        kd = self.k_drive(pad_mu)
        return self.ell * (self._f0 + self._df0 * (kd - self.k_drive_origin))


class ExactMuEstimator(MuEstimator):
    """Exact inversion of ``q = ell K_D K_A / (K_D + K_A)`` (eq 52-54)."""

    name = 'exact'

    def k_drive_from_q(self, q_hat: Any) -> Any:
        y = q_hat / self.ell
        ka = self._ka
        # f(K) = K K_A / (K + K_A) is monotone with f -> K_A as K -> inf; q-hat is kept below
        # that by the projection in the adaptive law. Past it K_D-hat is infinite (the
        # denominator replaced there, so that nothing divides by zero).
        beyond = y >= ka
        m = self._ops
        return m.where(beyond, m.inf, y * ka / m.where(beyond, 1.0, ka - y))

    def q_from_mu(self, pad_mu: Any) -> Any:
        kd = self.k_drive(pad_mu)
        return self.ell * kd * self._ka / (kd + self._ka)


def make_estimator(name: str, params: EWBParams | Sequence[EWBParams]) -> MuEstimator:
    """Estimator by name: ``taylor`` (the paper's) or ``exact``."""
    if name == 'taylor':
        return TaylorMuEstimator(params)
    if name == 'exact':
        return ExactMuEstimator(params)
    raise ValueError(f'estimator={name!r}: expected one of {", ".join(ESTIMATORS)}')
