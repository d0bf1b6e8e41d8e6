"""The report of a check: ``report.md``, ``report.html`` (self-contained: the figures
embedded), ``report.json`` and a PNG of the worst run of each criterion
(:func:`ewb_sim.plots.plot_run`)."""

from __future__ import annotations

import base64
import html
import json
import time
from pathlib import Path
from typing import Any, Callable, Sequence

from ewb_sim.check.battery import Context
from ewb_sim.check.criteria import Criterion

__all__ = ['write_report', 'summary_lines', 'GROUPS']

#: The report's sections, in order.
GROUPS = {'paper': "The paper's scenarios (severe braking, 30 kN step)",
          'tracking': 'Tracking: the 12 V bound, an ABS pattern, the frequency response',
          'sweep': 'Robustness sweep', 'faults': 'Controller-side faults'}
DOC = 'docs/conformance.md'


def _verdict(c: Criterion) -> str:
    return 'pass' if c.passed else 'FAIL'


def summary_lines(criteria: Sequence[Criterion]) -> list[str]:
    """The verdict, then each failed criterion in words with its rerun command."""
    failed = [c for c in criteria if not c.passed]
    head = (f'PASS: all {len(criteria)} criteria passed' if not failed else
            f'FAIL: {len(failed)} of {len(criteria)} criteria failed')
    lines = [head]
    for c in failed:
        lines += [f'- {c.name}: {c.sentence()}', f'  rerun: {c.rerun}']
    return lines


def _plots(ctx: Context, criteria: Sequence[Criterion], out: Path,
           say: Callable[[str], None]) -> None:
    """One PNG per run that is the worst of a criterion (a sweep scenario is simulated again)."""
    from ewb_sim.metrics import compute_metrics
    from ewb_sim.plots import plot_run
    from ewb_sim.summary import scenario_line
    keys = list(dict.fromkeys(c.plot for c in criteria if c.plot))
    say(f'{len(keys)} figures')
    for key in keys:
        run = ctx.runs[key]
        trace = run.trace
        if trace is None:
            from ewb_sim.check.battery import simulate
            trace = simulate(ctx, run.spec)
        faults = f', faults {"; ".join(run.spec.faults)}' if run.spec.faults else ''
        title = f'{ctx.law.label}: {run.title} - {scenario_line(run.spec)}{faults}'
        plot_run(trace, out / f'{key}.png', title, compute_metrics(trace))
    for c in criteria:
        if c.plot is not None:
            c.plot = f'{c.plot}.png'


def _sweep_text(criteria: Sequence[Criterion], meta: dict[str, Any]) -> str:
    if not any(c.group == 'sweep' for c in criteria):
        return 'Sweep: not scored'
    return f'Sweep: {meta["scenarios"]} scenarios' + (' (--quick)' if meta['quick'] else '')


def _markdown(ctx: Context, criteria: Sequence[Criterion], meta: dict[str, Any]) -> str:
    failed = [c for c in criteria if not c.passed]
    L = [f'# ewb-check: {ctx.law.label}', '',
         f'**{summary_lines(criteria)[0]}.**', '',
         f'Command: `{meta["command"]}`  ', f'{_sweep_text(criteria, meta)}; wall time '
         f'{meta["wall_s"]:.0f} s.  ',
         f'Reference column: the suite\'s `{meta["reference_law"]}` on the same case. Every '
         f'criterion, its limit and why: {DOC}.', '']
    if meta.get('skipped'):
        L += ['Not scored:', ''] + [f'* {line}' for line in meta['skipped']] + ['']
    if failed:
        L += ['## What failed', '']
        for c in failed:
            L += [f'* **{c.name}**: {c.sentence()}.  ', f'  rerun: `{c.rerun}`']
            if c.plot:
                L.append(f'  ![{c.name}]({c.plot})')
        L.append('')
    for group, heading in GROUPS.items():
        rows = [c for c in criteria if c.group == group]
        if not rows:
            continue
        L += [f'## {heading}', '', '| criterion | case | figure | limit | asmc | verdict |',
              '|---|---|---|---|---|---|']
        for c in rows:
            detail = f' ({c.detail})' if c.detail else ''
            cells = (c.title, c.case + detail, c.show(c.figure), c.limit_text,
                     c.show(c.reference_figure), _verdict(c))
            L.append('| ' + ' | '.join(x.replace('|', '\\|') for x in cells) + ' |')
        L += ['', '<details><summary>rerun commands and figures</summary>', '']
        reruns: dict[str, list[Criterion]] = {}
        for c in rows:
            reruns.setdefault(c.rerun, []).append(c)
        for rerun, same in reruns.items():
            plot = f' ([plot]({same[0].plot}))' if same[0].plot else ''
            names = ', '.join(f'`{c.name}`' for c in same)
            L.append(f'* {names}{plot}: `{rerun}`')
        L += ['', '</details>', '']
    return '\n'.join(L) + '\n'


_CSS = """body{font-family:sans-serif;max-width:1100px;margin:2em auto;color:#222}
table{border-collapse:collapse;width:100%;font-size:0.9em}td,th{border:1px solid #ccc;
padding:3px 6px;vertical-align:top}th{background:#eee}.pass{color:#176b1d}.fail{color:#b00020;
font-weight:bold}code{font-size:0.85em;word-break:break-all}img{max-width:100%}
.verdict{font-size:1.3em}"""


def _img(out: Path, name: str | None) -> str:
    if not name or not (out / name).exists():
        return ''
    data = base64.b64encode((out / name).read_bytes()).decode('ascii')
    return f'<img alt="{html.escape(name)}" src="data:image/png;base64,{data}">'


def _html(ctx: Context, criteria: Sequence[Criterion], meta: dict[str, Any], out: Path) -> str:
    e = html.escape
    failed = [c for c in criteria if not c.passed]
    head = summary_lines(criteria)[0]
    H = ['<!DOCTYPE html><html><head><meta charset="utf-8">',
         f'<title>ewb-check: {e(ctx.law.label)}</title><style>{_CSS}</style></head><body>',
         f'<h1>ewb-check: {e(ctx.law.label)}</h1>',
         f'<p class="verdict {"fail" if failed else "pass"}">{e(head)}</p>',
         f'<p>Command: <code>{e(meta["command"])}</code><br>'
         f'{e(_sweep_text(criteria, meta))}; wall time '
         f'{meta["wall_s"]:.0f} s.<br>Reference column: the suite\'s '
         f'<code>{e(meta["reference_law"])}</code> on the same case. Every criterion, its '
         f'limit and why: {DOC}.</p>']
    if meta.get('skipped'):
        H.append('<p>Not scored:</p><ul>' + ''.join(f'<li>{e(line)}</li>'
                                                    for line in meta['skipped']) + '</ul>')
    if failed:
        H.append('<h2>What failed</h2>')
        for c in failed:
            H.append(f'<h3>{e(c.name)}</h3><p>{e(c.sentence())}.<br>rerun: '
                     f'<code>{e(c.rerun)}</code></p>{_img(out, c.plot)}')
    for group, heading in GROUPS.items():
        rows = [c for c in criteria if c.group == group]
        if not rows:
            continue
        H += [f'<h2>{e(heading)}</h2><table><tr><th>criterion</th><th>case</th>'
              '<th>figure</th><th>limit</th><th>asmc</th><th>verdict</th><th>why</th></tr>']
        for c in rows:
            detail = f' ({c.detail})' if c.detail else ''
            H.append(f'<tr><td>{e(c.title)}<br><code>{e(c.name)}</code></td>'
                     f'<td>{e(c.case + detail)}<br>rerun: <code>{e(c.rerun)}</code></td>'
                     f'<td>{e(c.show(c.figure))}</td><td>{e(c.limit_text)}</td>'
                     f'<td>{e(c.show(c.reference_figure))}</td>'
                     f'<td class="{"pass" if c.passed else "fail"}">{_verdict(c)}</td>'
                     f'<td>{e(c.why)}</td></tr>')
        H.append('</table>')
    shown = list(dict.fromkeys(c.plot for c in criteria if c.plot))
    if shown:
        H.append('<h2>The worst run of each criterion</h2>')
        for name in shown:
            H.append(f'<h3>{e(name)}</h3>{_img(out, name)}')
    H.append('</body></html>')
    return '\n'.join(H) + '\n'


def write_report(ctx: Context, criteria: Sequence[Criterion], out: Path,
                 meta: dict[str, Any], plots: bool = True,
                 say: Callable[[str], None] = lambda msg: None,
                 started: float | None = None) -> None:
    """Write the report into ``out`` (which exists); ``started`` (``time.monotonic()``): the
    check's start, for its wall time (``meta['wall_s']``) figures included."""
    if plots:
        _plots(ctx, criteria, out, say)
    else:
        for c in criteria:
            c.plot = None
    if started is not None:
        meta['wall_s'] = time.monotonic() - started
    doc = {'pass': all(c.passed for c in criteria),
           'criteria': [c.as_json() for c in criteria],
           'controller': ctx.law.controller, 'law': ctx.law.label,
           'passed': sum(c.passed for c in criteria),
           'failed': sum(not c.passed for c in criteria), **meta}
    (out / 'report.json').write_text(json.dumps(doc, indent=2) + '\n')
    (out / 'report.md').write_text(_markdown(ctx, criteria, meta))
    (out / 'report.html').write_text(_html(ctx, criteria, meta, out))
