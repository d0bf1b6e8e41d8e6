"""Controller node (``ewb-controller``; ``ros2 run ewb_controller controller``).

Answers every encoder sample of its plant with a motor voltage stamped like that sample (or a
decline, when it has no command to give), plus the mu estimate and the encoder-only clamp and
brake force estimates. An adapter: messages, parameters and time around
:class:`ewb_controller.core.ControllerCore`, which guards the inputs (one writer each, stamps,
plausible values, encoder silence, the stale-demand policy) and runs the law; when a sample is
answered is its pacer's business (:mod:`ewb_runtime.pacer`: in lockstep every sample once its
demand is there, in realtime the newest one).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Callable

from rclpy.node import Node

from ewb_controller.asmc import SMCConfig
from ewb_controller.base import NEEDS_CLAMP_FORCE
from ewb_controller.config import ControllerConfig
from ewb_controller.core import Answer, ControllerCore, EncoderIn
from ewb_controller.factory import make_controller
from ewb_controller.inputs import DemandPolicy
from ewb_controller.pi_baseline import PIConfig
from ewb_msgs_py import cdr, interface as ifc
from ewb_plant.params import load_params
from ewb_runtime.config import CommonConfig, resolve_name
from ewb_runtime.faults import for_corner, parse_faults
from ewb_runtime.pacer import PacerConfig, make_pacer
from ewb_runtime.node import node_parts
from ewb_runtime.parameters import ParamSpec, specs_of

__all__ = ['ControllerNode', 'main', 'controller_specs']

#: Laws the node cannot run, and why.
OFFLINE_ONLY = {'full-smc': 'needs the full state at ~50 kHz: offline only (ewb-sim run)'}
_GAIN_FIELDS = ('lambda_per_s', 'adaptation_gain', 'boundary_layer_ratio', 'pad_mu_min',
                'pad_mu_max')


def controller_specs() -> list[ParamSpec]:
    return [*specs_of(CommonConfig), *specs_of(PacerConfig), *specs_of(ControllerConfig),
            *specs_of(DemandPolicy, runtime=('demand_timeout_s', 'demand_hold_s')),
            *specs_of(SMCConfig), *specs_of(PIConfig)]


def aux_handler(take: Callable[[int, str, float], None], wrench: bool
                ) -> Callable[[bytes, dict[str, Any]], None]:
    """A handler of the force sensor (a WrenchStamped's force.z) or the supply (a
    Vector3Stamped's x): ``take(stamp_ns, source, value)``."""
    def on_sample(data: bytes, info: dict[str, Any]) -> None:
        try:
            t_ns, source, value = (cdr.decode_wrench(data)[:3] if wrench
                                   else cdr.decode_vector3(data)[:3])
        except ValueError:
            return
        take(t_ns, source, value)
    return on_sample


class ControllerNode(Node):
    def __init__(self) -> None:
        super().__init__('ewb_controller')
        self.params, self.status, common = node_parts(
            self, controller_specs(), self._ok_message, self._values, self._validate, self._apply)
        cfg: ControllerConfig = self.params.config(ControllerConfig)
        pace: PacerConfig = self.params.config(PacerConfig)
        ns, me = self.get_namespace(), self.get_fully_qualified_name()
        design = load_params(cfg.params_file or None)
        smc = self.params.config(SMCConfig)
        law = make_controller(cfg.controller, design, period_s=pace.period_s,
                              estimator=smc.estimator, reference=smc.reference, smc=smc,
                              pi=self.params.config(PIConfig))
        awaits = ('encoder', 'demand', *(('force',) if NEEDS_CLAMP_FORCE in law.needs else ()),
                  *(('supply',) if cfg.supply_measurement else ()))
        self.pacer = make_pacer(self, self.status, pace, common, awaits)
        self.core = ControllerCore(
            law, design, self.pacer.time, self.status, pace.period_s,
            resolve_name(cfg.encoder_source, ns), resolve_name(cfg.demand_source, ns),
            self.params.config(DemandPolicy), cfg.encoder_timeout_s, cfg.supply_measurement,
            for_corner(parse_faults(cfg.faults), ns.strip('/')))
        self.inbox: list[EncoderIn] = []
        self.encode_voltage = cdr.Vector3Writer(me)
        self.encode_vector = cdr.Vector3Writer(me)
        self.encode_wrench = cdr.WrenchWriter(ifc.PAD_FRAME)
        q = self.pacer.control_qos
        pub = self.status.publisher
        self.pub_voltage = pub(ifc.Vector3Stamped, ifc.MOTOR_VOLTAGE, q)
        self.pub_mu = pub(ifc.Vector3Stamped, ifc.PAD_MU_ESTIMATE, q)
        self.pub_force = pub(ifc.WrenchStamped, ifc.CLAMP_FORCE_ESTIMATE, q)
        sub = self.pacer.subscribe
        sub(ifc.JointState, ifc.ENCODER, q, self.on_encoder)
        sub(ifc.WrenchStamped, ifc.CLAMP_FORCE_DEMAND, self.pacer.demand_qos,
            self.on_demand)
        if 'force' in self.core.aux:        # the PI baseline's force sensor
            sub(ifc.WrenchStamped, ifc.CLAMP_FORCE, q, aux_handler(self.core.on_force, True))
        if 'supply' in self.core.aux:
            sub(ifc.Vector3Stamped, ifc.SUPPLY_VOLTAGE, q, aux_handler(self.core.on_supply, False))
        self.get_logger().info(f'EWB controller: {law.name}, {pace.mode}, estimator='
                               f'{smc.estimator}, reference={smc.reference}')

    # -- parameters -----------------------------------------------------------------------------
    def _validate(self, v: dict[str, Any]) -> None:
        from ewb_runtime.parameters import config_from_values
        for cls in (ControllerConfig, DemandPolicy, PIConfig, SMCConfig, PacerConfig):
            config_from_values(cls, v)
        if v['controller'] in OFFLINE_ONLY:
            raise ValueError(f'controller={v["controller"]!r}: {OFFLINE_ONLY[v["controller"]]}')
        if v['pad_mu_min'] >= v['pad_mu_max']:
            raise ValueError(f'pad_mu_min={v["pad_mu_min"]!r} must be below '
                             f'pad_mu_max={v["pad_mu_max"]!r}')
        parse_faults(v['faults'])

    def _apply(self, values: dict[str, Any], changed: dict[str, Any]) -> None:
        core = self.core
        if any(k in changed for k in _GAIN_FIELDS) and isinstance(core.law.config, SMCConfig):
            # Swapped in by the loop thread between two periods, keeping the law's state.
            core.pending_config = dataclasses.replace(
                core.law.config, **{k: values[k] for k in _GAIN_FIELDS})
        if 'demand_timeout_s' in changed or 'demand_hold_s' in changed:
            core.watch.policy = self.params.config(DemandPolicy)
        if 'encoder_timeout_s' in changed:
            core.encoder_timeout_s = float(changed['encoder_timeout_s'])
        self.pacer.apply_parameters(changed)

    # -- diagnostics ----------------------------------------------------------------------------
    def _ok_message(self) -> str:
        if self.core.plant_ended:
            return 'plant finished its run: idle'
        return 'tracking' if self.core.counts['answered'] else 'waiting for the encoder'

    def _values(self) -> dict[str, Any]:
        core, out = self.core, self.core.last_out
        return {**core.counts, **self.pacer.values(), 'controller': core.law.name,
                'demand_N': core.demand_N, 'demand_state': core.demand_state.value,
                'pad_mu_hat': out.pad_mu_hat if out else math.nan,
                'voltage_V': out.voltage_V if out else 0.0,
                'published_estimates': core.counts['answered'],
                'encoder_source': core.encoder_gate.bound or '',
                'demand_source': core.demand_gate.bound or '',
                **({'silent_for_s': core.silent_for_s} if core.silent else {})}

    # -- inputs (one handler each) --------------------------------------------------------------
    def on_encoder(self, data: bytes, info: dict[str, Any]) -> None:
        try:
            t_ns, source, names, position, velocity = cdr.decode_encoder(data)
        except ValueError as exc:
            self.core.malformed('encoder', str(exc))
            return
        item = self.core.on_encoder(t_ns, source, info.get('publication_sequence_number'),
                                    names, position, velocity)
        if item is not None:
            self.inbox.append(item)

    def on_demand(self, data: bytes, info: dict[str, Any]) -> None:
        try:
            t_ns, source, value, _ = cdr.decode_wrench(data)
        except ValueError as exc:
            self.core.malformed('demand', str(exc))
            return
        self.core.on_demand(t_ns, source, info.get('publication_sequence_number'), value)

    # -- answers ---------------------------------------------------------------------------------
    def process(self, item: EncoderIn, advance: Callable[[int], None]) -> None:
        answer = self.core.process(item, advance)
        if answer is not None:
            self.publish(answer)

    def publish(self, a: Answer) -> None:
        if a.voltage_V is None:
            self.pub_voltage.publish(self.encode_voltage(a.stamp_ns, 0.0, ifc.DECLINE_FLAG))
        else:
            self.pub_voltage.publish(self.encode_voltage(a.stamp_ns, a.voltage_V))
        self.core.published()
        out = a.output
        if out is not None:
            s = out.sliding_variable if math.isfinite(out.sliding_variable) else 0.0
            q_hat = out.q_hat if math.isfinite(out.q_hat) else 0.0
            self.pub_mu.publish(self.encode_vector(a.stamp_ns, out.pad_mu_hat, q_hat, s))
            self.pub_force.publish(self.encode_wrench(a.stamp_ns, out.clamp_force_hat_N,
                                                      out.brake_force_hat_N, a.demand_N))

    def run(self) -> None:
        failed = True
        try:
            self.pacer.run_responder(self.core, self.inbox, self.process)
            failed = False
        finally:
            self.status.finish('stopped', failed)


def main(args: list[str] | None = None) -> None:
    from ewb_runtime.process import run_node_process
    run_node_process(ControllerNode, args)


if __name__ == '__main__':
    main()
