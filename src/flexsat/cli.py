"""The ``flexsat`` command line (typer)."""

from __future__ import annotations

import json
import os
import tempfile
import warnings
from pathlib import Path
from typing import Annotated

import click
import typer
from rich import box
from rich.console import Console
from rich.markup import escape
from rich.table import Table
from typer.core import TyperGroup


def _error_text(exc: Exception) -> str:
    """Return the message of a failed command: the file and the field, no traceback."""
    from flexsat._errors import validation_lines

    notes = list(getattr(exc, "__notes__", []))
    lines = validation_lines(exc)
    if hasattr(exc, "errors"):  # a pydantic ValidationError: name what was invalid
        source = next((n.removeprefix("file: ") for n in notes if n.startswith("file: ")),
                      None)
        notes = [n for n in notes if not n.startswith("file: ")]
        head = f"invalid {str(getattr(exc, 'title', 'input')).lower()} description"
        lines = [f"{source}: {head}" if source else head, *(f"  {x}" for x in lines)]
    elif not (type(exc) in (ValueError, TypeError, FileNotFoundError)
              or type(exc).__module__.startswith("flexsat")):
        lines[0] = f"{type(exc).__name__}: {lines[0]}"  # unexpected: say what failed
    return "\n".join([*lines, *notes])


class _CleanErrors(TyperGroup):
    """Run every command (present and future) with clean errors and readable warnings.

    An exception escaping a command prints ``error: <message>`` (file and field named,
    see `_error_text`) and exits with status 2; ``flexsat --debug <command>`` re-raises
    it with its traceback. Python warnings are printed once each as ``warning: ...``.
    """

    def invoke(self, ctx: click.Context):  # noqa: D102 - click's hook
        seen: set[str] = set()

        def show(message, category, filename, lineno, file=None, line=None):
            text = str(message)
            if text not in seen:
                seen.add(text)
                err_console.print(f"[yellow]warning:[/] {escape(text)}")

        try:
            with warnings.catch_warnings():
                warnings.showwarning = show
                return super().invoke(ctx)
        except (click.exceptions.ClickException, click.exceptions.Exit,
                click.exceptions.Abort, typer.Exit):
            raise  # typer >= 0.20 has its own Exit (not click's): a help or exit code
        except Exception as exc:
            if ctx.params.get("debug"):
                raise
            err_console.print(f"[bold red]error:[/] {escape(_error_text(exc))}")
            err_console.print("(run `flexsat --debug ...` for the traceback)", style="dim")
            raise typer.Exit(code=2) from None


app = typer.Typer(
    cls=_CleanErrors,
    help="flexsat: robust attitude control of spacecraft with flexible appendages.",
    no_args_is_help=True,
    add_completion=False,
)
console = Console()
err_console = Console(stderr=True, soft_wrap=True)


@app.callback()
def _main(
    debug: Annotated[
        bool, typer.Option("--debug", help="Show the traceback of an error.")
    ] = False,
) -> None:
    """flexsat: robust attitude control of spacecraft with flexible appendages."""


def _fail(message: str) -> None:
    err_console.print(f"[bold red]error:[/] {escape(message)}")
    raise typer.Exit(code=2)


def _load(path: Path):
    import flexsat

    return flexsat.load_spacecraft(path)  # errors: _CleanErrors


def _print_summary(summary: dict) -> None:
    console.print(f"[bold]{summary['name']}[/]")
    console.print(
        f"total mass {summary['total_mass_kg']:.3f} kg, centre of gravity (GFF) "
        + ", ".join(f"{x:+.4f}" for x in summary["center_of_gravity_gff_m"]) + " m"
    )
    inertia = np.asarray(summary["inertia_at_cog_kgm2"])
    console.print("inertia at the centre of gravity (kg m^2):")
    for row in inertia:
        console.print("  " + "  ".join(f"{x:12.4f}" for x in row))
    # two narrow tables rather than one of 11 columns: readable on an 80-column terminal
    table = Table(title="appendages", box=box.SIMPLE_HEAD)
    for col in ("name", "kind", "mass kg", "modes", "f range Hz"):
        table.add_column(col, no_wrap=True, justify="left" if col in ("name", "kind")
                         else "right")
    dofs = ("x", "y", "z", "rx", "ry", "rz")
    fractions = Table(title="effective-mass fractions m_eff", box=box.SIMPLE_HEAD)
    fractions.add_column("name", no_wrap=True)
    for dof in dofs:
        fractions.add_column(dof, justify="right", no_wrap=True)
    for a in summary["appendages"]:
        fr = a.get("frequency_range_hz")
        eff = a.get("effective_mass_fractions", {})
        table.add_row(a["name"], a["kind"], f"{a['mass_kg']:.3f}", str(a["n_modes"]),
                      f"{fr[0]:.3f}-{fr[1]:.3f}" if fr else "-")
        fractions.add_row(a["name"], *(f"{eff[d]:.3f}" if d in eff else "-" for d in dofs))
    console.print(table)
    console.print(fractions)
    console.print("m_eff: effective-mass fraction of the modes per direction, sum L_kj^2 / D_P,jj")
    m = summary["model"]
    console.print(
        f"inverse dynamic model: {m['states']} states ({m['n_modes']} modes), "
        f"{len(m['inputs'])} inputs, {len(m['outputs'])} outputs"
    )
    console.print(f"  inputs:  {', '.join(m['inputs'])}")
    console.print(f"  outputs: {', '.join(m['outputs'])}")
    ff = m["free_free_frequencies_hz"]
    console.print("  first free-free modes (Hz): " + ", ".join(f"{f:.3f}" for f in ff[:6]))
    unc = summary.get("uncertainty")
    if unc:
        console.print(
            f"uncertain angular model (LFR): {unc['parameters']} parameters, Delta "
            f"{unc['delta_size']} x {unc['delta_size']}, {unc['states']} states"
        )
        groups: dict[str, list[int]] = {}
        for name, r in unc["repetitions"].items():
            groups.setdefault(name.split("[")[0], []).append(r)
        table = Table(title="repetitions in Delta, per parameter")
        for col in ("parameter", "count", "repetitions each", "total"):
            table.add_column(col)
        for name, reps in groups.items():
            each = sorted(set(reps))
            table.add_row(name, str(len(reps)), "/".join(map(str, each)), str(sum(reps)))
        console.print(table)
        for w in unc["warnings"]:
            console.print(f"[yellow]warning:[/] {w}")


def _export(sys, path: Path) -> None:
    data = {
        "A": sys.A, "B": sys.B, "C": sys.C, "D": sys.D,
        "inputs": np.array(sys.input_labels), "outputs": np.array(sys.output_labels),
        "states": np.array(sys.state_labels),
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    suffix = path.suffix.lower()
    if suffix not in (".npz", ".json"):
        _fail(f"--export: unsupported suffix {suffix!r} (use .npz or .json)")
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=suffix)
    try:
        with os.fdopen(fd, "wb") as fh:
            if suffix == ".npz":
                np.savez(fh, **data)
            else:
                fh.write(json.dumps({k: v.tolist() for k, v in data.items()}).encode())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


@app.command()
def model(
    file: Annotated[Path, typer.Argument(help="Spacecraft description (.json, .yaml, .toml).")],
    export: Annotated[
        Path | None,
        typer.Option(help="Write the model's A, B, C, D and signal names (.npz or .json)."),
    ] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print the summary as JSON.")] = False,
) -> None:
    """Build the inverse dynamic model of a spacecraft and print its summary."""
    from flexsat.spacecraft.model import inverse_dynamics
    from flexsat.spacecraft.summary import summarize

    with warnings.catch_warnings():  # the summary lists the description's warnings
        warnings.simplefilter("ignore", UserWarning)
        spacecraft = _load(file)
    summary = summarize(spacecraft)
    if export is not None:
        _export(inverse_dynamics(spacecraft), export)
        summary["exported"] = str(export)
    if as_json:
        typer.echo(json.dumps(summary, indent=2))
    else:
        _print_summary(summary)
        if export is not None:
            console.print(f"model written to {export}")


def _progress(quiet: bool):
    """``progress(step)`` for `run_study`: a spinner, then the step's time (or nothing)."""
    import contextlib
    import time

    @contextlib.contextmanager
    def progress(step: str):
        if quiet:
            yield
            return
        t0 = time.perf_counter()
        with console.status(f"[bold]{step}[/] ..."):
            yield
        console.print(f"[green]done[/] {step} ({time.perf_counter() - t0:.1f} s)")

    return progress


def _run_study(config, base: Path, out: Path, quiet: bool) -> None:
    from flexsat.aocs.study import run_study
    from flexsat.report.writer import write_report

    progress = _progress(quiet)
    result = run_study(config, base, progress)
    with progress("writing the report"):
        folder = write_report(result, out)
    if not quiet:
        table = Table(title="designs")
        for col in ("design", "order/axis", "gamma", "time s", "stable"):
            table.add_column(col)
        for name, d in result.designs.items():
            table.add_row(name, "full" if d.order_per_axis is None else str(d.order_per_axis),
                          f"{d.gamma_check:.4g}", f"{d.time_s:.1f}", "yes" if d.stable else "no")
        console.print(table)
        console.print(result.conclusion)
    console.print(f"report: {folder / 'report.html'}")


def _load_study(path: Path):
    from flexsat.aocs.study_config import load_study

    return load_study(path)  # errors: _CleanErrors


def _with_engine(config, workers: int | None, scheduler: str | None):
    """Apply ``--workers`` / ``--scheduler`` to the study config; check the scheduler."""
    from pydantic import ValidationError

    from flexsat.aocs.study_config import SynthesisConfig

    if workers is not None or scheduler is not None:
        upd = config.synthesis.model_dump()
        if workers is not None:
            upd.update(workers=workers, scheduler=None)
        if scheduler is not None:
            upd.update(scheduler=scheduler, workers=None)
        try:
            syn = SynthesisConfig(**upd)
        except ValidationError as exc:
            _fail(f"--workers/--scheduler: {exc.errors()[0]['msg']}")
        config = config.model_copy(update={"synthesis": syn})
    if config.synthesis.scheduler is not None:
        from flexsat.tuning._parallel import check_scheduler

        try:
            check_scheduler(config.synthesis.scheduler)
        except (TypeError, ValueError) as exc:
            _fail(str(exc))
    return config


_WORKERS_HELP = "Run the starts of each synthesis on a local Dask cluster of N processes."
_SCHEDULER_HELP = "Run the starts on the Dask scheduler at this address (tcp://host:port)."


@app.command()
def study(
    file: Annotated[Path, typer.Argument(help="Study description (.toml).")],
    out: Annotated[Path, typer.Option(help="Report folder.")] = Path("flexsat-report"),
    quiet: Annotated[bool, typer.Option(help="No progress output.")] = False,
    workers: Annotated[int | None, typer.Option(min=1, help=_WORKERS_HELP)] = None,
    scheduler: Annotated[str | None, typer.Option(help=_SCHEDULER_HELP)] = None,
) -> None:
    """Run a design study and write its report (HTML, JSON, figures)."""
    config, base = _load_study(file)
    config = _with_engine(config, workers, scheduler)
    _run_study(config, base, out, quiet)


@app.command()
def demo(
    out: Annotated[Path, typer.Option(help="Report folder.")] = Path("flexsat-report"),
    quiet: Annotated[bool, typer.Option(help="No progress output.")] = False,
    workers: Annotated[int | None, typer.Option(min=1, help=_WORKERS_HELP)] = None,
    scheduler: Annotated[str | None, typer.Option(help=_SCHEDULER_HELP)] = None,
) -> None:
    """Run the paper's design study on the embedded spacecraft A (bundled study file)."""
    config, base = _demo_config()
    config = _with_engine(config, workers, scheduler)
    _run_study(config, base, out, quiet)


def _demo_config():
    """Load the bundled study; its 2-process cluster only where dask.distributed is.

    The bundled file asks ``[synthesis] workers = 2``; without the ``parallel`` extra the
    starts run serially instead (the same designs, bit for bit), and a note says so. A
    user's own ``workers`` (study file or ``--workers``) still fails clearly without it.
    """
    from importlib import resources
    from importlib.util import find_spec

    from flexsat.aocs.study_config import load_study

    with resources.as_file(resources.files("flexsat.data") / "study_a.toml") as path:
        config, base = load_study(path)
    try:
        missing = find_spec("distributed") is None
    except (ImportError, ValueError):
        missing = True
    if config.synthesis.workers not in (None, 1) and missing:
        err_console.print("[yellow]note:[/] dask.distributed is not installed (pip install "
                          "'flexsat[parallel]'): the demo's starts run serially (the same "
                          "designs, about 20 s slower)")
        config = config.model_copy(update={"synthesis": config.synthesis.model_copy(
            update={"workers": None})})
    return config, base


def _parse_modes(modes: str | None) -> int | float | None:
    if modes is None:
        return None
    try:
        return int(modes)
    except ValueError:
        pass
    try:
        return float(modes)
    except ValueError:
        _fail(f"--modes {modes!r}: give a count (e.g. 10) or an effective-mass fraction "
              "(e.g. 0.95)")


def _write_block(app_data: dict, path: Path) -> None:
    import yaml

    from flexsat.spacecraft.description import _toml_dumps, _write_atomic

    data = {"appendages": [app_data]}
    suffix = path.suffix.lower()
    if suffix == ".toml":
        text = _toml_dumps(data)
    elif suffix == ".json":
        text = json.dumps(data, indent=2)
    else:  # .yaml / .yml, checked by the command
        text = yaml.safe_dump(data, sort_keys=False)
    _write_atomic(path, text)


def _print_fe_summary(imp, kept, app) -> None:
    from flexsat.spacecraft.fe.reduction import DOF_NAMES

    mass, cog, _ = app.mass_properties
    console.print(f"[bold]{app.name}[/] from {imp.source}")
    console.print(f"mass {mass:.6g} kg, centre of gravity from P (SAR) "
                  + ", ".join(f"{x:+.4f}" for x in cog) + " m")
    table = Table(title="cantilevered modes at P (effective-mass fraction per direction)")
    for col in ("mode", "f Hz", *DOF_NAMES, "kept"):
        table.add_column(col, justify="right")
    diag = np.diag(kept.rigid_mass)
    for k, (w, row) in enumerate(zip(imp.modes.omega_all, imp.modes.L_all, strict=True)):
        table.add_row(str(k + 1), f"{w / (2 * np.pi):.6g}",
                      *(f"{v:.3f}" for v in row**2 / diag), "yes" if k in kept.kept else "-")
    console.print(table)
    console.print("kept modes carry " + ", ".join(
        f"{d} {v:.3f}" for d, v in zip(DOF_NAMES, kept.effective_mass_fractions, strict=True)))
    resid = np.linalg.eigvalsh(app.residual_mass)
    console.print("residual mass D_P - L^T L eigenvalues (SI): "
                  + ", ".join(f"{v:.4g}" for v in resid))
    if kept.note:
        console.print(f"[yellow]{kept.note}[/]")
    from flexsat.spacecraft.fe.checks import model_checks

    for check in (*imp.checks, *model_checks(app)):
        console.print(f"check {check}")


@app.command()
def appendage(
    file: Annotated[Path, typer.Argument(
        help="Craig-Bampton matrices (.op4 with MXX, KXX) or a SOL 103 run clamped at the "
             "interface (.op2, PARAM,POST,-1).")],
    point: Annotated[tuple[float, float, float],
                     typer.Option(help="Anchorage point P in the FE basic frame (FE units).")],
    asm: Annotated[Path | None, typer.Option(
        help="The superelement's .asm (boundary grids); for an .op4.")] = None,
    units: Annotated[str, typer.Option(help="FE units LENGTH-MASS-TIME.")] = "mm-kg-s",
    modes: Annotated[str | None, typer.Option(
        help="Keep a number of modes (10) or an effective-mass fraction (0.95).")] = None,
    out: Annotated[Path | None, typer.Option(
        help="Write the description block (.toml, .json or .yaml).")] = None,
    name: Annotated[str | None, typer.Option(help="Appendage name (default: file stem).")] = None,
    listing: Annotated[Path | None, typer.Option(
        help="NASTRAN listing (.out/.f06): check frequencies and WEIGHT CHECK.")] = None,
    mass: Annotated[Path | None, typer.Option(
        help="An .op4 with the g-set mass MGG: cross-check a SOL 103 import.")] = None,
    damping: Annotated[float, typer.Option(help="Modal damping ratio.")] = 0.005,
) -> None:
    """Import an appendage from a NASTRAN Craig-Bampton superelement or SOL 103 run (fe extra)."""
    from flexsat.spacecraft.fe.build import import_craig_bampton
    from flexsat.spacecraft.fe.sol103 import import_sol103

    suffix = file.suffix.lower()
    if suffix not in (".op4", ".op2"):
        _fail(f"{file}: unsupported suffix {file.suffix!r} (.op4: Craig-Bampton superelement "
              "with --asm; .op2: SOL 103 run clamped at the interface)")
    if suffix == ".op4" and asm is None:
        _fail(f"{file}: a Craig-Bampton import needs --asm FILE.asm (the boundary grids)")
    if suffix == ".op2" and asm is not None:
        _fail("--asm: only for a Craig-Bampton .op4 (a SOL 103 .op2 carries its geometry)")
    if suffix == ".op4" and mass is not None:
        _fail("--mass: only for a SOL 103 .op2")
    keep = _parse_modes(modes)
    if out is not None and out.suffix.lower() not in (".toml", ".json", ".yaml", ".yml"):
        _fail(f"--out: unsupported suffix {out.suffix!r} (use .toml, .json or .yaml)")
    try:
        if suffix == ".op4":
            imp = import_craig_bampton(file, asm, point=point, units=units, listing=listing)
        else:
            imp = import_sol103(file, point=point, units=units, listing=listing, mass=mass)
        fields, kept = imp.appendage_fields(name=name or file.stem, modes=keep,
                                            damping=damping)
        from flexsat.spacecraft.description import Appendage

        result = Appendage.model_validate(fields)
    except (ImportError, FileNotFoundError, TypeError, ValueError) as exc:
        _fail(str(exc))
    _print_fe_summary(imp, kept, result)
    if out is not None:
        _write_block(result.model_dump(mode="json", exclude_none=True), out)
        console.print(f"description block written to {out}")


@app.command()
def montecarlo(
    file: Annotated[Path, typer.Argument(help="Study description (.toml).")],
    samples: Annotated[int, typer.Option(help="Number of samples (>= 1).")] = 1000,
    seed: Annotated[int, typer.Option(help="Seed of the draws.")] = 0,
    scheduler: Annotated[
        str | None, typer.Option(help="Address of a running dask scheduler.")] = None,
    workers: Annotated[
        int | None, typer.Option(help="Workers of the embedded local cluster (default 2).")
    ] = None,
    design: Annotated[
        str | None, typer.Option(help="Design analysed (default: challenging, else nominal).")
    ] = None,
    corners: Annotated[float, typer.Option(help="Fraction of samples at box vertices.")] = 0.0,
    out: Annotated[Path, typer.Option(help="Result file (Parquet).")] = Path(
        "flexsat-montecarlo.parquet"),
    report: Annotated[Path | None, typer.Option(
        help="Report folder: the study's report with the campaign's section.")] = None,
    quiet: Annotated[bool, typer.Option(help="No progress output.")] = False,
) -> None:
    """Run a study's designs, then a Monte Carlo campaign of one over the uncertainty box.

    The study is run without its robustness step (unless the design asked for is a
    worst-case redesign); each sample is rebuilt from the perturbed description and by
    closing the LFR, with stability, margins, channel norms and time responses.
    """
    import contextlib

    from flexsat.campaigns.montecarlo import connect_client, montecarlo

    if samples < 1:
        _fail(f"--samples: expected an integer >= 1, got {samples}")
    if seed < 0:
        _fail(f"--seed: expected an integer >= 0, got {seed}")
    if workers is not None and workers < 1:
        _fail(f"--workers: expected an integer >= 1, got {workers}")
    if workers is not None and scheduler is not None:
        _fail("--workers: only for the embedded local cluster (not with --scheduler)")
    if not 0.0 <= corners <= 1.0:
        _fail(f"--corners: expected a fraction in [0, 1], got {corners}")
    config, base = _load_study(file)
    sc = _study_spacecraft(config, base)
    if not sc.uncertainty:
        _fail(f"{file}: the spacecraft has no uncertainty set (add an [uncertainty] section "
              "to its description): nothing to sample")
    try:
        client, owned = connect_client(scheduler=scheduler, workers=workers)
    except (ConnectionError, ValueError) as exc:
        _fail(str(exc))
    try:
        if not (design or "").endswith("worst case"):
            config = config.model_copy(update={"robustness": config.robustness.model_copy(
                update={"enabled": False})})
        from flexsat.aocs.study import run_study

        result = run_study(config, base, _progress(quiet))
        try:
            mc = montecarlo(result, samples=samples, seed=seed, client=client, design=design,
                            corners=corners, progress=not quiet, output=out)
        except ValueError as exc:
            _fail(str(exc))
    finally:
        for obj in owned:
            with contextlib.suppress(Exception):
                obj.close()
    df = mc.table
    table = Table(title=f"Monte Carlo: {samples} samples of the {mc.design} design "
                        f"(seed {seed}, {mc.info['workers']} workers, "
                        f"{mc.info['time_run_s']:.1f} s)")
    for col in ("quantity", "min", "median", "max"):
        table.add_column(col, justify="right" if col != "quantity" else "left")
    for col in df.columns:
        if col.startswith(("norm", "gain_margin", "phase_margin", "delay_margin",
                           "theta_peak")):
            v = df[col].to_numpy(dtype=float)
            table.add_row(col, f"{np.min(v):.4g}", f"{np.median(v):.4g}", f"{np.max(v):.4g}")
    console.print(table)
    console.print(f"unstable samples: {mc.n_unstable} of {samples}; LFR vs rebuilt: largest "
                  f"relative difference {df['lfr_mismatch'].max():.2g}")
    console.print(f"result: {out}")
    if report is not None:
        from flexsat.report.writer import write_report

        folder = write_report(result, report, campaign=mc)
        console.print(f"report: {folder / 'report.html'}")


def _study_spacecraft(config, base: Path):
    """Load the study's spacecraft description (before any synthesis)."""
    if config.spacecraft == "benchmark":
        from flexsat.examples import benchmark_spacecraft

        return benchmark_spacecraft()
    return _load(base / config.spacecraft)


import numpy as np  # noqa: E402  (after the app, to keep `flexsat --help` light)

if __name__ == "__main__":  # pragma: no cover
    app()
