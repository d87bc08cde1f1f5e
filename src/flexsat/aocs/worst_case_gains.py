"""Worst-case value of every channel a design was tuned for, over the uncertainty box.

For the performance channel(s) of the disturbance-rejection problem, `flexsat.wcgain`
on the uncertain closed loop of the design (`flexsat.aocs.worst_case.
uncertain_closed_loop`, the same LFR `flexsat.robstab` analyses): certified bounds, the
verified worst-case parameters (normalised and physical) and the critical frequency.
The roll-off channels (paper Fig. 9) weigh the controller alone against its templates:
they do not depend on the spacecraft's parameters, so their worst case is their nominal
value (reported as such).
"""

from __future__ import annotations

import time
import warnings
from typing import Any

import numpy as np

__all__ = ["study_channel_gains", "worst_case_channel_gains"]


def _pieces(result_or_pieces: Any, design: str | None):
    obj = result_or_pieces
    if all(hasattr(obj, a) for a in ("spacecraft", "designs", "specs", "config")):
        d = obj.design(design)
        design = d.name
        specs = d.specs
        return (obj.spacecraft, d.controller, specs, obj.config.avionics.build(),
                dict(d.channel_norms), design)
    if isinstance(obj, dict):
        missing = [k for k in ("spacecraft", "controller", "specs", "avionics") if k not in obj]
        if missing:
            raise ValueError(f"result_or_pieces: missing {missing}")
        return (obj["spacecraft"], obj["controller"], obj["specs"], obj["avionics"],
                dict(obj.get("channel_norms", {})), design or obj.get("design", "design"))
    raise TypeError("result_or_pieces: expected a StudyResult or a dict with spacecraft, "
                    "controller, specs and avionics")


def worst_case_channel_gains(result_or_pieces: Any, design: str | None = None, *,
                             box_scale: float = 1.0, **options: Any) -> dict:
    """Worst-case gain bounds and parameters of each channel of a design.

    Parameters
    ----------
    result_or_pieces : StudyResult or dict
        A study result, or ``{"spacecraft", "controller", "specs", "avionics"}`` (and
        optionally ``channel_norms``: the design's nominal norms by channel name, whose
        roll-off entries are reported as parameter-independent).
    design : str, optional
        Design of the study (default ``"challenging"``, else ``"nominal"``).
    box_scale : float, optional
        Scale of the parameter box (``robustness.box_scale`` of the study; the worst-case
        parameters are normalised to the widened box, their physical values are exact).
    **options
        Passed to `flexsat.wcgain` (``tol``, ``gap``, ``npts``, ``max_points``, ``seed``,
        ``branch``, ``bands``, ``workers``, ``client``, ``scheduler``).

    Returns
    -------
    dict
        ``{channel: entry}``; an entry has ``nominal``, ``lower``, ``upper``,
        ``certified``, ``critical_frequency``, ``worst_case`` (normalised parameters by
        name), ``worst_case_values`` (physical), ``depends_on_parameters``, ``message``
        and ``time_s``.

    Raises
    ------
    TypeError, ValueError
        If the input is not a study result or the pieces, the design is unknown, or the
        spacecraft has no uncertainty set.
    """
    from flexsat import angular_model
    from flexsat.aocs.problems import disturbance_rejection_problem
    from flexsat.aocs.worst_case import uncertain_closed_loop
    from flexsat.robust.wcgain import wcgain
    from flexsat.spacecraft.uncertainty import uncertain_parameters

    sc, k, specs, avionics, norms, design = _pieces(result_or_pieces, design)
    if not sc.uncertainty:
        raise ValueError("result_or_pieces: the spacecraft has no uncertainty set")
    params = {p.name: p for p in uncertain_parameters(sc)}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        prob = disturbance_rejection_problem(angular_model(sc), specs, avionics)
    cl, blocks = uncertain_closed_loop(sc, k, specs, avionics, box_scale)
    out: dict = {}
    for c, (ins, outs) in enumerate(prob.channels):
        name = ("performance" if len(prob.channels) == 1
                else f"performance[{prob.channel_name(c)}]")
        t0 = time.perf_counter()
        res = wcgain((cl, blocks), inputs=list(ins), outputs=list(outs), **options)
        values = {n: params[n].value(box_scale * v) for n, v in res.worst_case.items()}
        out[name] = {"nominal": res.nominal, "lower": res.lower, "upper": res.upper,
                     "certified": res.certified,
                     "critical_frequency": res.critical_frequency,
                     "worst_case": res.worst_case, "worst_case_values": values,
                     "depends_on_parameters": True, "message": res.message,
                     "time_s": round(time.perf_counter() - t0, 3)}
    for name, value in norms.items():
        if name.startswith("rolloff"):
            v = float(value)
            out[name] = {"nominal": v, "lower": v, "upper": v, "certified": True,
                         "critical_frequency": float("nan"), "worst_case": {},
                         "worst_case_values": {}, "depends_on_parameters": False,
                         "message": "roll-off templates weigh the controller alone: "
                                    "independent of the spacecraft's parameters",
                         "time_s": 0.0}
    return {k2: _plain(v) for k2, v in out.items()}


def study_channel_gains(pieces: dict, design: str, robustness: Any,
                        client: Any = None) -> dict:
    """Worst-case channel gains of a study's design with its ``[robustness]`` settings.

    Parameters
    ----------
    pieces : dict
        ``{"spacecraft", "controller", "specs", "avionics", "channel_norms"}`` of the
        design (as :func:`worst_case_channel_gains`).
    design : str
        Name of the design (reported).
    robustness : RobustnessConfig
        The study's ``[robustness]`` table: ``box_scale``, ``wcgain_branch`` and
        ``wcgain_bands`` (the ``branch`` and ``bands`` of `flexsat.wcgain`) are used.
    client : dask.distributed.Client, optional
        The study's cluster: the lower bounds' local searches (and the bands) run on it.

    Returns
    -------
    dict
        As :func:`worst_case_channel_gains`.
    """
    return worst_case_channel_gains(pieces, design, box_scale=robustness.box_scale,
                                    branch=robustness.wcgain_branch,
                                    bands=robustness.wcgain_bands, client=client)


def _plain(entry: dict) -> dict:
    """Python floats (for ``results.json``)."""
    out = {}
    for k, v in entry.items():
        if isinstance(v, np.floating | np.integer):
            v = v.item()
        out[k] = v
    return out
