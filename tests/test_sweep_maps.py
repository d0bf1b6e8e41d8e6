"""Robustness maps: a cell no scenario fell in does not look like a cell that never settled.

The figure is rendered and its pixels read back at the cells (no Dask, no simulation: the
results table is built here, as a sweep's results.parquet holds it).
"""

from __future__ import annotations

import numpy as np
import pyarrow as pa
import pytest

from ewb_sim.sweep import (EMPTY_LABEL, NULL_CELL_COLOR, NULL_LABEL, map_figure,
                           parse_sweep_spec, write_maps)

SPEC = parse_sweep_spec({
    'scenarios': 1, 'seed': 1, 'base': {'duration': 0.3},
    'vary': {'mu': {'grid': [0.2, 0.4, 0.6]}, 'force': {'grid': [5000, 30000]}},
    'criteria': {'settling_time_s': '<= 0.25'}})
# (mu, force, settling): cell (0.6, 5 kN) has no scenario; cell (0.6, 30 kN) never settled.
ROWS = [(0.2, 5000, 0.10), (0.2, 30000, 0.12), (0.4, 5000, 0.20), (0.4, 30000, 0.30),
        (0.6, 30000, None)]
EMPTY, NULL, SETTLED = (2, 0), (2, 1), (0, 0)        # (x, y) cells


def _table() -> pa.Table:
    return pa.table({'mu': [r[0] for r in ROWS], 'force': [r[1] for r in ROWS],
                     'settling_time_s': [r[2] for r in ROWS],
                     'pass': [r[2] is not None and r[2] <= 0.25 for r in ROWS]})


def _cell_pixels(fig, ax, cell: tuple[int, int]) -> np.ndarray:
    """RGB (0..1) of the cell's upper-left quarter (clear of the number written in it)."""
    rgba = np.asarray(fig.canvas.buffer_rgba())[..., :3] / 255.0
    h = rgba.shape[0]
    (x0, y0), (x1, y1) = ax.transData.transform([(cell[0] - 0.45, cell[1] + 0.05),
                                                 (cell[0] - 0.05, cell[1] + 0.45)])
    return rgba[int(h - y1):int(h - y0), int(x0):int(x1)].reshape(-1, 3)


@pytest.fixture(scope='module')
def figure():
    fig = map_figure(_table(), SPEC, ('mu', 'force'))
    fig.canvas.draw()
    return fig


@pytest.mark.parametrize('panel', [0, 1], ids=['pass rate', 'worst settling'])
def test_an_empty_cell_is_hatched_white_and_a_null_one_dark_grey(figure, panel):
    ax = figure.axes[panel]                  # the two panels, then their colour bars
    empty = _cell_pixels(figure, ax, EMPTY)
    grey = float(NULL_CELL_COLOR)
    # Hatched: mostly white, with the hatch's darker lines through it.
    assert np.mean(np.all(empty > 0.95, axis=1)) > 0.5
    assert np.any(np.all(empty < 0.8, axis=1))
    settled = _cell_pixels(figure, ax, SETTLED)
    assert np.ptp(settled.mean(axis=0)) > 0.2        # a colour of the map, not grey or white
    null = _cell_pixels(figure, ax, NULL)
    if panel == 0:
        # Pass rate: the never-settled cell failed (0 %, red), which an empty cell is not.
        assert null.mean(axis=0)[0] > 0.5 > null.mean(axis=0)[1]
    else:
        np.testing.assert_allclose(null.mean(axis=0), [grey] * 3, atol=0.02)
        texts = {t.get_text() for t in ax.texts}
        assert 'null' in texts


def test_the_legend_says_which_is_which(figure):
    (legend,) = figure.legends
    assert [t.get_text() for t in legend.get_texts()] == [EMPTY_LABEL, NULL_LABEL]
    assert 'never settled' in NULL_LABEL and 'no scenario' in EMPTY_LABEL


def test_write_maps_saves_the_same_figure(tmp_path):
    (path,) = write_maps(_table(), SPEC, tmp_path)
    assert path.endswith('map_mu_force.png') or path.endswith('map_force_mu.png')
    with open(path, 'rb') as fh:
        assert fh.read(8) == b'\x89PNG\r\n\x1a\n'
