"""Tyre-road friction against longitudinal slip: Burckhardt's model and Pacejka's magic formula.

Burckhardt (coefficients as tabled in Kiencke & Nielsen, *Automotive Control Systems*)::

    mu(s, v) = [c1 (1 - exp(-c2 s)) - c3 s] exp(-c4 v)

with s the braking slip in [0, 1] and the optional speed term ``exp(-c4 v)`` (v the vehicle
speed, m/s; c4 = 0 switches it off). Its peak is at ``s* = ln(c1 c2 / c3) / c2`` where c3 > 0
(ice has c3 = 0: the curve rises to s = 1).

Pacejka's magic formula, longitudinal::

    mu(s) = D sin(C arctan(B s - E (B s - arctan(B s))))

peaks at ``D`` where ``C arctan(phi) = pi / 2`` (C > 1).

Both are odd in s (a driven, spinning wheel pulls the other way) so that a wheel turning
faster than the road never brakes.
"""

from __future__ import annotations

import dataclasses
import math

from scipy.optimize import brentq

__all__ = ['Burckhardt', 'MagicFormula', 'TyreCurve', 'BURCKHARDT', 'MAGIC_FORMULA', 'SURFACES',
           'TYRE_MODELS', 'tyre_curve', 'SPEED_TERM_RANGE_S_M']

#: Burckhardt's coefficients (c1, c2, c3) per surface.
BURCKHARDT = {
    'dry_asphalt': (1.2801, 23.99, 0.52),
    'wet_asphalt': (0.857, 33.822, 0.347),
    'dry_concrete': (1.1973, 25.168, 0.5373),
    'dry_cobblestone': (1.3713, 6.4565, 0.6691),
    'wet_cobblestone': (0.400, 33.71, 0.12),
    'snow': (0.1946, 94.129, 0.0646),
    'ice': (0.05, 306.39, 0.0),
}
#: The magic formula's (B, C, D, E) as the common tables give them (dry, wet, snow, ice).
MAGIC_FORMULA = {
    'dry_asphalt': (10.0, 1.9, 1.0, 0.97),
    'wet_asphalt': (12.0, 2.3, 0.82, 1.0),
    'snow': (5.0, 2.0, 0.3, 1.0),
    'ice': (4.0, 2.0, 0.1, 1.0),
}
SURFACES = tuple(BURCKHARDT)
TYRE_MODELS = ('burckhardt', 'pacejka')
#: The published range of the speed term's c4, s/m.
SPEED_TERM_RANGE_S_M = (0.02, 0.04)


class TyreCurve:
    """mu(s, v) of one surface. Subclasses give :meth:`_curve` and :meth:`_peak_slip`."""

    speed_term_s_m: float = 0.0

    def _curve(self, s: float) -> tuple[float, float]:
        raise NotImplementedError

    def _peak_slip(self) -> float:
        raise NotImplementedError

    def mu_and_slope(self, slip: float, speed_m_s: float) -> tuple[float, float]:
        """(mu, d mu / d s) at ``slip`` in [-1, 1] and the vehicle speed ``speed_m_s``."""
        mu, slope = self._curve(abs(slip))
        if self.speed_term_s_m:
            factor = math.exp(-self.speed_term_s_m * speed_m_s)
            mu, slope = mu * factor, slope * factor
        return (mu if slip >= 0.0 else -mu), slope

    def mu(self, slip: float, speed_m_s: float = 0.0) -> float:
        return self.mu_and_slope(slip, speed_m_s)[0]

    @property
    def peak_slip(self) -> float:
        """s* in (0, 1]: where mu(s) is highest (1 if the curve rises all the way)."""
        return self._peak_slip()

    def peak_mu(self, speed_m_s: float = 0.0) -> float:
        """mu(s*, v): what a tyre held at its peak slip transmits."""
        return self.mu(self.peak_slip, speed_m_s)

    def locked_mu(self, speed_m_s: float = 0.0) -> float:
        """mu(1, v): the locked wheel's friction."""
        return self.mu(1.0, speed_m_s)


@dataclasses.dataclass(frozen=True)
class Burckhardt(TyreCurve):
    """``mu = [c1 (1 - exp(-c2 s)) - c3 s] exp(-c4 v)`` (module docstring)."""

    c1: float
    c2: float
    c3: float
    speed_term_s_m: float = 0.0     #: c4, s/m

    def _curve(self, s: float) -> tuple[float, float]:
        e = math.exp(-self.c2 * s)
        return self.c1 * (1.0 - e) - self.c3 * s, self.c1 * self.c2 * e - self.c3

    def mu_and_slope(self, slip: float, speed_m_s: float) -> tuple[float, float]:
        # The hot path of the vehicle model: the base class's, without its calls.
        s = slip if slip >= 0.0 else -slip
        e = math.exp(-self.c2 * s)
        mu = self.c1 * (1.0 - e) - self.c3 * s
        slope = self.c1 * self.c2 * e - self.c3
        if self.speed_term_s_m:
            factor = math.exp(-self.speed_term_s_m * speed_m_s)
            mu, slope = mu * factor, slope * factor
        return (mu if slip >= 0.0 else -mu), slope

    def _peak_slip(self) -> float:
        if self.c3 <= 0.0:
            return 1.0
        return min(1.0, math.log(self.c1 * self.c2 / self.c3) / self.c2)


@dataclasses.dataclass(frozen=True)
class MagicFormula(TyreCurve):
    """``mu = D sin(C arctan(B s - E (B s - arctan(B s))))`` (module docstring)."""

    B: float
    C: float
    D: float
    E: float
    speed_term_s_m: float = 0.0

    def _phi(self, s: float) -> tuple[float, float]:
        bs = self.B * s
        phi = bs - self.E * (bs - math.atan(bs))
        return phi, self.B * (1.0 - self.E + self.E / (1.0 + bs * bs))

    def _curve(self, s: float) -> tuple[float, float]:
        phi, dphi = self._phi(s)
        angle = self.C * math.atan(phi)
        return (self.D * math.sin(angle),
                self.D * math.cos(angle) * self.C / (1.0 + phi * phi) * dphi)

    def _peak_slip(self) -> float:
        if self.C <= 1.0:
            return 1.0
        target = math.tan(0.5 * math.pi / self.C)
        if self._phi(1.0)[0] <= target:
            return 1.0
        return float(brentq(lambda s: self._phi(s)[0] - target, 0.0, 1.0, xtol=1e-14))


def tyre_curve(surface: str, model: str = 'burckhardt', speed_term_s_m: float = 0.0
               ) -> TyreCurve:
    """The curve of ``surface`` under ``model``; ValueError naming what is unknown."""
    if model == 'burckhardt':
        table: dict[str, tuple[float, ...]] = dict(BURCKHARDT)
    elif model == 'pacejka':
        table = dict(MAGIC_FORMULA)
    else:
        raise ValueError(f'tyre={model!r}: expected one of {", ".join(TYRE_MODELS)}')
    if surface not in table:
        raise ValueError(f'surface={surface!r}: {model} has coefficients for '
                         f'{", ".join(table)}')
    if not (math.isfinite(speed_term_s_m) and speed_term_s_m >= 0.0):
        raise ValueError(f'speed_term_s_m={speed_term_s_m!r}: must be >= 0')
    if model == 'burckhardt':
        c1, c2, c3 = BURCKHARDT[surface]
        return Burckhardt(c1, c2, c3, speed_term_s_m)
    b, c, d, e = MAGIC_FORMULA[surface]
    return MagicFormula(b, c, d, e, speed_term_s_m)
