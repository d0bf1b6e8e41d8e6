"""``ewb-bag``: inspect EWB bags (info, metrics, plot, export) and repair a killed recording.

Exit codes: 0 success, 1 the bag cannot be read or repaired, 2 invalid arguments.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from collections import defaultdict
from pathlib import Path
from typing import Any, Sequence

__all__ = ['main']

_TRACE_HELP = (
    't [s since the first sample], demand_N, clamp_force_N, voltage_V (applied over '
    '[t_k, t_k+1)), motor_angle_rad, motor_rate_rad_s, current_A, mu_true, mu_hat, and '
    "clamp_force_hat_N (the law's F_N-hat) when the bag has it - the columns of ewb-sim run's "
    'trace.csv')


def _load(bag: Path) -> dict[str, list[tuple[int, int, Any]]]:
    from ewb_recorder.bag import read_messages
    out: dict[str, list] = defaultdict(list)
    for topic, log_ns, pub_ns, msg in read_messages(bag):
        out[topic].append((log_ns, pub_ns, msg))
    return out


def _stamp_column(st: Any) -> str:
    """A topic's header stamps: their simulated span and rate, and any on the wall clock."""
    if st is None or (st.simulated is None and st.wall is None):
        return 'no header stamp'
    parts = []
    if st.simulated is not None:
        s = st.simulated
        rate = f'{s.rate_hz:9.1f} Hz' if s.rate_hz is not None else '        - Hz'
        parts.append(f'{s.first_ns * 1e-9:8.3f} to {s.last_ns * 1e-9:8.3f} s {rate}')
    if st.wall is not None:
        w = st.wall
        rate = f', {w.rate_hz:.1f} Hz' if w.rate_hz is not None else ''
        parts.append(f'{"+" if parts else ""}{w.count} on the wall clock ({w.span_s:.3f} s'
                     f'{rate})')
    return '  '.join(parts)


def cmd_info(bag: Path) -> int:
    from ewb_msgs_py.names import ENCODER
    from ewb_recorder.bag import check_bag, topic_stamps
    meta = check_bag(bag)
    try:
        start = int(meta['starting_time']['nanoseconds_since_epoch'])
        dur = int(meta['duration']['nanoseconds'])
    except (KeyError, TypeError, ValueError):
        raise ValueError(f'{bag}: metadata.yaml has no starting time or duration') from None
    stamps = topic_stamps(bag)
    sim = [st.simulated for st in stamps.values() if st.simulated is not None]
    print(f'bag:       {bag}')
    print(f'storage:   {meta["storage_identifier"]}, files {meta["relative_file_paths"]}')
    print(f'messages:  {meta["message_count"]}')
    print(f'recorded:  {dur * 1e-9:.3f} s of wall clock (receive times)')
    print(f'start:     {start * 1e-9:.6f} s since epoch')
    print(f'end:       {(start + dur) * 1e-9:.6f} s since epoch')
    if sim:
        first, last = min(s.first_ns for s in sim), max(s.last_ns for s in sim)
        print(f'simulated: {(last - first) * 1e-9:.3f} s of simulated time (header stamps '
              f'{first * 1e-9:.3f} to {last * 1e-9:.3f} s)')
        for topic, st in stamps.items():
            # The plant's encoder samples are the control periods: the run's sample rate.
            if topic.endswith(ENCODER) and st.simulated and st.simulated.rate_hz:
                print(f'samples:   {st.simulated.rate_hz:.1f} Hz in simulated time ({topic} '
                      'stamps)')
    elif any(st.wall is not None for st in stamps.values()):
        print('simulated: none: every header stamp is on the wall clock (a realtime run: '
              'its simulated time is the wall time)')
    topics = meta['topics_with_message_count']
    width = max((len(t['topic_metadata']['name']) for t in topics), default=10)
    print('topics:')
    print(f'  {"name":<{width}}  {"type":<36} {"recorded, wall clock":>26}  '
          'header stamps, simulated time')
    for t in topics:
        md = t['topic_metadata']
        rate = t['message_count'] / (dur * 1e-9) if dur else 0.0
        print(f'  {md["name"]:<{width}}  {md["type"]:<36} {t["message_count"]:>8} msgs '
              f'{rate:9.1f} Hz  {_stamp_column(stamps.get(md["name"]))}')
    return 0


def _check_types(bag: Path) -> None:
    """Every EWB topic in the bag has the suite's type (a foreign bag may reuse our names)."""
    from ewb_msgs_py.names import CORNER_TOPICS, relative_topic
    from ewb_recorder.bag import topic_types
    for topic, type_name in topic_types(bag).items():
        try:
            rel = relative_topic(topic)
        except KeyError:
            continue
        expected = CORNER_TOPICS.get(rel)
        if expected is not None and type_name != expected:
            raise ValueError(f'{bag}: {topic} is {type_name}, not the EWB {expected}')


def _traces(bag: Path, corner: str | None = None) -> dict[str, Any]:
    """The trace of every corner in the bag (``''``: the topics without a namespace)."""
    from ewb_recorder.bag import check_bag, read_raw
    from ewb_sim.trace import TraceAssembler
    check_bag(bag)
    _check_types(bag)
    asm = TraceAssembler()
    # File order: the assembler waits WINDOW periods for a row, far more than a take batch.
    for topic, _, data in read_raw(bag, log_time_order=False):
        asm.add(topic, data)
    traces = {c: t for c, t in sorted(asm.traces().items()) if len(t.t)}
    if corner is not None:
        if corner not in traces:
            raise ValueError(f'{bag}: no corner {corner!r} in the bag (corners: '
                             f'{", ".join(repr(c) for c in traces) or "none"})')
        traces = {corner: traces[corner]}
    if not traces:
        raise ValueError(f'{bag}: no complete control period (encoder samples) in the bag')
    return traces


def _bounds(bag: Path) -> dict[str, float | None]:
    """Each corner's settling bound, from the scenario ewb-bringup left in the bag (none in a
    bag recorded otherwise: the bound needs the scenario, not just its topics)."""
    from ewb_sim.bound import bound_for_spec
    from ewb_sim.spec import SCENARIO_FILE, SpecError, spec_from_json
    path = bag / SCENARIO_FILE
    if not path.is_file():
        return {}
    try:
        specs = {c: spec_from_json(v, check=False)
                 for c, v in json.loads(path.read_text()).items()}
    except (ValueError, TypeError, SpecError) as exc:
        print(f'ewb-bag: {path}: {exc}; metrics without the settling bound', file=sys.stderr)
        return {}
    return {c: bound_for_spec(spec) for c, spec in specs.items()}


def cmd_metrics(bag: Path, as_json: bool, corner: str | None) -> int:
    from ewb_sim.metrics import compute_metrics
    bounds = _bounds(bag)
    per_corner = {c: compute_metrics(t, bounds.get(c))
                  for c, t in _traces(bag, corner).items()}
    metrics: Any = (next(iter(per_corner.values())) if len(per_corner) == 1
                    else per_corner)
    if as_json:
        print(json.dumps(metrics, indent=2))
        return 0
    for c, m in per_corner.items():
        if len(per_corner) > 1:
            print(f'{c}:')
        for k, v in m.items():
            print(f'  {k:<22} {v:.6g}' if isinstance(v, float) else f'  {k:<22} {v}')
    return 0


def cmd_plot(bag: Path, out: Path, corner: str | None) -> int:
    from ewb_sim.plots import plot_run
    c, trace = next(iter(_traces(bag, corner).items()))
    plot_run(trace, out, f'{bag.name}{" " + c if c else ""}')
    print(f'plot: {out}')
    return 0


def _flatten(msg: Any, prefix: str = '') -> dict[str, Any]:
    out: dict[str, Any] = {}
    fields = getattr(msg, '__slots__', None) or [k for k in vars(msg) if not k.startswith('_')]
    for name in fields:
        name = name.lstrip('_')
        value = getattr(msg, name)
        key = f'{prefix}{name}'
        if hasattr(value, '__slots__') or hasattr(value, '__dict__') and not isinstance(
                value, (int, float, str, bytes)):
            out.update(_flatten(value, key + '.'))
        elif isinstance(value, (list, tuple)):
            if value and (hasattr(value[0], '__slots__') or hasattr(value[0], '__dict__')):
                for i, item in enumerate(value):
                    out.update(_flatten(item, f'{key}[{i}].'))
            else:
                for i, item in enumerate(value):
                    out[f'{key}[{i}]'] = item
        else:
            out[key] = value
    return out


def cmd_export(bag: Path, out_dir: Path) -> int:
    from ewb_recorder.bag import check_bag
    check_bag(bag)
    out_dir.mkdir(parents=True, exist_ok=True)
    for topic, msgs in sorted(_load(bag).items()):
        rows = [{'log_time_ns': log, 'publish_time_ns': pub, **_flatten(m)}
                for log, pub, m in msgs]
        columns = list(dict.fromkeys(k for r in rows for k in r))
        path = out_dir / (topic.strip('/').replace('/', '__') + '.csv')
        with open(path, 'w', newline='') as fh:
            w = csv.DictWriter(fh, fieldnames=columns)
            w.writeheader()
            w.writerows(rows)
        print(f'{topic}: {len(rows)} rows -> {path}')
    try:
        traces = _traces(bag)
    except ValueError as exc:
        # Someone else's topics export as they are; they make no trace.
        print(f'no trace table: {" ".join(str(exc).split())}')
        return 0
    from ewb_sim.io import trace_header, write_trace_csv
    for corner, trace in traces.items():
        # The names ewb-bringup gives them: trace.csv, or trace_<corner>.csv per namespace.
        path = out_dir / (f'trace_{corner}.csv' if corner else 'trace.csv')
        write_trace_csv(path, trace)
        print(f'{corner or "corner"}: {len(trace.t)} control periods -> {path} '
              f'(columns {",".join(trace_header(trace))})')
    return 0


def cmd_repair(bag: Path) -> int:
    from ewb_recorder.bag import repair
    n = repair(bag)
    if n is None:
        print(f'ewb-bag repair: {bag}: intact, nothing to repair (nothing was changed)')
    else:
        print(f'ewb-bag repair: {bag}: recovered {n} messages; summary and metadata.yaml '
              'rebuilt, damaged files kept as *.damaged')
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog='ewb-bag', description='Inspect and repair EWB bags '
                                '(rosbag2 layout, MCAP storage).')
    from ewb_runtime.signals import version_of
    p.add_argument('--version', action='version', version=version_of('ewb_recorder'))
    sub = p.add_subparsers(dest='command', required=True)
    for name, text in (('info', 'topics, types, counts, rates, duration, start and end'),
                       ('metrics', 'the same metrics as ewb-sim run'),
                       ('plot', 'clamp force, voltage, mu estimate against time'),
                       ('export', 'one CSV per topic (flattened fields) and the trace of '
                        'each corner'),
                       ('repair', 'rebuild summary and metadata.yaml after a crash')):
        sp = sub.add_parser(name, help=text)
        sp.add_argument('bag', type=Path, help='bag directory')
        if name == 'metrics':
            sp.add_argument('--json', action='store_true', help='keys as in metrics.json (one '
                            'block per corner with several corners)')
        if name in ('metrics', 'plot'):
            sp.add_argument('--corner', default=None, metavar='NS',
                            help='only this corner (its namespace, e.g. fl)')
        if name == 'plot':
            sp.add_argument('-o', '--output', type=Path, required=True, metavar='FILE.png')
        if name == 'export':
            sp.add_argument('--csv', type=Path, required=True, metavar='DIR',
                            help='directory for <topic>.csv (log_time_ns, publish_time_ns, '
                            'then the fields as named in the message, e.g. wrench.force.z) and '
                            'trace.csv (trace_<corner>.csv for a namespaced corner): one row '
                            'per control period k, columns ' + _TRACE_HELP)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    from ewb_recorder.bag import BagError
    bag: Path = args.bag
    try:
        if args.command == 'info':
            return cmd_info(bag)
        if args.command == 'metrics':
            return cmd_metrics(bag, args.json, args.corner)
        if args.command == 'plot':
            return cmd_plot(bag, args.output, args.corner)
        if args.command == 'export':
            return cmd_export(bag, args.csv)
        return cmd_repair(bag)
    except (BagError, OSError, ValueError, RuntimeError) as exc:
        text = f'{exc.filename}: {exc.strerror}' if isinstance(exc, OSError) and \
            exc.filename else str(exc)
        print(f'ewb-bag: {" ".join(text.split())}', file=sys.stderr)
        return 1


if __name__ == '__main__':
    sys.exit(main())
