"""Figures in the manner of the paper's (clamp force, voltage, current, mu estimate against
time)."""

from __future__ import annotations

import math
import textwrap
from pathlib import Path
from typing import Any, Sequence

import matplotlib

matplotlib.use('Agg')  # headless: no display on CI or a robot
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from ewb_sim.metrics import SETTLING_BAND, Trace, compute_metrics  # noqa: E402

__all__ = ['plot_run', 'run_figure', 'plot_family', 'plot_sliding_variable']

#: Characters per line of a figure's title (a scenario line is wrapped to fit the figure).
TITLE_WIDTH = 90


def run_figure(trace: Trace, title: str = '', metrics: dict[str, Any] | None = None) -> Figure:
    """The figure of :func:`plot_run` (for a caller that shows or inspects it)."""
    if metrics is None:
        metrics = compute_metrics(trace)
    fig, axes = plt.subplots(4, 1, figsize=(7.5, 9.5), sharex=True)
    t = trace.t
    ax = axes[0]
    final = float(trace.demand_N[-1]) if len(t) else math.nan
    # The band and the marker only where settling is defined: a demand that ends at a level.
    if math.isfinite(final) and final != 0 and metrics.get('demand_frequency_hz') is None:
        ax.axhspan(final * (1 - SETTLING_BAND) / 1e3, final * (1 + SETTLING_BAND) / 1e3,
                   color='tab:green', alpha=0.15, lw=0,
                   label=f'$\\pm${100 * SETTLING_BAND:g} % band')
        settling = metrics.get('settling_time_s')
        if settling is not None:
            ax.axvline(settling, color='tab:green', ls='-.', lw=1,
                       label=f'settled at {settling:.3f} s')
        else:
            ax.text(0.02, 0.9, 'never settled', transform=ax.transAxes, color='tab:red')
    ax.plot(t, trace.demand_N / 1e3, 'k--', lw=1, label='demand')
    ax.plot(t, trace.clamp_force_N / 1e3, lw=1.5, label='clamp force $F_N$')
    if trace.clamp_force_hat_N is not None:
        ax.plot(t, trace.clamp_force_hat_N / 1e3, ':', color='tab:orange', lw=1.5,
                label="$\\hat F_N$ (the law's estimate)")
    ax.set_ylabel('clamp force [kN]')
    ax.legend(loc='lower right', fontsize=8)
    axes[1].plot(t, trace.voltage_V, lw=1)
    axes[1].set_ylabel('motor voltage [V]')
    axes[2].plot(t, trace.current_A, lw=1, color='tab:purple')
    axes[2].set_ylabel('motor current [A]')
    axes[3].plot(t, trace.mu_true, 'k:', lw=1.5, label=r'$\mu_p$ (plant)')
    axes[3].plot(t, trace.mu_hat, lw=1.5, label=r'$\hat\mu$ (estimate)')
    axes[3].set_ylabel('pad friction [-]')
    axes[3].set_xlabel('time [s]')
    axes[3].legend(loc='lower right', fontsize=8)
    for a in axes:
        a.grid(True, alpha=0.3)
    if title:
        axes[0].set_title('\n'.join(textwrap.wrap(title, TITLE_WIDTH)), fontsize=9)
    fig.tight_layout()
    return fig


def plot_run(trace: Trace, path: Path, title: str = '',
             metrics: dict[str, Any] | None = None) -> None:
    """Four panels: clamp force against demand with the law's estimate F_N-hat, the +-2 % band
    and the settling time; motor voltage; motor current; mu-hat against mu_p.

    ``title`` names the scenario (``ewb_sim.summary.scenario_line``); ``metrics`` are the run's
    (:func:`~ewb_sim.metrics.compute_metrics`, computed here if not given).
    """
    fig = run_figure(trace, title, metrics)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_family(traces: Sequence[tuple[str, Trace]], path: Path, quantity: str, title: str,
                ylabel: str, true_mu: bool = False) -> None:
    """One quantity of several runs on one axis (e.g. Fig 7: force for each mu_p)."""
    fig, ax = plt.subplots(figsize=(7, 4))
    for label, trace in traces:
        scale = 1e-3 if quantity == 'clamp_force_N' else 1.0
        line, = ax.plot(trace.t, getattr(trace, quantity) * scale, lw=1.5, label=label)
        if true_mu:
            ax.plot(trace.t, trace.mu_true, ':', color=line.get_color(), lw=1.2)
    if quantity == 'clamp_force_N' and traces:
        ax.plot(traces[0][1].t, traces[0][1].demand_N * 1e-3, 'k--', lw=1, label='demand')
    ax.set_xlabel('time [s]')
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend(loc='best', fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_sliding_variable(traces: Sequence[tuple[str, Trace]], path: Path, title: str) -> None:
    """Fig 2: s(t) of the full-model SMC, consistent and inconsistent mu (symlog scale)."""
    fig, axes = plt.subplots(1, len(traces), figsize=(5 * len(traces), 3.8))
    for ax, (label, trace) in zip(np.atleast_1d(axes), traces):
        s = (trace.sliding_variable if trace.sliding_variable is not None
             else np.zeros_like(trace.t))
        ax.plot(trace.t, s, lw=1)
        ax.set_yscale('symlog', linthresh=1.0)
        ax.set_title(label, fontsize=9)
        ax.set_xlabel('time [s]')
        ax.set_ylabel(r's [m/s$^3$]')
        ax.grid(True, alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
