"""The design study description (TOML), validated before any computation starts.

A study file names the spacecraft, the avionics, the specifications of the nominal
(paper Table 3) and challenging (Table 5) designs, and the settings of the synthesis,
robustness loop and time-domain check. Every field is optional except the ones with no
sensible default; unknown fields are errors. Frequencies of the specifications are in
``frequency_unit`` (``"Hz"`` by default; the paper's Fig. 19 caption writes rad/s), and
the study reports which one was used. A bandwidth or roll-off frequency at or above the
reaction wheels' bandwidth is refused: the actuator could not follow it. A roll-off
frequency at or below the design's bandwidth is accepted with a warning (the roll-off
template then cuts the controller inside its own bandwidth: likely infeasible).
"""

from __future__ import annotations

import math
import os
import tomllib
from pathlib import Path
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from flexsat.aocs.avionics import Avionics

__all__ = ["StudyConfig", "DesignSpec", "load_study", "check_references", "StudyError"]

Positive = Annotated[float, Field(gt=0, allow_inf_nan=False)]
Triple = Annotated[list[Positive], Field(min_length=3, max_length=3)]


class StudyError(ValueError):
    """A study description is invalid (the message names the field and why)."""


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class AvionicsConfig(_Strict):
    """Table 2 bandwidths (Hz) and the filters' damping (not given by the paper).

    Parameters
    ----------
    reaction_wheels_hz, gyrometers_hz, star_trackers_hz : float
        Bandwidths (Hz).
    damping : float
        Damping ratio of the second-order filters.
    """

    reaction_wheels_hz: Positive = 100.0
    gyrometers_hz: Positive = 200.0
    star_trackers_hz: Positive = 10.0
    damping: Positive = 0.7

    def build(self) -> Avionics:
        """Return the `Avionics` of these settings."""
        return Avionics(self.reaction_wheels_hz, self.gyrometers_hz, self.star_trackers_hz,
                        self.damping)


class DesignSpec(_Strict):
    """Specifications and controller structure of one design.

    Parameters
    ----------
    bandwidth : list of 3 float
        Desired bandwidth per axis (x, y, z), in the study's ``frequency_unit``.
    damping : list of 3 float
        Desired damping ratio per axis.
    order : int
        Controller order per axis.
    low_order : int, optional
        Challenging design only: the low order shown to fail first.
    rolloff_frequency : list of 3 float, optional
        Roll-off frequency ``w_cut`` per axis (``frequency_unit``); enables the roll-off
        channels (paper Fig. 9) and a stable controller.
    """

    bandwidth: Triple
    damping: Triple = [0.7, 0.7, 0.7]
    order: Annotated[int, Field(ge=0, le=20)] = 2
    low_order: Annotated[int, Field(ge=0, le=20)] | None = None
    rolloff_frequency: Triple | None = None


class ModelConfig(_Strict):
    """Model options.

    Parameters
    ----------
    modes : dict of str to int
        Keep only the first modes of the named appendages (reduced studies, tests).
    """

    modes: dict[str, Annotated[int, Field(ge=0)]] = Field(default_factory=dict)


class SynthesisConfig(_Strict):
    """Settings of `flexsat.hinfstruct` and of the full-order reference.

    Parameters
    ----------
    starts : int
        Starts per design (the PD-based initial value, then random ones).
    seed : int
        Seed of the random starts.
    max_iterations : int
        BFGS iterations per start.
    max_time_s : float
        Time budget per design (s).
    tol_gain : float
        Stop a run when gamma decreased by less than this (relative) over 10 iterations
        (MATLAB's ``TolGain``).
    full_order : bool
        Attempt the full-order SB10AD reference.
    workers : int or None
        Run the starts of each structured design in this many processes of a local Dask
        cluster (``hinfstruct(..., workers=K)``); ``None``: serially.
    scheduler : str or None
        Address of an existing Dask scheduler to run the starts on instead
        (``"tcp://host:8786"``); not with ``workers``.
    """

    starts: Annotated[int, Field(ge=1, le=100)] = 3
    seed: int = 0
    max_iterations: Annotated[int, Field(ge=1)] = 200
    max_time_s: Positive = 120.0
    tol_gain: Annotated[float, Field(ge=0.0, lt=1.0)] = 1e-3
    full_order: bool = True
    workers: Annotated[int, Field(ge=1)] | None = None
    scheduler: Annotated[str, Field(min_length=1)] | None = None

    @model_validator(mode="after")
    def _one_engine(self):
        if self.workers not in (None, 1) and self.scheduler is not None:
            raise ValueError("give workers or scheduler, not both")
        return self


class RobustnessConfig(_Strict):
    """Settings of the worst-case loop (paper Fig. 10, section IV.C).

    Parameters
    ----------
    enabled : bool
        Run mu-analysis and the worst-case redesigns.
    max_redesigns : int
        Bound on the worst-case redesign iterations.
    frequency_points : int
        Initial log grid of `flexsat.robstab` (pole frequencies are added).
    max_points : int
        Bound on the frequencies `flexsat.robstab` may evaluate (refinement and
        certification of intervals).
    worst_case_gains : bool
        Also compute, for the final design(s), the worst-case value over the box of every
        channel they were tuned for (`flexsat.wcgain`; costly on large Delta blocks: about
        20 min on spacecraft A's 152 channels on this project's 2-core machine).
    wcgain_branch : int
        ``branch`` of `flexsat.wcgain` for those worst-case gains: the largest number of
        sub-boxes of the parameter box per frequency in its branch and bound, >= 0 (0:
        none). Tightens the upper bound where the scalings of the whole box are
        conservative (spacecraft A's challenging loop: upper / lower 1.03 with 16, 67 without).
    wcgain_bands : int
        ``bands`` of `flexsat.wcgain` for those worst-case gains, >= 1: the frequency
        sweep in this many bands, run on the study's cluster when it has one (the result
        depends on the bands, not on the workers; 1: one sweep).
    box_scale : float
        Scale of the uncertainty box analysed, > 0: parameters range over ``nominal +-
        box_scale * radius`` (1: the description's box). A value above 1 widens the box
        until a design fails, to exercise the worst-case redesign (Fig. 10); the report
        states it.
    widen_box : bool
        When the final design is proven robustly stable on the analysed box, widen the
        box to ``widen_factor`` times the scale of its verified destabilising
        perturbation (the margin's upper bound), where that perturbation lies inside and
        the design fails, and run the worst-case loop there (paper Fig. 10). The wider
        box is derived exactly (``mu(c M) = c mu(M)``), not re-analysed; it must stay
        physical. The report states the box of every analysis.
    widen_factor : float
        Margin of the widened box beyond the destabilising scale, in ``(1, 2]``.
    """

    enabled: bool = True
    max_redesigns: Annotated[int, Field(ge=0, le=10)] = 2
    frequency_points: Annotated[int, Field(ge=5, le=2000)] = 60
    max_points: Annotated[int, Field(ge=10, le=5000)] = 400
    box_scale: Annotated[float, Field(gt=0.0, le=100.0)] = 1.0
    worst_case_gains: bool = False
    wcgain_branch: Annotated[int, Field(ge=0)] = 0
    wcgain_bands: Annotated[int, Field(ge=1, le=64)] = 1
    widen_box: bool = False
    widen_factor: Annotated[float, Field(gt=1.0, le=2.0)] = 1.05


class TimeDomainConfig(_Strict):
    """The time-domain check of paper Fig. 13 and 18.

    Parameters
    ----------
    initial_error_deg : float
        Initial attitude error on every axis.
    torque_nm, torque_start_s, torque_duration_s : float
        Torque pulse.
    torque_axis : {'x', 'y', 'z'}
        Axis of the pulse.
    duration_s, step_s : float
        Simulated time and step.
    """

    initial_error_deg: float = 1.0
    torque_nm: float = 5.0
    torque_axis: Literal["x", "y", "z"] = "x"
    torque_start_s: Annotated[float, Field(ge=0)] = 80.0
    torque_duration_s: Positive = 1.0
    duration_s: Positive = 150.0
    step_s: Positive = 0.005


class StudyConfig(_Strict):
    """A design study (module docstring).

    Parameters
    ----------
    name : str
        Title of the study.
    spacecraft : str
        ``"benchmark"`` (the embedded spacecraft A) or a description file, relative to
        the study file.
    frequency_unit : {'Hz', 'rad/s'}
        Unit of ``bandwidth`` and ``rolloff_frequency``.
    model, avionics, nominal, challenging, synthesis, robustness, time_domain
        The sections (see their classes).
    """

    name: str = "design study"
    spacecraft: str = "benchmark"
    frequency_unit: Literal["Hz", "rad/s"] = "Hz"
    model: ModelConfig = ModelConfig()
    avionics: AvionicsConfig = AvionicsConfig()
    nominal: DesignSpec
    challenging: DesignSpec | None = None
    synthesis: SynthesisConfig = SynthesisConfig()
    robustness: RobustnessConfig = RobustnessConfig()
    time_domain: TimeDomainConfig = TimeDomainConfig()

    def to_rad_s(self, values: list[float]) -> list[float]:
        """Convert frequencies of the study's unit to rad/s."""
        k = 2 * math.pi if self.frequency_unit == "Hz" else 1.0
        return [k * v for v in values]

    @model_validator(mode="after")
    def _below_actuators(self) -> StudyConfig:
        limit = 2 * math.pi * self.avionics.reaction_wheels_hz
        for section in ("nominal", "challenging"):
            spec = getattr(self, section)
            if spec is None:
                continue
            for field in ("bandwidth", "rolloff_frequency"):
                values = getattr(spec, field)
                if values is None:
                    continue
                for axis, v in zip("xyz", self.to_rad_s(values), strict=True):
                    if v >= limit:
                        raise ValueError(
                            f"{section}.{field} ({axis} axis) is {v / (2 * math.pi):g} Hz, "
                            f"at or above the reaction wheels' bandwidth "
                            f"{self.avionics.reaction_wheels_hz:g} Hz"
                        )
        return self

    @model_validator(mode="after")
    def _rolloff_above_bandwidth(self) -> StudyConfig:
        from flexsat._warn import warn_from_caller

        for section in ("nominal", "challenging"):
            spec = getattr(self, section)
            if spec is None or spec.rolloff_frequency is None:
                continue
            for axis, w, cut in zip("xyz", spec.bandwidth, spec.rolloff_frequency,
                                    strict=True):
                if cut <= w:
                    warn_from_caller(
                        f"{section}.rolloff_frequency ({axis} axis) is {cut:g} "
                        f"{self.frequency_unit}, not above the bandwidth {w:g} "
                        f"{self.frequency_unit}: the roll-off template cuts the "
                        "controller inside its own bandwidth (likely infeasible)"
                    )
        return self


def load_study(path: str | os.PathLike) -> tuple[StudyConfig, Path]:
    """Read and validate a study file.

    Parameters
    ----------
    path : str or path-like
        TOML study description.

    Returns
    -------
    config : StudyConfig
        The validated study.
    base : Path
        Folder the relative paths of the study are resolved against.

    Raises
    ------
    FileNotFoundError
        If the file is missing.
    StudyError
        If it does not parse or a field is invalid (the message names the field).
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"study file not found: {path}")
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise StudyError(f"{path}: cannot parse TOML: {exc}") from exc
    config = validate_study(data, source=str(path))
    check_references(config, path)
    return config, path.parent


def check_references(config: StudyConfig, path: str | os.PathLike) -> None:
    """Check what a study refers to: its spacecraft file and the appendages in ``model``.

    Loads the spacecraft (``"benchmark"`` or a file relative to the study) and applies
    ``model.modes`` to it, so that a bad reference fails at load time with the study file
    and the field named, before any computation.

    Parameters
    ----------
    config : StudyConfig
        The validated study.
    path : str or path-like
        The study file (relative paths are resolved against its folder).

    Raises
    ------
    StudyError
        If the spacecraft file is missing or invalid, or ``model.modes`` names an
        appendage that does not exist or asks for more modes than it has.
    """
    import warnings

    from flexsat._errors import validation_lines
    from flexsat.aocs.study import truncate_modes
    from flexsat.examples import benchmark_spacecraft
    from flexsat.spacecraft.description import load_spacecraft
    from flexsat.spacecraft.uncertainty import scaled_box

    path = Path(path)
    with warnings.catch_warnings():  # the study warns when it loads the model itself
        warnings.simplefilter("ignore", UserWarning)
        if config.spacecraft == "benchmark":
            if not config.model.modes and config.robustness.box_scale == 1.0:
                return
            sc = benchmark_spacecraft()
        else:
            target = path.parent / config.spacecraft
            try:
                sc = load_spacecraft(target)
            except FileNotFoundError:
                raise StudyError(f"{path}: spacecraft: file not found: {target}") from None
            except ValueError as exc:
                lines = [f"{path}: spacecraft = {config.spacecraft!r}: invalid spacecraft "
                         f"description {target}", *(f"  {x}" for x in validation_lines(exc))]
                raise StudyError("\n".join(lines)) from None
        if config.model.modes:
            try:
                truncate_modes(sc, config.model.modes)
            except ValueError as exc:
                lines = validation_lines(exc)
                raise StudyError("\n".join([f"{path}: {lines[0]}", *lines[1:]])) from None
        scale = config.robustness.box_scale
        if scale != 1.0 and config.robustness.enabled:
            if not sc.uncertainty:
                raise StudyError(f"{path}: robustness.box_scale = {scale:g}: the spacecraft "
                                 "has no uncertainty section to widen")
            try:
                scaled_box(sc, scale)
            except ValueError as exc:
                lines = validation_lines(exc)
                raise StudyError("\n".join([
                    f"{path}: robustness.box_scale = {scale:g}: the widened box is not "
                    "physical", *(f"  {x}" for x in lines)])) from None


def validate_study(data: dict, source: str = "study") -> StudyConfig:
    """Validate study data (a dict), raising `StudyError` with every problem listed.

    Parameters
    ----------
    data : dict
        Parsed study description.
    source : str, optional
        Name used in the error message.

    Returns
    -------
    StudyConfig
        The validated study.
    """
    try:
        return StudyConfig.model_validate(data)
    except ValidationError as exc:
        lines = [f"{source}: invalid study description"]
        for err in exc.errors():
            loc = ".".join(str(p) for p in err["loc"]) or "(top level)"
            msg = err["msg"]
            if err["type"] in ("too_short", "too_long") and loc.endswith(
                    ("bandwidth", "damping", "rolloff_frequency")):
                msg = "needs 3 values, one per axis (x, y, z)"
            lines.append(f"  {loc}: {msg}")
        raise StudyError("\n".join(lines)) from None
