"""How far the analytical model is from the finite-element reference (``model-check``).

For one sensor and one material (C1, C2 given, or a finished run's posterior medians):
the FE force (:mod:`bayes_tactile.physics.fe`) of each contact case, bonded and
frictionless punch, on three meshes with its Richardson extrapolation and mesh-error
bar, against eq. 10 at each depth; the frictionless contact's edge against eq. 9's
``L_eff``; the FE electrode thickness and gap against eqs. 13-14. The folder holds
``model_check.csv`` (one row per depth), ``figures/model_check.png`` and ``.pdf``, and
``index.html``. The FE force depends on ``mu0 = C1 - C2`` alone, as eq. 10 does, so one
check per sensor serves every material.
"""

from __future__ import annotations

import csv
import dataclasses
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from bayes_tactile.io.errors import UserError
from bayes_tactile.io.files import atomic_path, output_directory
from bayes_tactile.physics import model
from bayes_tactile.physics.design import SensorSpec, load_sensor_spec

KIND = "model-check"
CSV_NAME = "model_check.csv"
#: Default depths as fractions of H: the paper's 30-150 um on its 1 mm layer.
DEFAULT_DEPTHS_OVER_H = np.arange(0.03, 0.151, 0.03)
#: The three meshes: levels 1, 2, 4 (each halves the last's elements).
BASE_LEVEL = 1


class ModelCheckError(UserError, ValueError):
    """A model-check that cannot run: bad options, no fe extra, a result in the way."""


@dataclasses.dataclass(frozen=True)
class ModelCheck:
    """The finished check: the folder, the rows of its table and what it says."""

    directory: Path
    rows: list[dict[str, float]]
    C1: float
    C2: float
    source: str
    summary: str


HEADER = (
    "U [um]",
    "F FE bonded [N]",
    "F FE bonded mesh error [N]",
    "F FE bonded extrapolated [N]",
    "F FE frictionless [N]",
    "F FE frictionless mesh error [N]",
    "F FE frictionless extrapolated [N]",
    "F eq10 [N]",
    "eq10 relative error bonded [-]",
    "eq10 relative error bonded mesh bar [-]",
    "eq10 relative error frictionless [-]",
    "eq10 relative error frictionless mesh bar [-]",
    "contact edge FE frictionless [um]",
    "L_eff eq9 [um]",
    "t_e FE [um]",
    "t_e eq13 [um]",
    "d_e FE [um]",
    "d_e eq14 [um]",
    "observed mesh order bonded [-]",
    "observed mesh order frictionless [-]",
)


def _material(run: str | None, C1: float | None, C2: float | None) -> tuple[float, float, str]:
    if run is not None and (C1 is not None or C2 is not None):
        raise ModelCheckError("give either --run RUN or --C1 and --C2, not both")
    if run is not None:
        from bayes_tactile.rundir.read import load_run

        draws = load_run(run).draws(["C1", "C2"])
        return (
            float(np.median(draws["C1"])),
            float(np.median(draws["C2"])),
            (f"posterior median of the run {run}"),
        )
    if C1 is None or C2 is None:
        raise ModelCheckError("give the material: --run RUN, or both --C1 and --C2 (kPa)")
    if not (np.isfinite(C1) and np.isfinite(C2)) or C1 - C2 <= 0.0:
        raise ModelCheckError(
            f"--C1 {C1 / 1e3:g} --C2 {C2 / 1e3:g} kPa: need finite values with mu0 = C1 - C2 > 0"
        )
    return C1, C2, "given"


def _depths(spec: SensorSpec, depths_um: Sequence[float] | None) -> np.ndarray:
    H = spec.design.H
    if depths_um is None:
        return DEFAULT_DEPTHS_OVER_H * H
    U = np.asarray(sorted(set(float(d) for d in depths_um))) * 1e-6
    if U.size == 0 or not np.all(model.in_domain(U, H)):
        raise ModelCheckError(
            f"--depths {list(depths_um)} um: need depths 0 < U < {model.U_OVER_H_MAX:.4f} H = "
            f"{model.U_OVER_H_MAX * H * 1e6:.1f} um (eq. 4's domain)"
        )
    return U


def model_check(
    sensor: str | Path,
    *,
    run: str | None = None,
    C1: float | None = None,
    C2: float | None = None,
    depths_um: Sequence[float] | None = None,
    out: str | Path | None = None,
    force: bool = False,
    on_message: Callable[[str], None] | None = None,
) -> ModelCheck:
    """FE against eq. 10 for the sensor file ``sensor``; write the folder ``out``.

    The material is ``run``'s posterior medians or ``C1``, ``C2`` (Pa); depths in
    micrometres (default 0.03 H to 0.15 H); ``out`` defaults to
    ``reports/model-check-<sensor name>``. Raises :class:`ModelCheckError` for bad
    options, the ``fe`` extra missing, or a finished check in ``out`` without ``force``.
    """
    try:
        from bayes_tactile.physics import fe
    except ImportError:
        raise ModelCheckError(
            "model-check needs the finite-element extra (scikit-fem): "
            "pip install 'bayes_tactile[fe]'"
        ) from None
    spec = load_sensor_spec(sensor)
    C1, C2, source = _material(run, C1, C2)
    U = _depths(spec, depths_um)
    default = Path.cwd() / "reports" / f"model-check-{spec.name}"
    directory = Path(out) if out is not None else default
    table = directory / CSV_NAME
    if table.exists() and not force:
        raise ModelCheckError(
            f"{table}: a finished model check is there; give --force to replace it, or "
            f"another --out"
        )
    say = on_message or (lambda message: None)
    say(
        f"model-check: sensor {spec.name} ({spec.source}), C1 = {C1 / 1e3:.4g} kPa, "
        f"C2 = {C2 / 1e3:.4g} kPa ({source}), depths {np.round(U * 1e6, 2).tolist()} um; "
        f"bonded and frictionless punch on meshes {BASE_LEVEL}, {2 * BASE_LEVEL}, "
        f"{4 * BASE_LEVEL}"
    )
    design = spec.design
    material = fe.Material(C1, C2)
    try:
        bonded = fe.mesh_convergence(design, material, U, level=BASE_LEVEL, contact="bonded")
    except RuntimeError as error:
        # The bonded punch is the check's reference: without it there is nothing to show.
        hint = (
            " (C2 > 0 makes C01 = -C2/2 negative: the Mooney-Rivlin energy may then lose "
            "ellipticity at the punch's strains)"
            if C2 > 0
            else ""
        )
        raise ModelCheckError(
            f"the FE solve of the bonded punch did not converge for C1 = {C1 / 1e3:.4g} kPa, "
            f"C2 = {C2 / 1e3:.4g} kPa{hint}: {error}; nothing was written"
        ) from None
    finest = bonded.finest
    try:
        frictionless = fe.mesh_convergence(
            design, material, U, level=BASE_LEVEL, contact="frictionless"
        )
    except RuntimeError as error:
        # The frictionless active set failed on a coarser mesh as well: its columns
        # are then empty (NaN) and the page says why; the bonded bound stands.
        failed = f"The frictionless punch did not converge: {error}."
        say(failed)
        frictionless = _failed_study(bonded)
    else:
        failed = ""
        if frictionless.failure:
            failed = (
                f"The frictionless force is a two-mesh estimate (meshes "
                f"{frictionless.levels[0]} and {frictionless.levels[1]}: the finer force, "
                f"its mesh bar the difference of the two, no extrapolation and no observed "
                f"order): the finest mesh did not converge: {frictionless.failure}."
            )
            say(failed)
    F_model = model.contact_force(U, material.mu0, design)
    L_eff = model.L_eff(model.alpha(U, design.H), design.H, design.L_p)
    t_e, d_e = model.electrode_geometry(U, design)
    # One column per HEADER entry, a value per depth: the CSV's, the page's and the figure's.
    columns = {HEADER[0]: U * 1e6, HEADER[7]: F_model}
    for k, study in enumerate((bonded, frictionless)):
        F, bar = study.forces[-1], study.error
        columns[HEADER[1 + 3 * k]] = F
        columns[HEADER[2 + 3 * k]] = bar
        columns[HEADER[3 + 3 * k]] = study.extrapolated
        columns[HEADER[8 + 2 * k]] = F_model / F - 1.0
        columns[HEADER[9 + 2 * k]] = F_model * bar / F**2
        columns[HEADER[18 + k]] = study.order
    columns[HEADER[12]] = frictionless.finest.contact_edge * 1e6
    columns[HEADER[13]] = L_eff * 1e6
    columns[HEADER[14]] = finest.t_e * 1e6
    columns[HEADER[15]] = t_e * 1e6
    columns[HEADER[16]] = finest.d_e * 1e6
    columns[HEADER[17]] = d_e * 1e6
    rows = [{h: float(columns[h][i]) for h in HEADER} for i in range(U.size)]

    def span(column: str, bar: str, what: str) -> str:
        if not all(np.isfinite(r[column]) for r in rows):
            return f"not compared with the {what} FE force"
        worst = max(rows, key=lambda r: abs(r[column]))
        return (
            f"{100 * min(r[column] for r in rows):+.1f}% to "
            f"{100 * max(r[column] for r in rows):+.1f}% from the {what} FE force (largest "
            f"at {worst[HEADER[0]]:.0f} um, mesh bar +-{100 * worst[bar]:.1f}%)"
        )

    summary = (
        f"eq. 10 is {span(HEADER[8], HEADER[9], 'bonded-punch')} and "
        f"{span(HEADER[10], HEADER[11], 'frictionless-punch')} over "
        f"{U[0] * 1e6:.0f}-{U[-1] * 1e6:.0f} um." + (f" {failed}" if failed else "")
    )
    with output_directory(directory, KIND, what="model-check folder"):
        _write(directory, rows, columns, spec, C1, C2, source, summary, finest)
    return ModelCheck(directory=directory, rows=rows, C1=C1, C2=C2, source=source, summary=summary)


def _failed_study(like: Any) -> Any:
    """A mesh study of NaN forces shaped as ``like`` (a contact case that failed)."""
    nan = np.full_like(like.extrapolated, np.nan)
    finest = dataclasses.replace(like.finest, contact_edge=nan)
    return dataclasses.replace(
        like,
        forces=np.full_like(like.forces, np.nan),
        order=nan,
        extrapolated=nan,
        error=nan,
        finest=finest,
    )


def _write(
    directory: Path,
    rows: list[dict[str, float]],
    columns: dict[str, np.ndarray],
    spec: SensorSpec,
    C1: float,
    C2: float,
    source: str,
    summary: str,
    finest: Any,
) -> None:
    from bayes_tactile import __version__
    from bayes_tactile.reporting.html import Report, Section

    figures = directory / "figures"
    figures.mkdir(exist_ok=True)
    written = _figure(columns, figures / "model_check")
    page = Report(
        f"Model check: {spec.name}",
        subtitle=(
            f"The semi-analytical model (eqs. 10, 13, 14) against a finite-element "
            f"reference of the same indentation (bonded and frictionless rigid punch, plane "
            f"strain, "
            f"two-term Mooney-Rivlin, C1 = {C1 / 1e3:.4g} kPa, C2 = {C2 / 1e3:.4g} kPa, "
            f"{source})."
        ),
        footer=f"bayes_tactile {__version__}; sensor {spec.source}; table {CSV_NAME}.",
    )
    section = Section("Force and electrode geometry")
    section.paragraph(summary)
    section.paragraph(
        f"FE: {finest.elements} biquadratic displacement / bilinear pressure elements "
        f"(finest of three meshes), layer half-length 10 H or more, corner radius "
        f"{finest.corner_radius * 1e6:.0f} um. The mesh bar is the larger of the distance "
        "of the finest force to its Richardson extrapolation and to the middle mesh's "
        "force. The bonded punch is the stiffer bound of the contact, the frictionless "
        "one the softer (its face is the corner's circle to 45 degrees and a 45-degree "
        "chamfer beyond; the contact edge column says how far past L_p the material "
        "climbs it)."
    )
    section.figure(
        written["png"],
        pdf=written["pdf"],
        caption="Left: force. Middle: eq. 10's relative error with its mesh bar. "
        "Right: electrode thickness and gap, FE against eqs. 13-14.",
    )
    section.table(
        [[f"{r[h]:.4g}" for h in HEADER] for r in rows],
        header=list(HEADER),
        caption=f"One row per depth; also {CSV_NAME}.",
    )
    page.add(section)
    page.write(directory / "index.html")
    # The table last: its presence marks a finished check.
    with atomic_path(directory / CSV_NAME) as tmp, open(tmp, "w", newline="") as stream:
        stream.write(
            f"# bayes_tactile model check ({__version__}): sensor {spec.name}, "
            f"C1 = {C1:.6g} Pa, C2 = {C2:.6g} Pa ({source})\n"
        )
        writer = csv.DictWriter(stream, fieldnames=HEADER)
        writer.writeheader()
        for row in rows:
            writer.writerow({k: f"{v:.6g}" for k, v in row.items()})


def _figure(col: dict[str, np.ndarray], stem: Path) -> dict[str, Path]:
    from bayes_tactile.reporting.plots.io import save_figure
    from bayes_tactile.reporting.plots.style import figure_legend, new_figure

    U = col[HEADER[0]]
    fig, axes = new_figure((10.0, 3.4), 1, 3)
    ax = axes[0]
    for k, name in enumerate(("bonded", "frictionless")):
        ax.errorbar(
            U,
            col[HEADER[1 + 3 * k]],
            yerr=col[HEADER[2 + 3 * k]],
            marker="o",
            capsize=3,
            color=f"C{3 * k}",
            label=f"FE, {name} punch",
        )
    ax.plot(U, col[HEADER[7]], marker="s", color="C1", label="eq. 10")
    ax.set_xlabel("U (um)")
    ax.set_ylabel("F (N)")
    ax = axes[1]
    for k, name in enumerate(("bonded", "frictionless")):
        ax.errorbar(
            U,
            100 * col[HEADER[8 + 2 * k]],
            yerr=100 * col[HEADER[9 + 2 * k]],
            marker="o",
            capsize=3,
            color=f"C{3 * k}",
            label=f"eq. 10 / FE {name} - 1",
        )
    ax.axhline(0.0, color="0.5", lw=0.8)
    ax.set_xlabel("U (um)")
    ax.set_ylabel("relative error of eq. 10 (%)")
    ax = axes[2]
    for i, (name, eq, color) in enumerate((("t_e", 13, "C2"), ("d_e", 14, "C4"))):
        ax.plot(U, col[HEADER[14 + 2 * i]], marker="o", color=color, label=f"{name} FE")
        ax.plot(U, col[HEADER[15 + 2 * i]], ls="--", color=color, label=f"{name} eq. {eq}")
    ax.set_xlabel("U (um)")
    ax.set_ylabel("length (um)")
    figure_legend(fig, axes, ncols=4)
    return save_figure(fig, stem)
