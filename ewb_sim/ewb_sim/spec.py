"""A scenario as one typed, validated value, shared by ``ewb-sim run`` and ``ewb-bringup``."""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import sys
from pathlib import Path
from typing import Any, Callable, NoReturn

import numpy as np
import yaml

from ewb_controller.asmc import SLIDING_LAWS, SMCConfig
from ewb_controller.config import ControllerConfig
from ewb_plant.config import PlantConfig
from ewb_runtime.config import PacerConfig, default_of
from ewb_controller.base import Controller
from ewb_controller.demand_profiles import PROFILE_GRAMMAR, parse_demand_profile, step_spec
from ewb_controller.factory import (ControllerError, check_controller, controller_names,
                                    make_controller)
from ewb_sim.metrics import Trace
from ewb_sim.runner import Scenario, simulate, simulate_open_loop
from ewb_plant.friction import FrictionProfile, parse_mu_profile
from ewb_plant.params import EWBParams, ParameterError, check_pad_mu, load_params
from ewb_plant.simulator import EWBSimulator
from ewb_plant.time_table import read_time_table

__all__ = ['RunSpec', 'SpecError', 'add_run_arguments', 'spec_from_args', 'run_spec',
           'load_voltage_profile', 'spec_to_json', 'spec_from_json', 'SCENARIO_FILE',
           'EXTERNAL', 'external_controller']

#: A run's scenario beside its outputs (and in the bag ewb-bringup records): its RunSpec per
#: corner, as JSON (:func:`spec_to_json`).
SCENARIO_FILE = 'scenario.json'


class SpecError(ValueError):
    """A scenario option is invalid; the message names the option and the value."""

    def exit(self, prog: str) -> NoReturn:
        """One line on stderr naming the option (and the file), exit code 2 - no usage text:
        the user's input was read and found wrong, the command line itself was fine."""
        print(f'{prog}: error: {" ".join(str(self).split())}', file=sys.stderr)
        raise SystemExit(2)


@dataclasses.dataclass(frozen=True)
class RunSpec:
    """One scenario of a corner (``ewb-sim run``'s options; ``ewb-bringup`` gives each node its
    part). The defaults the nodes have are taken from their configurations, where they are
    written once."""

    controller: str = default_of(ControllerConfig, 'controller')
    reference: str = default_of(SMCConfig, 'reference')
    force_N: float = 30000.0
    mu_profile: str = default_of(PlantConfig, 'pad_mu')
    eta: float = default_of(PlantConfig, 'screw_efficiency')
    estimator: str = default_of(SMCConfig, 'estimator')
    duration_s: float = 1.0
    rate_hz: float = default_of(PacerConfig, 'rate_hz')
    params_path: str | None = None
    supply_limit_V: float | None = None
    voltage_profile: str | None = None
    #: Parameter-file keys set on top of the file (``--set KEY=VALUE``): plant and law.
    param_overrides: tuple[tuple[str, Any], ...] = ()
    #: The plant's caliper stiffness K_C,p (``--kc``); the law keeps the file's design value.
    plant_caliper_stiffness_N_m: float | None = None
    #: Demand profile (``--demand``, the demand player's grammar); None: ``force_N`` from t = 0.
    demand: str | None = None
    #: The SMC's sliding law (``--sliding-law``): the paper's, or the time-optimal one.
    sliding_law: str = default_of(SMCConfig, 'sliding_law')
    #: The fault schedule (``--fault``, :mod:`ewb_runtime.faults`), one string per fault.
    faults: tuple[str, ...] = ()
    #: Seed of the schedule's random losses (``--fault-seed``).
    fault_seed: int = 0

    @property
    def demand_profile(self) -> str:
        """The demand as a profile spec (what the demand player of each corner plays)."""
        return self.demand if self.demand is not None else step_spec(self.force_N)

    def params(self) -> EWBParams:
        params = load_params(self.params_path)
        if self.supply_limit_V is not None:
            params = params.replace(supply_voltage_max_V=self.supply_limit_V)
        if self.param_overrides:
            params = params.replace(**dict(self.param_overrides))
        return params

    def plant_params(self, params: EWBParams | None = None) -> EWBParams:
        """The plant's parameters: the file's, with K_C,p where ``--kc`` sets one."""
        params = self.params() if params is None else params
        if self.plant_caliper_stiffness_N_m is not None:
            params = params.replace(caliper_stiffness_N_m=self.plant_caliper_stiffness_N_m)
        return params

    def friction(self) -> FrictionProfile:
        return parse_mu_profile(self.mu_profile)

    def scenario(self) -> Scenario:
        return Scenario(self.duration_s, self.rate_hz)

    def make_plant(self, params: EWBParams | None = None) -> EWBSimulator:
        return EWBSimulator(self.plant_params(params), self.friction(), self.eta)

    def make_controller(self, params: EWBParams | None = None) -> Controller:
        return make_controller(self.controller, self.params() if params is None else params,
                               period_s=1.0 / self.rate_hz, estimator=self.estimator,
                               reference=self.reference,
                               smc=SMCConfig(sliding_law=self.sliding_law))


def _tuples(value: Any) -> Any:
    return tuple(_tuples(v) for v in value) if isinstance(value, list) else value


def spec_to_json(spec: RunSpec) -> dict[str, Any]:
    """The scenario as JSON values (``scenario.json``; :func:`spec_from_json` reads it)."""
    return dataclasses.asdict(spec)


def spec_from_json(values: dict[str, Any], check: bool = True) -> RunSpec:
    """A scenario written by :func:`spec_to_json`, validated unless ``check`` is false (a law
    that is not installed here, an external controller); SpecError naming a bad field, an
    unknown field too."""
    known = {f.name for f in dataclasses.fields(RunSpec)}
    unknown = sorted(set(values) - known)
    if unknown:
        raise SpecError(f'scenario: unknown field {unknown[0]!r}')
    spec = RunSpec(**{k: _tuples(v) for k, v in values.items()})
    return validate(spec) if check else spec


def _check_positive(name: str, value: float) -> None:
    if not (math.isfinite(value) and value > 0):
        raise SpecError(f'{name}={value!r}: must be a finite number > 0')


def validate(spec: RunSpec) -> RunSpec:
    """Check every field; raise :class:`SpecError` naming the first bad one."""
    try:
        check_controller(spec.controller)
    except ControllerError as exc:
        raise SpecError(f'--controller {exc}') from None
    if spec.reference not in ('step', 'modified'):
        raise SpecError(f'--reference={spec.reference!r}: expected step or modified')
    if spec.estimator not in ('taylor', 'exact'):
        raise SpecError(f'--estimator={spec.estimator!r}: expected taylor or exact')
    _check_positive('--force', spec.force_N)
    if not (math.isfinite(spec.eta) and 0 < spec.eta <= 1):
        raise SpecError(f'--eta={spec.eta!r}: must lie in (0, 1]')
    _check_positive('--duration', spec.duration_s)
    _check_positive('--rate', spec.rate_hz)
    if spec.duration_s * spec.rate_hz < 1:
        raise SpecError(f'--duration={spec.duration_s!r}: shorter than one period')
    if spec.supply_limit_V is not None:
        _check_positive('--supply-limit', spec.supply_limit_V)
    if spec.plant_caliper_stiffness_N_m is not None:
        _check_positive('--kc', spec.plant_caliper_stiffness_N_m)
    overridden = {k for k, _ in spec.param_overrides}
    try:
        params = spec.params()
        plant = spec.plant_params(params)
    except ParameterError as exc:
        if exc.field in overridden:
            raise SpecError(f'--set {exc}') from None
        if spec.plant_caliper_stiffness_N_m is not None and exc.field in (
                'caliper_stiffness_N_m', 'pad_mu_nominal'):
            raise SpecError(f'--kc={spec.plant_caliper_stiffness_N_m!r}: {exc.reason}') from None
        where = spec.params_path or 'nominal parameters'
        raise SpecError(f'--params {where}: {exc}') from None
    except OSError as exc:
        raise SpecError(f'--params={spec.params_path!r}: cannot read: {exc.strerror}') from None
    if spec.force_N > params.max_clamp_force_N:
        raise SpecError(f'--force={spec.force_N!r}: above max_clamp_force_N '
                        f'{params.max_clamp_force_N:g} N of the parameter file')
    try:
        profile = spec.friction()
    except (ValueError, OSError) as exc:
        raise SpecError(f'--mu/--mu-profile: {exc}') from None
    for t in np.linspace(0.0, spec.duration_s, 201):
        try:
            check_pad_mu(plant, profile(float(t)), 'pad_mu')
        except ParameterError as exc:
            raise SpecError(f'--mu/--mu-profile={spec.mu_profile!r} at t={t:.3g} s: '
                            f'{exc}') from None
    if spec.voltage_profile is not None:
        load_voltage_profile(spec.voltage_profile)
    if spec.sliding_law not in SLIDING_LAWS:
        raise SpecError(f'--sliding-law={spec.sliding_law!r}: expected one of '
                        f'{", ".join(SLIDING_LAWS)}')
    _check_demand(spec, params.max_clamp_force_N)
    _check_faults(spec)
    return spec


def _check_faults(spec: RunSpec) -> None:
    from ewb_runtime.faults import FaultError, parse_faults
    try:
        faults = parse_faults(spec.faults)
    except FaultError as exc:
        raise SpecError(f'--fault: {exc}') from None
    if faults and (spec.controller in OPEN_LOOP_LAWS or spec.voltage_profile is not None):
        raise SpecError(f'--fault: a fault schedule needs the supervised loop; '
                        f'{spec.controller if spec.voltage_profile is None else "open loop"} '
                        'runs without it')
    if spec.fault_seed < 0:
        raise SpecError(f'--fault-seed={spec.fault_seed!r}: must be >= 0')


def _check_demand(spec: RunSpec, max_force_N: float) -> None:
    if spec.demand is None:
        return
    try:
        demand = parse_demand_profile(spec.demand)
    except ValueError as exc:
        raise SpecError(f'--demand: {exc}') from None
    # On the control grid: what the law will be asked for (the controller node refuses more).
    t = np.arange(spec.scenario().steps) / spec.rate_hz
    values = np.array([demand(float(x)) for x in t])
    k = int(np.argmax(values))
    if values[k] > max_force_N:
        raise SpecError(f'--demand={spec.demand!r}: reaches {values[k]:g} N at t={t[k]:.6g} s, '
                        f'above max_clamp_force_N {max_force_N:g} N of the parameter file')


def load_voltage_profile(path: str) -> Callable[[float], float]:
    """Piecewise-constant voltage from a CSV with columns ``t,voltage_V`` (held from each row)."""
    try:
        t, u = read_time_table(path, 'voltage_V')
    except OSError as exc:
        raise SpecError(f'--voltage-profile={path!r}: cannot read: {exc.strerror}') from None
    except ValueError as exc:
        raise SpecError(f'--voltage-profile={path!r}: {exc}') from None

    def voltage(t_s: float) -> float:
        i = int(np.searchsorted(t, t_s + 1e-12, side='right')) - 1
        return float(u[max(i, 0)]) if t_s >= t[0] else 0.0
    return voltage


def add_run_arguments(parser: argparse.ArgumentParser, per_corner: bool = False) -> None:
    """The scenario options of ``ewb-sim run`` (also used by ``ewb-bringup``, where ``--mu``,
    ``--mu-profile``, ``--eta`` and ``--force`` may name a value per corner: text, parsed
    later)."""
    d = RunSpec()
    num = str if per_corner else float
    parser.add_argument('--kc', type=float, default=None, metavar='N_PER_M',
                        help='plant caliper stiffness K_C,p; the controller keeps the parameter '
                        "file's caliper_stiffness_N_m")
    parser.add_argument('--set', action='append', default=None, metavar='KEY=VALUE',
                        help='set a parameter-file key (YAML value), e.g. '
                        'encoder_counts_per_rev=1024, pad_contact=true; repeatable')
    parser.add_argument('--sliding-law', choices=SLIDING_LAWS, default=d.sliding_law,
                        help='asmc/smc: the sliding law of the paper (eq 68/69/50), or the '
                        'time-optimal one (braking-curve surface; not in the paper) '
                        '[%(default)s]')
    parser.add_argument('--controller', default=d.controller, metavar='LAW',
                        help=f'control law, one of {", ".join(controller_names())} (adaptive '
                        'SMC eq 45/50/69, fixed SMC eq 44, full-model SMC eq 22 needing the full '
                        'state and ~50 kHz, PI baseline needing a force sensor, then those '
                        'registered as entry points ewb.controllers), or a plug-in '
                        'package.module:Class [%(default)s]')
    parser.add_argument('--reference', choices=('step', 'modified'), default=d.reference,
                        help='step demand, or the 0.2 s modified reference of section 6.3 '
                        '(asmc/smc) [%(default)s]')
    demand = parser.add_mutually_exclusive_group()
    demand.add_argument('--force', type=num, default=None if per_corner else d.force_N,
                        metavar='N',
                        help='clamp-force demand in N, applied at t=0, at most the parameter '
                        "file's max_clamp_force_N (short for --demand step:N) [%(default)s]")
    demand.add_argument('--demand', default=None, metavar='SPEC',
                        help=f'clamp-force demand profile: {PROFILE_GRAMMAR} (N, s, Hz; '
                        'csv columns t,clamp_force_N), as the demand player plays it')
    mu = parser.add_mutually_exclusive_group()
    mu.add_argument('--mu', type=num, default=None, metavar='X',
                    help='constant plant pad friction mu_p [0.35]')
    mu.add_argument('--mu-profile', default=None, metavar='SPEC',
                    help='time-varying mu_p: sine:MEAN,AMP,HZ | step:BEFORE,AFTER,T_S | '
                    'csv:PATH (columns t,pad_mu)')
    parser.add_argument('--eta', type=num, default=None if per_corner else d.eta,
                        metavar='X',
                        help='plant screw efficiency eta_p; the controller keeps the design '
                        'value of the parameter file [%(default)s]')
    parser.add_argument('--estimator', choices=('taylor', 'exact'), default=d.estimator,
                        help='mu estimator: first-order Taylor (eq 62) or exact inversion of '
                        'eq 52-53 [%(default)s]')
    parser.add_argument('--duration', type=float, default=d.duration_s, metavar='S',
                        help='simulated time in s [%(default)s]')
    parser.add_argument('--rate', type=float, default=d.rate_hz, metavar='HZ',
                        help='control rate in Hz; the plant is integrated exactly between '
                        'samples [%(default)s]')
    parser.add_argument('--params', default=None, metavar='FILE.yaml',
                        help='parameter file overriding the shipped nominal set')
    parser.add_argument('--supply-limit', type=float, default=None, metavar='V',
                        help='override the supply limit U_max of the parameter file')
    parser.add_argument('--fault', action='append', default=None, metavar='SPEC',
                        help='inject a fault at a simulated instant, e.g. kill:controller@0.1, '
                        'stop:controller@0.1+0.2, lie:controller:+12@0.2, drop:demand@0.3+0.5, '
                        'loss:demand:30%%@0.3, nan-encoder@0.3+0.1 (docs/failsafe.md lists '
                        'every kind); repeatable')
    parser.add_argument('--fault-seed', type=int, default=0, metavar='N',
                        help="seed of the fault schedule's random losses [%(default)s]")


def parse_set_option(text: str) -> tuple[str, Any]:
    """``KEY=VALUE`` of ``--set``: VALUE is YAML (``1024``, ``true``, ``[[0, 1.6e7]]``)."""
    key, sep, value = text.partition('=')
    if not sep or not key.strip():
        raise SpecError(f'--set {text!r}: expected KEY=VALUE (a parameter-file key)')
    try:
        parsed = yaml.safe_load(value) if value.strip() else None
    except yaml.YAMLError:
        raise SpecError(f'--set {text!r}: the value is not valid YAML') from None
    if isinstance(parsed, str):
        try:
            parsed = float(parsed)     # YAML 1.1 reads '2.0e7' as a string
        except ValueError:
            pass
    return key.strip(), parsed


def spec_from_args(args: argparse.Namespace) -> RunSpec:
    if args.mu_profile is not None:
        mu = args.mu_profile
    elif args.mu is not None:
        mu = repr(args.mu)
    else:
        mu = RunSpec.mu_profile
    d = RunSpec()
    spec = RunSpec(controller=args.controller, reference=args.reference,
                   force_N=d.force_N if args.force is None else args.force,
                   mu_profile=mu, eta=d.eta if args.eta is None else args.eta,
                   estimator=args.estimator,
                   duration_s=args.duration, rate_hz=args.rate, params_path=args.params,
                   supply_limit_V=args.supply_limit,
                   voltage_profile=getattr(args, 'voltage_profile', None),
                   param_overrides=tuple(parse_set_option(t)
                                         for t in getattr(args, 'set', None) or ()),
                   plant_caliper_stiffness_N_m=getattr(args, 'kc', None),
                   demand=getattr(args, 'demand', None),
                   sliding_law=getattr(args, 'sliding_law', None) or d.sliding_law,
                   faults=tuple(getattr(args, 'fault', None) or ()),
                   fault_seed=getattr(args, 'fault_seed', None) or 0)
    return validate(spec)


#: Laws that run without the supervised corner loop: the full-model SMC reads the plant's whole
#: state, which no topic carries (offline only, the paper's plant as it stands).
OPEN_LOOP_LAWS = ('full-smc',)


def run_corner(spec: RunSpec) -> Any:
    """The scenario through the supervised corner loop (:mod:`ewb_sim.corner`): the plant,
    driver and law as the nodes run them, and the fault schedule. Returns the CornerRun."""
    from ewb_runtime.faults import parse_faults
    from ewb_sim.corner import CornerLoop
    params = spec.params()
    loop = CornerLoop(spec.plant_params(params), params, spec.make_controller(params),
                      spec.friction(), spec.eta, parse_demand_profile(spec.demand_profile),
                      1.0 / spec.rate_hz, parse_faults(spec.faults), spec.fault_seed,
                      supply_measurement=_supply_measured(params))
    return loop.run(spec.scenario().steps)


def _supply_measured(params: EWBParams) -> bool:
    """A modelled supply is measured, and the law saturates at it."""
    return params.supply_emf_V > 0 or bool(params.supply_emf_profile)


def run_spec(spec: RunSpec) -> Trace:
    """Simulate the scenario offline. With a fault schedule: the supervised corner loop the
    nodes run (driver, input guards, timeouts; :func:`run_corner`). Without: the paper's plant
    and law alone, as the batch and the sweeps step them - equal to the supervised loop
    wherever the supervision stays transparent (tested), which it does until a run leaves the
    actuator's range. Open loop (a voltage profile): the plant alone."""
    params = spec.params()
    if spec.voltage_profile is not None:
        return simulate_open_loop(spec.make_plant(params),
                                  load_voltage_profile(spec.voltage_profile), spec.scenario())
    if spec.faults:
        return run_corner(spec).trace
    return simulate(spec.make_plant(params), spec.make_controller(params),
                    parse_demand_profile(spec.demand_profile), spec.scenario())


def out_dir_ok(path: str, overwrite: bool = True, resume_marker: str | None = None) -> Path:
    """The output directory, refused before anything is simulated if it cannot be written.

    One that does not exist, or is empty, is accepted. One that exists and is not empty is
    refused unless ``overwrite`` (the command then writes into it: files of the names it writes
    are replaced, and ``ewb-sim`` names them) or it holds ``resume_marker`` (``chunks``: a
    sweep's directory, which a sweep resumes). ``ewb-sim`` passes its ``--overwrite``; the
    default keeps callers without that option writing into the directory as before.
    """
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise SpecError(f'--out={path!r}: exists and is not a directory')
    if p.is_dir() and not overwrite:
        try:
            entries = sorted(e.name for e in p.iterdir())
        except OSError as exc:
            raise SpecError(f'--out={path!r}: cannot list it: {exc.strerror}') from None
        if entries and (resume_marker is None or resume_marker not in entries):
            shown = ', '.join(entries[:5]) + (f' and {len(entries) - 5} more'
                                               if len(entries) > 5 else '')
            what = (f'not empty and holds no {resume_marker}/ to resume ({shown})'
                    if resume_marker else f'exists and is not empty ({shown})')
            raise SpecError(f'--out={path!r}: {what}; choose a new directory, or pass '
                            '--overwrite to write into it')
    parent = p if p.exists() else p.parent
    while not parent.exists():
        parent = parent.parent
    if not os.access(parent, os.W_OK):
        raise SpecError(f'--out={path!r}: {parent} is not writable')
    return p


#: ``--controller external[:NODE]``: a controller node the user runs, not the suite.
EXTERNAL = 'external'


def external_controller(value: str) -> str | None:
    """The external controller a ``--controller`` value names: None (not external), ''
    (the first writer on ewb/motor_voltage) or its node name."""
    if value != EXTERNAL and not value.startswith(EXTERNAL + ':'):
        return None
    name = value[len(EXTERNAL) + 1:]
    if name and not all(part and (part[0].isalpha() or part[0] == '_') and
                        part.replace('_', 'a').isalnum() for part in name.lstrip('/').split('/')):
        raise SpecError(f'--controller={value!r}: {name!r} is not a node name')
    return name
