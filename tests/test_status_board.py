"""The status board behind every node's /diagnostics (plain Python, no ROS)."""

from __future__ import annotations

from ewb_runtime.status import Level, StatusBoard


def test_an_event_is_urgent_when_it_raises_the_level_or_is_a_new_error():
    b = StatusBoard(clear_after_s=0.5)
    assert b.event('clipped', Level.WARN, 'clipped', 0.0)          # OK -> WARN
    assert not b.event('clipped', Level.WARN, 'clipped', 0.1)      # the same again
    assert b.event('foreign', Level.ERROR, 'rogue A', 0.2)         # WARN -> ERROR
    assert not b.event('foreign', Level.ERROR, 'rogue A', 0.3)     # a stream of it: no news
    # A second fault while the first is reported: the level stays ERROR, but it is news.
    assert b.set('command', Level.ERROR, 'no valid command', 0.35)
    assert b.event('refused', Level.ERROR, 'stamp 0', 0.4)
    assert b.summary(0.4, 'running') == (
        Level.ERROR, 'rogue A | no valid command | stamp 0 | clipped')   # worst first


def test_events_clear_after_their_last_occurrence_and_states_once_resolved():
    b = StatusBoard(clear_after_s=0.5)
    b.event('foreign', Level.ERROR, 'rogue', 0.0)
    b.event('foreign', Level.ERROR, 'rogue', 0.4)
    assert b.level(0.8) == Level.ERROR                 # 0.4 s after the last one
    assert b.level(0.95) == Level.OK
    # Expired, it is news again.
    assert b.event('foreign', Level.ERROR, 'rogue', 1.0)
    b.set('silent', Level.ERROR, 'encoder silent', 1.0)
    assert b.level(5.0) == Level.ERROR                 # a state holds while set
    assert b.resolve('silent', 'encoder samples resumed', 5.0)
    assert b.summary(5.2, 'running') == (Level.WARN, 'encoder samples resumed')
    assert not b.resolve('silent', 'again', 5.3)
    assert b.summary(5.6, 'running') == (Level.OK, 'running')
