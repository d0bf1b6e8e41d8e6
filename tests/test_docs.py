"""The documentation a newcomer reads holds together: a README that is a door, not a notebook;
links that lead somewhere; no pointer outside the repository and no issue numbers; every
``make`` target and console script it names exists.

Read from the files (nothing is run): README.md, docs/*.md and bags/README.md.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
README = REPO / 'README.md'
GUIDES = sorted((REPO / 'docs').glob('*.md'))
#: Every page a reader opens; links are checked in the README and the guides.
PAGES = [README, *GUIDES, REPO / 'bags' / 'README.md']
LINKED = [README, *GUIDES]
MAX_README_LINES = 250
BIN = Path(sys.executable).parent

#: ``[text](target)`` and ``![alt](target)``; the target up to a space or the closing bracket.
LINK = re.compile(r'!?\[(?:[^\]\[]|\[[^\]]*\])*\]\(\s*<?([^)\s>]+)>?(?:\s+"[^"]*")?\s*\)')
#: Fenced code blocks and inline code spans (``make`` targets and scripts are named in them).
FENCE = re.compile(r'^(```|~~~).*?^\1\s*$', re.S | re.M)
SPAN = re.compile(r'(`+)(.+?)\1', re.S)
FORBIDDEN = {
    'a file outside the repository (DESIGN.md)': re.compile(r'DESIGN\.md'),
    'a path into the shared folder outside the repository': re.compile(r'\.\./shared'),
    'an issue number (the word and a number)': re.compile(r'\b[Ii]ssues? ?[0-9]'),
    'an issue number ("#7")': re.compile(r'(?<![\w&/])#[0-9]+(?![\w-])'),
}


def rel(path: Path) -> str:
    return str(path.relative_to(REPO))


def links(path: Path) -> list[str]:
    """The link targets of a page, outside code (a code block may show link syntax)."""
    text = SPAN.sub('', FENCE.sub('', path.read_text()))
    return LINK.findall(text)


def slug(heading: str) -> str:
    """GitHub's anchor of a heading: lower case, code marks and punctuation dropped, spaces
    to hyphens."""
    text = re.sub(r'!?\[([^\]]*)\]\([^)]*\)', r'\1', heading.strip()).lower()
    text = text.replace('`', '')
    return re.sub(r'[^\w\- ]', '', text).replace(' ', '-')


def anchors(path: Path) -> set[str]:
    """Every heading anchor of a markdown page (repeats numbered as GitHub numbers them)."""
    seen: dict[str, int] = {}
    out = set()
    for line in FENCE.sub('', path.read_text()).splitlines():
        m = re.match(r'^#{1,6}\s+(.*?)\s*#*\s*$', line)
        if not m:
            continue
        base = slug(m.group(1))
        n = seen.get(base, 0)
        seen[base] = n + 1
        out.add(base if n == 0 else f'{base}-{n}')
    return out


def test_the_readme_is_a_door_not_a_notebook():
    lines = README.read_text().splitlines()
    assert len(lines) <= MAX_README_LINES, f'README.md has {len(lines)} lines'


@pytest.mark.parametrize('page', LINKED, ids=rel)
def test_every_relative_link_resolves_in_the_repository(page):
    bad = []
    for target in links(page):
        if re.match(r'^[a-z][a-z0-9+.-]*:', target):          # http:, https:, mailto:
            continue
        file, _, anchor = target.partition('#')
        dest = (page.parent / file).resolve() if file else page
        if REPO not in dest.parents and dest != REPO:
            bad.append(f'{target}: outside the repository')
        elif not dest.exists():
            bad.append(f'{target}: no such file')
        elif anchor and dest.suffix == '.md' and anchor not in anchors(dest):
            bad.append(f'{target}: {rel(dest)} has no heading #{anchor}')
    assert not bad, f'{rel(page)}: ' + '; '.join(bad)


def test_the_link_check_sees_a_broken_link(tmp_path):
    page = tmp_path / 'page.md'
    page.write_text('# Title\n\nSee [the guide](guide.md#missing) and '
                    '[a heading](#title), `[not a link](nowhere.md)`.\n')
    assert links(page) == ['guide.md#missing', '#title']
    assert anchors(page) == {'title'}
    assert slug('7. Safety facts (`ewb_plant`, exact ZOH)') == '7-safety-facts-ewb_plant-exact-zoh'


@pytest.mark.parametrize('page', PAGES, ids=rel)
def test_no_reference_outside_the_repository_and_no_issue_numbers(page):
    # A link's target may hold an anchor such as #3-nominal-parameters: not an issue.
    text = re.sub(r'\]\([^)]*\)', '](...)', page.read_text())
    found = [f'line {text.count(chr(10), 0, m.start()) + 1}: {what}: {m.group(0)!r}'
             for what, pattern in FORBIDDEN.items() for m in pattern.finditer(text)]
    assert not found, f'{rel(page)}: ' + '; '.join(found)


# The forbidden examples are put together here, so that this file does not itself name what
# it forbids.
WORD, UP = 'issue', '..'


@pytest.mark.parametrize('text, found', [
    (f'see {WORD} 12', True), (f'{WORD.title()} 4, acceptance 6', True), ('fixed in #7.', True),
    ('(#12)', True), ('DESIGN.md section 3', True), (f'{UP}/shared/paper', True),
    ('[ok](design.md#3-nominal-parameters)', False), ('&#8203;', False), ('C#1', False),
    ('issues a command', False), ('the #include', False)])
def test_the_reference_check_sees_what_it_must(text, found):
    text = re.sub(r'\]\([^)]*\)', '](...)', text)
    assert any(p.search(text) for p in FORBIDDEN.values()) is found


def makefile_targets() -> set[str]:
    text = (REPO / 'Makefile').read_text()
    return set(re.findall(r'^([A-Za-z][\w.-]*)\s*:(?!=)', text, re.M))


def code_of(path: Path) -> str:
    """What a page shows as code: its fenced blocks and inline spans."""
    text = path.read_text()
    return '\n'.join([m.group(0) for m in FENCE.finditer(text)] +
                     [m.group(2) for m in SPAN.finditer(FENCE.sub('', text))])


def test_every_make_target_the_readme_names_exists():
    named = set(re.findall(r'(?:^|[\s;&|(])make\s+([A-Za-z][\w.-]*)', code_of(README), re.M))
    assert named, 'the README names no make target'
    assert {'demo', 'test'} <= named
    missing = named - makefile_targets()
    assert not missing, f'README.md names make targets the Makefile lacks: {sorted(missing)}'


def test_every_console_script_the_docs_name_is_installed():
    named = set()
    for page in PAGES:
        named |= set(re.findall(r'(?<![\w/.-])(ewb-[a-z]+)(?![\w-])', page.read_text()))
    assert {'ewb-sim', 'ewb-bringup', 'ewb-bag'} <= named
    missing = sorted(n for n in named if not (BIN / n).is_file())
    assert not missing, f'the docs name console scripts not in {BIN}: {missing}'
