"""Figures in the manner of the paper's (clamp force, voltage, mu estimate against time)."""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import matplotlib

matplotlib.use('Agg')  # headless: no display on CI or a robot
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ewb_sim.metrics import Trace  # noqa: E402

__all__ = ['plot_run', 'plot_family', 'plot_sliding_variable']


def plot_run(trace: Trace, path: Path, title: str = '') -> None:
    """Three panels: clamp force against demand, voltage, mu-hat against mu_p."""
    fig, axes = plt.subplots(3, 1, figsize=(7, 7.5), sharex=True)
    t = trace.t
    axes[0].plot(t, trace.demand_N / 1e3, 'k--', lw=1, label='demand')
    axes[0].plot(t, trace.clamp_force_N / 1e3, lw=1.5, label='clamp force')
    axes[0].set_ylabel('clamp force [kN]')
    axes[0].legend(loc='lower right')
    axes[1].plot(t, trace.voltage_V, lw=1)
    axes[1].set_ylabel('motor voltage [V]')
    axes[2].plot(t, trace.mu_true, 'k:', lw=1.5, label=r'$\mu_p$ (plant)')
    axes[2].plot(t, trace.mu_hat, lw=1.5, label=r'$\hat\mu$ (estimate)')
    axes[2].set_ylabel('pad friction [-]')
    axes[2].set_xlabel('time [s]')
    axes[2].legend(loc='lower right')
    for ax in axes:
        ax.grid(True, alpha=0.3)
    if title:
        axes[0].set_title(title)
    fig.tight_layout()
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
