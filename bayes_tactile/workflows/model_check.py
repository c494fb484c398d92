"""How far the analytical model is from the finite-element reference (``model-check``).

For one sensor and one material (C1, C2 given, or the posterior median of a finished
run), the bonded-punch FE force (:mod:`bayes_tactile.physics.fe`) on three meshes,
its Richardson extrapolation and mesh-error bar, against eq. 10's force, at each
depth; and the electrode thickness and gap of the FE field against eqs. 13-14. The
result is a folder: ``model_check.csv`` (one row per depth, units in the headers as
the data files have them), ``figures/model_check.png`` and ``.pdf``, and
``index.html`` with the figure and the table.

The FE force of an incompressible plane-strain Mooney-Rivlin layer depends on
``mu0 = C1 - C2`` alone, as eq. 10 does (``tests/test_fe.py``), so the relative
error of eq. 10 is a function of the geometry and the depth only: one check per
sensor serves every material.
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

__all__ = ["ModelCheck", "model_check", "KIND", "CSV_NAME"]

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
    "F eq10 [N]",
    "eq10 relative error [-]",
    "eq10 relative error mesh bar [-]",
    "t_e FE [um]",
    "t_e eq13 [um]",
    "d_e FE [um]",
    "d_e eq14 [um]",
    "observed mesh order [-]",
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

    Parameters
    ----------
    sensor : path
        A sensor file (``sensors/*.toml``).
    run : path, optional
        A finished run: its posterior medians of C1 and C2.
    C1, C2 : float, Pa, optional
        The material, if no run is given.
    depths_um : sequence of float, optional
        Depths in micrometres (default ``0.03 H`` to ``0.15 H`` in five steps).
    out : path, optional
        The folder (default ``reports/model-check-<sensor name>`` under the current
        directory).
    force : bool
        Replace a finished check in ``out``.

    Raises
    ------
    ModelCheckError
        Bad options, the ``fe`` extra missing, or a finished check in ``out``
        without ``force``.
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
        f"bonded punch on meshes {BASE_LEVEL}, {2 * BASE_LEVEL}, {4 * BASE_LEVEL}"
    )
    design = spec.design
    material = fe.Material(C1, C2)
    study = fe.mesh_convergence(design, material, U, level=BASE_LEVEL)
    finest = study.finest
    F_model = model.contact_force(U, material.mu0, design)
    t_e, d_e = model.electrode_geometry(U, design)
    rows = []
    for i in range(U.size):
        F = float(study.forces[-1, i])
        rows.append(
            {
                HEADER[0]: U[i] * 1e6,
                HEADER[1]: F,
                HEADER[2]: float(study.error[i]),
                HEADER[3]: float(study.extrapolated[i]),
                HEADER[4]: float(F_model[i]),
                HEADER[5]: float(F_model[i]) / F - 1.0,
                HEADER[6]: float(F_model[i]) * float(study.error[i]) / F**2,
                HEADER[7]: float(finest.t_e[i]) * 1e6,
                HEADER[8]: float(t_e[i]) * 1e6,
                HEADER[9]: float(finest.d_e[i]) * 1e6,
                HEADER[10]: float(d_e[i]) * 1e6,
                HEADER[11]: float(study.order[i]),
            }
        )
    worst = max(rows, key=lambda r: abs(r[HEADER[5]]))
    summary = (
        f"eq. 10 is {100 * min(r[HEADER[5]] for r in rows):+.1f}% to "
        f"{100 * max(r[HEADER[5]] for r in rows):+.1f}% from the bonded-punch FE force over "
        f"{U[0] * 1e6:.0f}-{U[-1] * 1e6:.0f} um (largest at {worst[HEADER[0]]:.0f} um, mesh bar "
        f"+-{100 * worst[HEADER[6]]:.1f}%)."
    )
    with output_directory(directory, KIND, what="model-check folder"):
        _write(directory, rows, spec, C1, C2, source, summary, finest)
    return ModelCheck(directory=directory, rows=rows, C1=C1, C2=C2, source=source, summary=summary)


def _write(
    directory: Path,
    rows: list[dict[str, float]],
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
    written = _figure(rows, figures / "model_check")
    page = Report(
        f"Model check: {spec.name}",
        subtitle=(
            f"The semi-analytical model (eqs. 10, 13, 14) against a finite-element "
            f"reference of the same indentation (bonded rigid punch, plane strain, "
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
        "force. The bonded punch is the stiffer bound of the contact; the frictionless "
        "bound is not computed."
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


def _figure(rows: list[dict[str, float]], stem: Path) -> dict[str, Path]:
    from bayes_tactile.reporting.plots.io import save_figure
    from bayes_tactile.reporting.plots.style import figure_legend, new_figure

    U = np.array([r[HEADER[0]] for r in rows])
    col = {h: np.array([r[h] for r in rows]) for h in HEADER}
    fig, axes = new_figure((10.0, 3.4), 1, 3)
    ax = axes[0]
    ax.errorbar(
        U, col[HEADER[1]], yerr=col[HEADER[2]], marker="o", capsize=3, label="FE, bonded punch"
    )
    ax.plot(U, col[HEADER[4]], marker="s", label="eq. 10")
    ax.set_xlabel("U (um)")
    ax.set_ylabel("F (N)")
    ax = axes[1]
    ax.errorbar(
        U,
        100 * col[HEADER[5]],
        yerr=100 * col[HEADER[6]],
        marker="o",
        capsize=3,
        color="C3",
        label="eq. 10 / FE - 1",
    )
    ax.axhline(0.0, color="0.5", lw=0.8)
    ax.set_xlabel("U (um)")
    ax.set_ylabel("relative error of eq. 10 (%)")
    ax = axes[2]
    ax.plot(U, col[HEADER[7]], marker="o", color="C0", label="t_e FE")
    ax.plot(U, col[HEADER[8]], ls="--", color="C0", label="t_e eq. 13")
    ax.plot(U, col[HEADER[9]], marker="o", color="C2", label="d_e FE")
    ax.plot(U, col[HEADER[10]], ls="--", color="C2", label="d_e eq. 14")
    ax.set_xlabel("U (um)")
    ax.set_ylabel("length (um)")
    figure_legend(fig, axes, ncols=4)
    return save_figure(fig, stem)
