"""Figures of the design review (paper Fig. 12-20), drawn with matplotlib (Agg).

Each function takes the study's typed results (`flexsat.aocs.results`) and returns a
`matplotlib.figure.Figure`; `flexsat.report` saves them as PNG. The figures draw what the
study computed: its axis loops, closed loops, the roll-off templates the synthesis used,
its time responses and mu curves; frequency responses of those systems are evaluated
with `flexsat.lti.freqresp` (accurate on the avionics plants), nothing is rebuilt.
"""

from __future__ import annotations

import math

import matplotlib

matplotlib.use("Agg")

import control  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from flexsat.aocs.results import DesignResult, RobustnessAnalysis  # noqa: E402
from flexsat.lti.freqresp import freqresp  # noqa: E402

__all__ = ["nichols_figure", "controller_bode_figure", "time_response_figure", "mu_figure",
           "mu_lower_figure", "sensitivity_figure", "nichols_data", "template_data"]

AXES = ("X", "Y", "Z")


def _grid(lo: float = -3, hi: float = 3.5, n: int = 3000,
          sys: control.StateSpace | None = None) -> np.ndarray:
    """Return a log grid, densified around the lightly damped poles of ``sys``.

    Their loops in a Nichols chart are only a few ``xi w`` wide.
    """
    w = np.logspace(lo, hi, n)
    if sys is not None and sys.nstates:
        poles = np.linalg.eigvals(sys.A)
        poles = poles[(poles.imag > 10**lo) & (poles.imag < 10**hi)]
        width = np.maximum(np.abs(poles.real), 1e-6 * np.abs(poles.imag))
        offsets = np.linspace(-6, 6, 61)
        extra = (poles.imag[:, None] + width[:, None] * offsets[None, :]).ravel()
        w = np.unique(np.concatenate([w, extra[extra > 0]]))
    return w



def nichols_data(design: DesignResult, omega: np.ndarray | None = None) -> list[dict]:
    """Return the curves of the Nichols chart of a design, per axis.

    Parameters
    ----------
    design : DesignResult
        The design (its ``axis_loops``).
    omega : ndarray, optional
        Frequency grid (rad/s); default a log grid densified around the loop's poles.

    Returns
    -------
    list of dict
        Per axis: ``omega``, ``gain_db``, ``phase_deg`` (continuous, shifted by a multiple
        of 360 deg so that the gain crossover sits in ``(-540, 180]``).
    """
    out = []
    for ax in design.axis_loops:
        w = _grid(sys=ax.loop) if omega is None else np.asarray(omega, float)
        resp = freqresp(ax.loop, w)[:, 0, 0]
        gain = 20 * np.log10(np.abs(resp))
        phase = np.degrees(np.unwrap(np.angle(resp)))
        k = np.round((phase[np.argmin(np.abs(gain))] + 180.0) / 360.0)
        out.append({"omega": w, "gain_db": gain, "phase_deg": phase - 360.0 * k})
    return out


def nichols_figure(design: DesignResult, title: str, omega: np.ndarray | None = None) -> Figure:
    """Nichols chart of the three axis loops with the margins marked (Fig. 12, 14).

    The critical points ``(-180 + 360 k deg, 0 dB)`` are drawn over the whole phase range
    of the curves (a conditionally stable loop winds around several of them).

    Parameters
    ----------
    design : DesignResult
        The design (its ``axis_loops`` and their margins).
    title : str
        Figure title.
    omega : ndarray, optional
        Frequency grid (rad/s).

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig, axs = plt.subplots(1, 3, figsize=(14, 4.6), sharey=True)
    for ax, loop, curve, name in zip(axs, design.axis_loops, nichols_data(design, omega), AXES,
                                     strict=True):
        gain, phase = curve["gain_db"], curve["phase_deg"]
        ax.plot(phase, gain, lw=1.2)
        lo = min(-720.0, 360.0 * math.floor((np.nanmin(phase) + 180.0) / 360.0) - 180.0)
        hi = max(180.0, np.nanmax(phase) + 10.0)
        crit = np.arange(-180.0 + 360.0 * math.ceil((lo + 180.0) / 360.0), hi + 1e-9, 360.0)
        ax.plot(crit, np.zeros_like(crit), "r+", ms=12, mew=2, label="critical points")
        for tgt in crit:
            ax.axvline(tgt, color="0.85", lw=0.8, zorder=0)
        ax.axhline(0, color="0.85", lw=0.8, zorder=0)
        m = loop.margins
        gm, pm = m.gain_margin_db, m.phase_margin_deg
        gm_text = f"GM {gm:.1f} dB at {m.phase_crossover:.3g} rad/s" if math.isfinite(gm) \
            else "GM inf"
        pm_text = f"PM {pm:.1f} deg at {m.gain_crossover:.3g} rad/s" if math.isfinite(pm) \
            else "PM inf"
        flag = " (crossover on a flexible mode)" if loop.crossover_modes else ""
        ax.set_title(f"{name} axis: {gm_text}\n{pm_text}{flag}", fontsize=9)
        ax.set_xlabel("phase (deg)")
        ax.set_xlim(lo - 20.0, hi)
        ax.set_ylim(max(-80, gain.min() - 5), min(80, gain.max() + 5))
        ax.grid(alpha=0.3)
    axs[0].set_ylabel("gain (dB)")
    axs[0].legend(fontsize=8, loc="lower left")
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def template_data(design: DesignResult, omega: np.ndarray) -> list[np.ndarray] | None:
    """Return ``|Wu(j omega)|`` of the templates a design was tuned against, per axis.

    Parameters
    ----------
    design : DesignResult
        The design (its ``templates``, the very objects its roll-off channels came from).
    omega : ndarray
        Frequencies (rad/s).

    Returns
    -------
    list of ndarray or None
        Per axis, shape ``(2, len(omega))`` (attitude, rate input); None without roll-off.
    """
    if not design.templates:
        return None
    return [np.abs(t.response(omega)) for t in design.templates]


def controller_bode_figure(designs: list[DesignResult], title: str,
                           templates_of: DesignResult | None = None) -> Figure:
    """Bode magnitude of each axis controller, with and without roll-off (Fig. 15-17).

    Parameters
    ----------
    designs : list of DesignResult
        Designs with a controller (3 x 6, block diagonal ``[theta_i, omega_i] -> u_i``).
    title : str
        Figure title.
    templates_of : DesignResult, optional
        The design whose roll-off templates ``Wu`` are drawn dashed (those it was tuned
        against, with its own ``K_I``).

    Returns
    -------
    matplotlib.figure.Figure
    """
    w = _grid(-3, 4)
    fig, axs = plt.subplots(2, 3, figsize=(14, 6.5), sharex=True)
    for d in designs:
        resp = freqresp(d.controller, w)
        for i in range(3):
            for row, (col, what) in enumerate(((2 * i, "attitude"), (2 * i + 1, "rate"))):
                axs[row, i].loglog(w, np.abs(resp[:, i, col]), label=d.name)
                axs[row, i].set_title(f"{AXES[i]} axis, {what} input")
    mags = template_data(templates_of, w) if templates_of is not None else None
    if mags is not None:
        for i, mag in enumerate(mags):
            for row in range(2):
                axs[row, i].loglog(w, mag[row], "k--", lw=1,
                                   label=f"template Wu ({templates_of.name})")
    for ax in axs.flat:
        ax.grid(alpha=0.3, which="both")
    for ax in axs[1]:
        ax.set_xlabel("frequency (rad/s)")
    axs[0, 0].set_ylabel("|K| (N m / rad)")
    axs[1, 0].set_ylabel("|K| (N m s / rad)")
    axs[0, 0].legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def time_response_figure(designs: list[DesignResult], title: str) -> Figure:
    """Attitude, control torque and wheel momentum per axis (Fig. 13, 18).

    Parameters
    ----------
    designs : list of DesignResult
        Designs with a ``response`` (attitude in deg, then torques in N m).
    title : str
        Figure title.

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig, axs = plt.subplots(3, 3, figsize=(15, 8.5), sharex=True)
    for d in designs:
        r = d.response
        t = r.data.time
        for i in range(3):
            axs[0, i].plot(t, r.data.outputs[i], lw=1.0, label=d.name)
            axs[1, i].plot(t, r.data.outputs[3 + i], lw=1.0, label=d.name)
            axs[2, i].plot(t, r.wheel_momentum[i], lw=1.0, label=d.name)
    for i in range(3):
        axs[0, i].set_title(f"{AXES[i]} axis")
        axs[2, i].set_xlabel("time (s)")
    for row, label in enumerate(("attitude (deg)", "control torque (N m)",
                                 "wheel momentum (N m s)")):
        axs[row, 0].set_ylabel(label)
    for ax in axs.flat:
        ax.grid(alpha=0.3)
    axs[0, 0].legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def mu_figure(analyses: list[RobustnessAnalysis], title: str) -> Figure:
    """Bounds of mu over frequency, one pair of curves per analysis (Fig. 19, 20).

    An analysis whose goal was disproved (``lower_bound_is_unrefined``) has its lower
    bound only: its upper bounds were left unrefined once the decision was taken. The
    upper bound is drawn solid through its converged points and dotted through all of
    them (``mu.upper_converged``): where a solve stopped at the level the decision
    needed, the bound holds but mu may lie far below it.

    Parameters
    ----------
    analyses : list of RobustnessAnalysis
        The analyses (their ``mu`` curves).
    title : str
        Figure title.

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig, ax = plt.subplots(figsize=(10, 4.8))
    for a in analyses:
        mu = a.mu
        if mu.omega.size == 0:
            continue
        pos = mu.omega > 0
        name = a.label if a.box_scale == 1.0 else f"{a.label} [box x{a.box_scale:.3g}]"
        if a.lower_bound_is_unrefined:
            # the goal was disproved: its upper bounds are valid but unrefined (a few
            # iterations each, up to ten times mu), and set no decision: not drawn
            ax.semilogx(mu.omega[pos], mu.lower[pos], "--", lw=1.2,
                        label=f"{name}: lower (upper not refined: goal disproved)")
            continue
        conv = (np.ones(mu.omega.size, dtype=bool) if mu.upper_converged is None
                else np.asarray(mu.upper_converged, dtype=bool))
        if conv[pos].all():
            (line,) = ax.semilogx(mu.omega[pos], mu.upper[pos], lw=1.2,
                                  label=f"{name}: upper")
        else:
            (line,) = ax.semilogx(mu.omega[pos], mu.upper[pos], ":", lw=1.0,
                                  label=f"{name}: upper (dotted: certificate only)")
            if conv[pos].any():
                ax.semilogx(mu.omega[pos], np.where(conv[pos], mu.upper[pos], np.nan),
                            lw=1.2, color=line.get_color(), marker=".", ms=3,
                            label=f"{name}: upper, converged")
        ax.semilogx(mu.omega[pos], mu.lower[pos], "--", lw=1.2, color=line.get_color(),
                    label=f"{name}: lower")
    ax.axhline(1.0, color="r", lw=0.8)
    ax.set_xlabel("frequency (rad/s)")
    ax.set_ylabel("mu")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    ax.set_title(title)
    fig.tight_layout()
    return fig


def mu_lower_figure(before: RobustnessAnalysis, after: list[RobustnessAnalysis],
                    title: str) -> Figure:
    """Draw the mu lower bound before and after the worst-case redesign (Fig. 19, 20).

    Left: the analysis whose verified worst case entered the redesign (Fig. 19: above 1
    where a destabilising perturbation inside the box was found); right: the analyses of
    the redesigned controllers on the same box (Fig. 20). Each curve is the verified
    lower bound the study computed (0 where none was verified at that frequency), with
    its peak marked; both panels share the mu axis.

    Parameters
    ----------
    before : RobustnessAnalysis
        The analysis of the design that failed.
    after : list of RobustnessAnalysis
        The analyses of the redesigns.
    title : str
        Figure title.

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.4), sharey=True)
    panels = ((axes[0], [before], "Fig. 19: before the redesign"),
              (axes[1], after, "Fig. 20: after the worst-case redesign"))
    for ax, analyses, head in panels:
        for a in analyses:
            mu = a.mu
            pos = mu.omega > 0
            if not np.any(pos):
                continue
            w, low = mu.omega[pos], mu.lower[pos]
            (line,) = ax.semilogx(w, low, lw=1.3, label=f"{a.label} (box x{a.box_scale:.3g})")
            k = int(np.argmax(low))
            ax.plot(w[k], low[k], "o", color=line.get_color(), ms=5)
            ax.annotate(f"{low[k]:.3g} at {w[k]:.4g} rad/s", (w[k], low[k]),
                        textcoords="offset points", xytext=(6, 6), fontsize=8)
        ax.axhline(1.0, color="r", lw=0.8)
        ax.set_xlabel("frequency (rad/s)")
        ax.set_title(head, fontsize=10)
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=8, loc="upper left")
    axes[0].set_ylabel("mu lower bound")
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def sensitivity_figure(design: DesignResult, title: str) -> Figure:
    """Weighted acceleration sensitivity ``Wq S_a`` per axis against the level 1 (eq. 21).

    Draws the diagonal entries ``|(Wq S_a)_ii|`` and the largest singular value of the
    whole performance channel (whose peak is the channel norm) of the closed loop the
    study checked.

    Parameters
    ----------
    design : DesignResult
        The design (its ``closed_loops["performance"]`` and ``specs``).
    title : str
        Figure title.

    Returns
    -------
    matplotlib.figure.Figure
    """
    cl = design.closed_loops["performance"]
    prob = next(p for p in design.problems if p.name == "performance")
    ins, outs = prob.channels[0]
    w = _grid(-3, 3, sys=cl)
    resp = freqresp(cl, w)[:, outs][:, :, ins]
    sv = np.linalg.svd(resp, compute_uv=False)[:, 0]
    fig, axs = plt.subplots(1, 3, figsize=(14, 4), sharey=True)
    for i in range(3):
        axs[i].semilogx(w, 20 * np.log10(np.abs(resp[:, i, i])), label=f"|(Wq S_a)_{i}{i}|")
        axs[i].semilogx(w, 20 * np.log10(sv), ":", color="0.4", lw=1,
                        label="largest singular value")
    for i, ax in enumerate(axs):
        ax.axhline(0, color="r", lw=0.8)
        ax.axvline(design.specs[i].bandwidth, color="0.6", lw=0.8, ls=":")
        ax.set_title(f"{AXES[i]} axis: |Wq S_a| (dB)")
        ax.set_xlabel("frequency (rad/s)")
        ax.grid(alpha=0.3, which="both")
    axs[0].legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    return fig
