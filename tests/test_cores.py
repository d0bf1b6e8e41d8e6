"""The supervision cores in-process, table-driven, no node at all: the controller's input guards,
alignment and timeouts, the plant's command rules and output ports, the demand player's port,
the stale-demand policy, the clock follower and the fault grammar. Microseconds to milliseconds
a case; the ROS tests then prove only the wiring."""

from __future__ import annotations

import math

import pytest

from ewb_controller.core import ControllerCore
from ewb_controller.factory import make_controller
from ewb_controller.inputs import DemandPolicy, DemandState, DemandWatch, StampedInput
from ewb_controller.player import DemandPlayer
from ewb_plant.core import PlantCore
from ewb_plant.driver import DriverConfig, DriverMode
from ewb_plant.friction import ConstantMu
from ewb_runtime.faults import FaultError, LinkFaults, parse_faults, format_faults
from ewb_runtime.status import EventLog, Level
from ewb_runtime.timebase import ClockFollower, SimTime

MS = 1_000_000
PERIOD = 1e-3
PLANT, CONTROLLER, DEMAND = '/ewb_plant', '/ewb_controller', '/ewb_demand'


# -- the stale-demand policy and the inputs ---------------------------------------------------
@pytest.mark.parametrize('age_s, state, value', [
    (0.0, DemandState.FRESH, 20000.0),
    (0.1, DemandState.FRESH, 20000.0),                 # at the timeout: still fresh
    (0.1 + 1e-6, DemandState.HOLDING, 20000.0),
    (0.6, DemandState.HOLDING, 20000.0),                # timeout + hold
    (0.6 + 0.25, DemandState.RAMPING, 15000.0),         # 0.25 s at 20 kN/s
    (0.6 + 1.0, DemandState.SAFE, 0.0),
    (0.6 + 5.0, DemandState.SAFE, 0.0),
])
def test_the_stale_demand_policy(age_s, state, value):
    watch = DemandWatch(DemandPolicy())
    assert watch.demand(3.0) == (0.0, DemandState.NONE)
    watch.on_valid(20000.0, 1.0)
    got, got_state = watch.demand(1.0 + age_s)
    assert got_state is state
    assert got == pytest.approx(value, abs=1e-6)


def test_a_stamped_input_is_in_force_from_its_effective_time_and_a_repeat_changes_nothing():
    s = StampedInput('demand')
    assert s.in_force(1.0) == (math.nan, None, -1) or math.isnan(s.in_force(1.0)[0])
    s.add(10 * MS, 100.0, 0.010)
    s.add(20 * MS, 200.0, 0.020)
    s.add(20 * MS, 999.0, 0.030)         # a repeat of the newest stamp: ignored
    s.add(15 * MS, 999.0, 0.030)         # older than the newest: ignored
    assert s.in_force(0.009)[0] != 100.0
    assert s.in_force(0.010)[:2] == (100.0, 0.010)
    assert s.in_force(0.019)[0] == 100.0
    assert s.in_force(0.5)[:2] == (200.0, 0.020)
    s.arrived(30 * MS)
    assert s.reached_ns == 30 * MS


def test_simulated_time_takes_a_late_sample_from_its_arrival():
    tb = SimTime(PERIOD)
    tb.advance(0.1)
    assert tb.effective(150 * MS) == pytest.approx(0.15)      # ahead: from its stamp
    assert tb.effective(50 * MS) == pytest.approx(0.1)        # late: from now
    assert tb.effective(150 * MS + 1) == pytest.approx(0.151)  # off the grid: the next period
    assert tb.law_time(123 * MS) == 123 * PERIOD              # the offline runner's float


# -- the controller's core --------------------------------------------------------------------
def controller(**kw):
    from ewb_plant.params import nominal_params
    p = nominal_params()
    log = EventLog()
    tb = SimTime(PERIOD)
    core = ControllerCore(make_controller('asmc', p, period_s=PERIOD), p, tb, log, PERIOD,
                          PLANT, DEMAND, **kw)
    return core, tb, log


def feed(core, tb, k, theta=10.0, source=PLANT, seq=None, names=('ewb_motor',)):
    """Encoder sample k (stamped k ms), acted on at its period; the answer."""
    item = core.on_encoder(k * MS, source, k + 1 if seq is None else seq, names, (theta,),
                           (0.0,))
    if item is None:
        return None

    def advance(stamp_ns):
        tb.advance(stamp_ns * 1e-9)
        core.tick()
    return core.process(item, advance)


@pytest.mark.parametrize('case, kw, answer', [
    ('valid', {}, 'command'),
    ('NaN angle', {'theta': math.nan}, 'decline'),
    ('beyond the actuator', {'theta': 1e6}, 'decline'),
    ('another writer', {'source': '/intruder'}, None),
    ('the same name, an old sequence', {'seq': 1}, None),
])
def test_the_controller_answers_declines_or_ignores_an_encoder_sample(case, kw, answer):
    core, tb, log = controller()
    core.on_demand(0, DEMAND, 1, 20000.0)
    for k in range(5):
        assert feed(core, tb, k).voltage_V is not None
    a = feed(core, tb, 5, **kw)
    if answer is None:
        assert a is None
        assert log.onsets == {'foreign_encoder': 0.005}
    elif answer == 'decline':
        assert a.voltage_V is None and a.output is None and a.stamp_ns == 5 * MS
        assert core.counts['refused_encoder'] == 1 and core.counts['declined'] == 1
    else:
        assert math.isfinite(a.voltage_V) and a.output is not None


def test_a_law_without_estimates_still_commands_and_publishes_none():
    """A law whose estimates are NaN (it has none) is obeyed as offline; only the estimates
    stay off the wire. A NaN command is what the holding voltage replaces."""
    import dataclasses as dc
    core, tb, log = controller()
    law = core.law

    class NoEstimates:
        def __getattr__(self, name):
            return getattr(law, name)

        def update(self, t_s, meas, demand_N):
            return dc.replace(law.update(t_s, meas, demand_N), pad_mu_hat=math.nan,
                              clamp_force_hat_N=math.nan, brake_force_hat_N=math.nan)
    core.law = NoEstimates()
    twin, twin_tb, _ = controller()
    for c in (core, twin):
        c.on_demand(0, DEMAND, 1, 20000.0)
    answers = [feed(core, tb, k) for k in range(4)]
    # The very commands of the same law with its estimates.
    assert [a.voltage_V for a in answers] == [feed(twin, twin_tb, k).voltage_V
                                              for k in range(4)]
    assert all(a.output is None and math.isfinite(a.voltage_V) for a in answers)
    assert core.counts['answered'] == 4 and core.counts['without_estimates'] == 4
    assert [r.message for r in log.reports if r.key == 'law'] == [
        'control law gave no finite estimates: its commands go out, no pad_mu or clamp-force '
        'estimate']


@pytest.mark.parametrize('timeout_s', [0.01, 0.05, 0.2])
def test_encoder_silence_is_an_error_one_period_past_the_timeout_and_holds_everything(
        timeout_s):
    core, tb, log = controller(encoder_timeout_s=timeout_s)
    core.on_demand(0, DEMAND, 1, 20000.0)
    for k in range(10):
        feed(core, tb, k)
    # NaN from 10 ms on: refused, declined, and the silence counts from the last valid (9 ms).
    k = 10
    while 'encoder' not in log.onsets:
        assert feed(core, tb, k, theta=math.nan).voltage_V is None
        k += 1
    assert log.onsets['encoder'] == pytest.approx(0.009 + timeout_s + PERIOD, abs=1e-9)
    assert core.silent and core.counts['encoder_timeouts'] == 1
    # Valid samples again: answered at once, recovery reported.
    assert feed(core, tb, k).voltage_V is not None
    assert not core.silent
    assert log.first('encoder', 'resolved') is not None


def test_a_bad_demand_is_refused_and_the_last_valid_one_stays():
    core, tb, log = controller()
    core.on_demand(0, DEMAND, 1, 20000.0)
    for k in range(1, 4):
        core.on_demand(k * MS, DEMAND, k + 1, (math.nan, -5.0, 1e9)[k - 1])
    assert core.counts['refused_demand'] == 3
    assert core.missing(3 * MS) == []                      # refused values still mark time
    a = feed(core, tb, 0)
    assert a.demand_N == 20000.0 and core.demand_state is DemandState.FRESH


def test_the_lockstep_controller_waits_for_the_demand_of_its_sample():
    core, tb, _ = controller()
    assert core.missing(0) == ['demand']
    core.on_demand(5 * MS, DEMAND, 1, 1000.0)
    assert core.missing(5 * MS) == [] and core.missing(6 * MS) == ['demand']


def test_a_lying_controller_answers_on_time_with_the_lie():
    core, tb, _ = controller(faults=parse_faults('lie:controller:12@0.003+0.002'))
    core.on_demand(0, DEMAND, 1, 1000.0)
    volts = [feed(core, tb, k).voltage_V for k in range(8)]
    assert volts[3:5] == [12.0, 12.0] and all(v != 12.0 for v in volts[:3] + volts[5:])
    assert core.counts['lied'] == 2


# -- the plant's core -------------------------------------------------------------------------
def plant(faults='', **driver):
    from ewb_plant.params import nominal_params
    log = EventLog()
    core = PlantCore(nominal_params(), DriverConfig(**driver), ConstantMu(0.35), 0.65, PERIOD,
                     log, CONTROLLER, parse_faults(faults))
    return core, log


@pytest.mark.parametrize('case, args, counter, applied', [
    ('valid', dict(), None, True),
    ('a decline', dict(declined=True), 'declined', False),
    ('NaN', dict(voltage_V=math.nan), 'refused_voltage', False),
    ('implausible', dict(voltage_V=1e9), 'refused_voltage', False),
    ('another writer', dict(source='/rogue'), 'foreign_voltage', False),
    ('answers no published sample', dict(stamp_ns=123), 'refused_voltage', False),
])
def test_the_plant_takes_only_a_valid_answer_of_its_controller(case, args, counter, applied):
    core, log = plant()
    out = core.outputs()
    a = dict(stamp_ns=out.t_ns, source=CONTROLLER, sequence=1, voltage_V=3.0, declined=False,
             now_s=0.0)
    a.update(args)
    bound = core.on_command(**a)
    assert bound == (a['source'] == CONTROLLER)
    if counter:
        assert core.counts[counter] == 1
    assert (core.last_command_ns == out.t_ns) == applied
    assert core.step(0.0) is not None
    assert core.last_decision.mode is (DriverMode.NORMAL if applied else DriverMode.WAITING)


def test_a_late_answer_to_an_older_sample_is_counted_stale_not_applied():
    core, _ = plant()
    first = core.outputs().t_ns
    core.on_command(first, CONTROLLER, 1, 2.0, False, 0.0)
    core.step(0.0)
    second = core.outputs().t_ns
    core.on_command(second, CONTROLLER, 2, 3.0, False, 0.001)
    core.on_command(first, CONTROLLER, 3, 9.0, False, 0.001)
    assert core.counts['stale_voltage'] == 1 and core.last_command_ns == second


@pytest.mark.parametrize('fault, expect', [
    ('nan-encoder@0.002+0.002', {2: 'nan', 3: 'nan', 4: 'ok'}),
    ('drop:encoder@0.002+0.002', {2: 'none', 3: 'none', 4: 'ok'}),
    ('stale-stamp:encoder@0.002+0.002', {2: 'stuck', 3: 'stuck', 4: 'ok'}),
    ('bad-stamp:encoder:7@0.002', {2: 'extra', 3: 'ok'}),
])
def test_the_plants_encoder_port(fault, expect):
    core, _ = plant(fault)
    for k in range(6):
        out = core.outputs()
        want = expect.get(k, 'ok')
        if want == 'none':
            assert out.encoder == ()
        elif want == 'nan':
            assert len(out.encoder) == 1 and math.isnan(out.encoder[0].motor_angle_rad)
        elif want == 'stuck':
            assert [e.stamp_ns for e in out.encoder] == [1 * MS]
        elif want == 'extra':
            assert [e.stamp_ns for e in out.encoder] == [k * MS, 7 * 10**9]
        else:
            assert [e.stamp_ns for e in out.encoder] == [k * MS]
        for e in out.encoder:
            core.on_command(e.stamp_ns, CONTROLLER, k + 1, 0.0, True, core.t_s)
        core.step(core.t_s)


def test_a_clock_jump_is_one_message():
    core, _ = plant('clock-jump:+3600@0.01')
    clocks = []
    for _ in range(30):
        out = core.outputs()
        if out.clock_ns is not None:
            clocks.append(out.clock_ns)
        core.step(core.t_s)
    assert clocks == [0, 5 * MS, 3600 * 10**9 + 10 * MS, 15 * MS, 20 * MS, 25 * MS]


def test_the_command_link_port_drops_what_answers_its_window():
    core, _ = plant('drop:command@0.002+0.002')
    for k in range(6):
        out = core.outputs()
        core.on_command(out.t_ns, CONTROLLER, k + 1, 1.0, False, core.t_s)
        core.step(core.t_s)
    assert core.counts['dropped_commands'] == 2


# -- the player's port, the clock follower ----------------------------------------------------
def test_the_players_port():
    player = DemandPlayer(lambda t: 1000.0 * t, PERIOD, parse_faults(
        'drop:demand@0.002+0.001;stale-stamp:demand@0.004+0.002;bad-demand:-1@0.007;'
        'bad-stamp:demand:9@0.009'))
    got = {k: player.samples(k * MS) for k in range(11)}
    assert got[1] == [(1 * MS, 1.0)] and got[2] == []
    assert got[4] == got[5] == [(3 * MS, 3.0)]
    assert got[7] == [(7 * MS, -1.0)] and got[8] == [(8 * MS, -1.0)]
    assert got[9][0] == (9 * MS, -1.0) and got[9][1] == (9 * 10**9, pytest.approx(9.0))
    assert player.counts == {'dropped_samples': 1, 'repeated_samples': 2, 'bad_samples': 4,
                             'extra_samples': 1, 'clock_jumps': 0}


def test_the_clock_follower_stays_ahead_skips_a_jump_and_plays_on_after_a_jump_back():
    f = ClockFollower(MS, 3 * MS, 1000 * MS)
    assert f.advance(0) == ([0, MS, 2 * MS, 3 * MS], None, 0)
    assert f.advance(2 * MS) == ([4 * MS, 5 * MS], None, 0)
    periods, jump, skipped = f.advance(2000 * MS)
    assert jump == 'ahead' and skipped == 2000 - 6 and periods[0] == 2000 * MS
    periods, jump, _ = f.advance(3 * MS)
    assert jump == 'back' and periods == [3 * MS, 4 * MS, 5 * MS, 6 * MS]
    assert f.jumps == 2


# -- the fault grammar ------------------------------------------------------------------------
@pytest.mark.parametrize('spec', [
    'kill:controller@0.1', 'stop:controller@0.1+0.2', 'rogue-voltage:-12@0.5+0.3',
    'rogue-demand:5000:spoof@0.5+0.1', 'rogue-encoder:0@0.5+0.1', 'rogue-encoder:7.5:spoof@0.5',
    'lie:controller:+12@0.2', 'drop:demand@0.3+0.5',
    'loss:demand:30%@0.3', 'nan-encoder@0.3+0.1', 'stale-stamp:encoder@0.3',
    'bad-demand:nan@0.3+0.1', 'bad-stamp:encoder:0@0.3', 'clock-jump:+3600@0.4',
    'fl/kill:controller@0.1'])
def test_every_kind_of_fault_reads_back_as_it_was_written(spec):
    import dataclasses
    f, = parse_faults(spec)
    assert parse_faults(format_faults([f]))[0].text == spec
    # Written from its fields (no text), it reads back as the same fault.
    written = format_faults([dataclasses.replace(f, text='')])
    again, = parse_faults(written)
    for field in dataclasses.fields(f):
        a, b = getattr(again, field.name), getattr(f, field.name)
        if field.name != 'text':
            assert a == b or (a != a and b != b), (field.name, written)


@pytest.mark.parametrize('spec, named', [
    ('kill:controller', 'no start time'),
    ('explode:controller@0.1', "unknown kind 'explode'"),
    ('kill:wheel@0.1', "node 'wheel'"),
    ('stop:controller@0.1', 'needs its length'),
    ('loss:demand:130%@0.1', '[0 %, 100 %]'),
    ('lie:controller:nan@0.1', 'finite'),
    ('drop:demand@0.1+0', 'duration must be > 0'),
    ('drop:demand@-1', "start '-1'"),
    ('bad-stamp:encoder:1e15@0.1', '2^31'),
    ('clock-jump:+1@0.1+0.2', 'one message'),
])
def test_a_bad_fault_is_refused_naming_what_is_wrong(spec, named):
    with pytest.raises(FaultError, match='fault') as exc:
        parse_faults(spec)
    assert named in str(exc.value) and spec in str(exc.value)


def test_a_loss_is_drawn_from_its_seed_whatever_the_order_it_is_asked_in():
    faults = parse_faults('loss:encoder:30%@0')
    a, b, c = (LinkFaults(faults, 'encoder', MS, seed) for seed in (1, 1, 2))
    forward = [a.dropped(k * MS) for k in range(2000)]
    backward = [b.dropped(k * MS) for k in reversed(range(2000))][::-1]
    assert forward == backward
    assert forward != [c.dropped(k * MS) for k in range(2000)]
    assert 0.25 < sum(forward) / 2000 < 0.35


def test_an_event_log_keeps_the_first_error_of_each_condition():
    log = EventLog()
    log.event('x', Level.WARN, 'w', at_s=0.1)
    log.event('x', Level.ERROR, 'e', at_s=0.2)
    log.event('x', Level.ERROR, 'e', at_s=0.3)
    log.set_state('y', Level.ERROR, 's', at_s=0.4)
    log.resolve_state('y', 'ok', at_s=0.5)
    assert log.onsets == {'x': 0.2, 'y': 0.4}
    assert log.first('y', 'resolved').at_s == 0.5
