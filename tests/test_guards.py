"""The input gates every node applies before a sample may act, table-driven and in-process.

``SourceGate``: one writer per topic, by source tag and DDS publication sequence.
``StampGate``: the stamp rules against the previous valid stamp and the reader's clock.
"""

from __future__ import annotations

import math

import pytest

from ewb_runtime.guards import MAX_FOREIGN, SourceGate, StampGate, in_range

MS = 1_000_000      # ns


def feed(gate: SourceGate, samples) -> list[str | None]:
    """Admit each (source, sequence) in turn; the verdicts (None: admitted)."""
    return [gate.admit(source, seq) for source, seq in samples]


# -- SourceGate: which writer is bound ----------------------------------------------------------
# name: (expected, samples, admitted flags, bound afterwards, foreign counts)
BINDING_CASES = {
    'bound to the expected writer': (
        '/corner/ctl', [('/corner/ctl', None), ('/corner/ctl', None)], [True, True],
        '/corner/ctl', {}),
    'expected writer: a foreign first sample does not bind': (
        '/corner/ctl', [('/rogue', None), ('/corner/ctl', None)], [False, True],
        '/corner/ctl', {'/rogue': 1}),
    'no expected writer: the first one binds': (
        '', [('/a', None), ('/b', None), ('/a', None), ('/b', None)],
        [True, False, True, False], '/a', {'/b': 2}),
    'untagged samples are foreign to a bound writer': (
        '/corner/ctl', [('', None), ('', None)], [False, False], '/corner/ctl', {'': 2}),
    'names differ by namespace: foreign': (
        '/corner/ctl', [('/other/ctl', None), ('ctl', None)], [False, False], '/corner/ctl',
        {'/other/ctl': 1, 'ctl': 1}),
}


@pytest.mark.parametrize('expected, samples, admitted, bound, foreign',
                         BINDING_CASES.values(), ids=BINDING_CASES.keys())
def test_source_gate_binding(expected, samples, admitted, bound, foreign):
    gate = SourceGate(expected, 'motor_voltage')
    verdicts = feed(gate, samples)
    assert [v is None for v in verdicts] == admitted
    assert gate.bound == bound and dict(gate.foreign) == foreign
    assert gate.duplicates == 0


def test_refusal_names_the_input_the_writer_and_the_bound_one():
    gate = SourceGate('/corner/ctl', 'motor_voltage')
    assert gate.admit('/rogue') == ("motor_voltage from '/rogue' refused: bound to "
                                    "'/corner/ctl' (one writer per command topic)")
    assert gate.admit('') == ("motor_voltage from 'an untagged writer' refused: bound to "
                              "'/corner/ctl' (one writer per command topic)")


def test_foreign_names_are_remembered_in_bounded_memory():
    gate = SourceGate('/ctl', 'encoder')
    for _ in range(100):
        gate.admit('/persistent_rogue')
    sizes = []
    for i in range(5 * MAX_FOREIGN):
        assert gate.admit(f'/rogue_{i}') is not None
        sizes.append(len(gate.foreign))
    assert max(sizes) == MAX_FOREIGN
    # Full: the next new name halves the memory to the most frequent and joins them.
    assert sizes[MAX_FOREIGN - 2] == MAX_FOREIGN and sizes[MAX_FOREIGN - 1] == \
        MAX_FOREIGN // 2 + 1
    assert gate.foreign['/persistent_rogue'] == 100
    assert gate.admit('/ctl') is None           # the bound writer is unaffected


# -- SourceGate: publication sequence -----------------------------------------------------------
# name: (samples of the bound name, admitted flags, duplicates)
SEQUENCE_CASES = {
    'increasing: all admitted': ([1, 2, 3, 10], [True] * 4, 0),
    'a repeat is refused': ([1, 2, 2, 3], [True, True, False, True], 1),
    'going back is refused': ([5, 6, 4, 7], [True, True, False, True], 1),
    'a second writer with the same name, behind': (
        [10, 1, 11, 2, 12, 3], [True, False, True, False, True, False], 3),
    'a second writer with the same name, ahead: the first is refused': (
        [1, 100, 2, 101, 3], [True, True, False, True, False], 2),
    'no sequence (transport without one): not checked': (
        [None, None, 3, None, 2], [True, True, True, True, False], 1),
}


@pytest.mark.parametrize('sequences, admitted, duplicates', SEQUENCE_CASES.values(),
                         ids=SEQUENCE_CASES.keys())
def test_same_name_second_writer_is_found_by_the_publication_sequence(sequences, admitted,
                                                                      duplicates):
    gate = SourceGate('/ctl', 'motor_voltage')
    verdicts = feed(gate, [('/ctl', s) for s in sequences])
    assert [v is None for v in verdicts] == admitted
    assert gate.duplicates == duplicates and not gate.foreign


def test_sequence_refusal_says_which_numbers():
    gate = SourceGate('/ctl', 'motor_voltage')
    gate.admit('/ctl', 7)
    assert gate.admit('/ctl', 7) == (
        "motor_voltage from '/ctl' refused: publication sequence 7 after 7 (a second writer "
        'with the same name)')


def test_a_foreign_writer_does_not_advance_the_sequence():
    gate = SourceGate('/ctl', 'motor_voltage')
    first, rogue, second = feed(gate, [('/ctl', 1), ('/rogue', 50), ('/ctl', 2)])
    assert first is None and second is None and rogue is not None
    assert gate.duplicates == 0 and gate.foreign['/rogue'] == 1


# -- SourceGate: restart ------------------------------------------------------------------------
@pytest.mark.parametrize('expected, after_restart, admitted, bound', [
    ('/ctl', ('/ctl', 1), True, '/ctl'),
    ('/ctl', ('/new', 1), False, '/ctl'),
    ('', ('/ctl', 1), True, '/ctl'),
    ('', ('/new', 1), True, '/new'),
], ids=['expected: the same writer starts its sequence again',
        'expected: still bound to it',
        'first-seen: the same writer rebinds from 1',
        'first-seen: a new writer may bind'])
def test_restart(expected, after_restart, admitted, bound):
    gate = SourceGate(expected, 'motor_voltage')
    assert feed(gate, [('/ctl', 1), ('/ctl', 2), ('/ctl', 3)]) == [None] * 3
    gate.restart()
    assert (gate.admit(*after_restart) is None) is admitted
    assert gate.bound == bound


# -- StampGate ----------------------------------------------------------------------------------
def grid_gate(**kw):
    """An encoder stream at 1 kHz: on the grid, a gap of at most 50 ms."""
    return StampGate('encoder sample', MS, 50 * MS, **kw)


# name: (gate, [(stamp, now or None)], admitted flags, the reason of the first refusal)
STAMP_CASES = {
    'a regular stream': (grid_gate(on_grid=True), [(0, None), (MS, None), (2 * MS, None)],
                         [True, True, True], None),
    'negative': (grid_gate(), [(-1, None)], [False], 'negative stamp'),
    'off the period grid': (grid_gate(on_grid=True), [(MS, None), (MS + 1, None)],
                            [True, False], 'not on the 0.001 s period grid'),
    'off the grid, grid not required': (grid_gate(), [(MS + 1, None)], [True], None),
    'a repeat': (grid_gate(), [(5 * MS, None), (5 * MS, None)], [True, False],
                 'repeats the previous stamp'),
    'a repeat, non-strict stream': (
        StampGate('demand', 0, 10 ** 18, strictly_increasing=False),
        [(5 * MS, None), (5 * MS, None), (6 * MS, None)], [True, True, True], None),
    'backwards': (grid_gate(), [(5 * MS, None), (4 * MS, None)], [True, False],
                  'goes backwards from 0.005000000 s'),
    'backwards, non-strict stream': (
        StampGate('demand', 0, 10 ** 18, strictly_increasing=False),
        [(5 * MS, None), (4 * MS, None)], [True, False], 'goes backwards'),
    'a jump of exactly the largest gap': (grid_gate(), [(0, None), (50 * MS, None)],
                                          [True, True], None),
    'a jump one ns beyond it': (grid_gate(), [(0, None), (50 * MS + 1, None)], [True, False],
                                'jumps 0.050000 s ahead of the previous one (more than 0.05 s)'),
    'too old': (grid_gate(max_age_ns=5 * MS), [(10 * MS, 15 * MS), (20 * MS, 25 * MS + 1)],
                [True, False], '0.005000 s old (more than 0.005 s)'),
    'too far ahead': (grid_gate(max_lead_ns=2 * MS), [(10 * MS, 8 * MS), (20 * MS, 18 * MS - 1)],
                      [True, False], 'in the future (more than 0.002 s)'),
    'no clock given: age and lead not judged': (
        grid_gate(max_age_ns=MS, max_lead_ns=MS), [(10 * MS, None), (60 * MS, None)],
        [True, True], None),
    'a refused stamp does not become the previous one': (
        grid_gate(), [(10 * MS, None), (100 * MS, None), (11 * MS, None)],
        [True, False, True], 'jumps'),
}


@pytest.mark.parametrize('gate, samples, admitted, reason', STAMP_CASES.values(),
                         ids=STAMP_CASES.keys())
def test_stamp_gate(gate, samples, admitted, reason):
    verdicts = [gate.check(stamp, now) for stamp, now in samples]
    assert [v is None for v in verdicts] == admitted
    refusals = [v for v in verdicts if v is not None]
    if reason is None:
        assert not refusals
    else:
        assert reason in refusals[0]
        stamp = samples[[v is None for v in verdicts].index(False)][0]
        assert refusals[0].startswith(f'{gate.what} stamped {stamp * 1e-9:.9f} s refused: ')
    last_admitted = [s for (s, _), ok in zip(samples, admitted) if ok]
    assert gate.last_ns == (last_admitted[-1] if last_admitted else None)


def test_stamp_gate_restart_forgets_the_previous_stamp():
    gate = grid_gate()
    assert gate.check(500 * MS) is None
    assert gate.check(3 * MS) is not None          # backwards
    gate.restart()
    assert gate.last_ns is None
    assert gate.check(3 * MS) is None              # a restarted writer starts again
    assert gate.check(3 * MS) is not None          # and repeats are still refused


def test_negative_is_judged_before_anything_else():
    gate = grid_gate(on_grid=True, max_age_ns=MS)
    assert gate.check(-MS, 0) == 'encoder sample stamped -0.001000000 s refused: negative stamp'


# -- in_range -----------------------------------------------------------------------------------
@pytest.mark.parametrize('value, expected', [
    (0.0, True), (-1.0, True), (1.0, True), (math.nextafter(1.0, 2.0), False),
    (math.nextafter(-1.0, -2.0), False), (math.nan, False), (math.inf, False),
    (-math.inf, False)])
def test_in_range_is_closed_and_finite(value, expected):
    assert in_range(value, -1.0, 1.0) is expected


def test_in_range_refuses_infinity_even_within_infinite_bounds():
    assert in_range(math.inf, -math.inf, math.inf) is False
    assert in_range(1e300, -math.inf, math.inf) is True
