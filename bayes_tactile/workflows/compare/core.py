"""Compare sensor designs under posterior uncertainty: which sensor should be built next.

The comparison file (``runs/compare-gaps.toml``; its keys in
docs/reference/compare-campaign-sbc.md) names what transfers between designs, and so
does every output:

* ``transfer``: C1, C2, q and gamma carried over from one calibrated design; the
  paper's Fig. 12 shows q and gamma change with the gap, so this is an assumption,
  flagged as such;
* ``separate``: each design has its own calibration run; nothing is shared;
* ``joint``: one fit over the designs' data with shared C1, C2 and design-specific
  q, gamma (optionally partially pooled), :mod:`bayes_tactile.inference.multi_design`.

The file is read by :mod:`~bayes_tactile.workflows.compare.config`, the metrics
computed by :mod:`~bayes_tactile.workflows.compare.compute` and the tables, figures
and page written by :mod:`~bayes_tactile.workflows.compare.report`; :func:`compare`
runs the three in order and prints what it understood before computing.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path
from typing import Any

from bayes_tactile import __version__
from bayes_tactile.io.files import (
    atomic_write_json,
    jsonable,
    move_aside,
    output_directory,
    staged_outputs,
    written_json_holds,
)
from bayes_tactile.rundir import display
from bayes_tactile.workflows.compare.compute import (
    ComparisonInputs,
    compute_comparison,
    read_inputs,
)
from bayes_tactile.workflows.compare.config import (
    CompareConfig,
    DesignSpec,
    load_compare_config,
)
from bayes_tactile.workflows.compare.metrics import DesignMetrics
from bayes_tactile.workflows.compare.report import write_comparison_outputs
from bayes_tactile.workflows.echo import echo_lines, geometry_line

#: What a comparison writes into its folder (moved aside together by --force).
COMPARE_FILES = (
    "comparison.json index.html metrics.csv pairwise.csv ranking.csv sweep.csv figures"
).split()
#: The marker kind of a comparison's output folder.
COMPARE_KIND = "comparison"


def _is_comparison_of_0_7(folder: Path) -> bool:
    """Whether ``folder`` holds a comparison.json with every key a comparison writes."""
    return written_json_holds(
        folder, "comparison.json", {"name", "mode", "messages", "source", "version"}
    )


@dataclasses.dataclass(repr=False)
class CompareResult(display.Headline):
    """What :func:`compare` computed and where it wrote it."""

    directory: Path
    mode: str
    metrics: dict[str, DesignMetrics]
    summary: dict[str, Any]
    messages: list[str]

    #: The columns of the headline table (the ranking).
    HEADER = ("rank", "design", "mean sensitivity", "90% interval", "unit", "P(best)")

    def _headline(self) -> tuple[dict[str, Any], list[tuple[str, ...]], tuple[str, ...]]:
        fields: dict[str, Any] = {
            "name": self.summary.get("name"),
            "directory": str(self.directory),
            "mode": self.mode,
            "designs": len(self.metrics),
            "messages": len(self.messages),
        }
        table = self.summary.get("metrics", {})
        rows: list[tuple[str, ...]] = []
        for r in self.summary.get("ranking", []):
            q = table.get(r["design"], {}).get("sensitivity_mean", {})
            interval = f"[{q['q05'] * 1e15:.4g}, {q['q95'] * 1e15:.4g}]" if "q05" in q else "-"
            rows.append(
                (
                    str(r["rank"]),
                    str(r["design"]),
                    f"{r['sensitivity_mean_q50_fF_per_N']:.4g}",
                    interval,
                    "fF/N",
                    f"{r['P_best']:.3f}",
                )
            )
        return fields, rows, self.HEADER


def _posterior_line(cfg: CompareConfig, spec: DesignSpec, inputs: ComparisonInputs) -> str:
    if cfg.mode == "joint":
        return f"joint fit (shared C1, C2; q, gamma of its own) with data {spec.data}"
    key = cfg.calibration_run if cfg.mode == "transfer" else spec.run
    assert key is not None  # the transfer mode's run, or a separate-mode design's
    run = inputs.runs[key]
    line = f"run {run.name} ({run.path})"
    if cfg.mode == "transfer":
        line += f", calibrated with D_e {run.design.D_e * 1e6:.6g} um; q, gamma carried over"
    return line if run.converged else line + "; NOT converged"


def understood_comparison(cfg: CompareConfig, inputs: ComparisonInputs) -> dict[str, str]:
    """What a comparison will compute, as ``{label: one line}`` for :func:`echo_lines`.

    Every design's geometry in um (and eps_r), the run (or joint fit) its posterior
    comes from, the sweep (and the sensor whose other fields it keeps) and the
    metrics' settings in the file's units. ``cfg`` has its designs resolved
    (:func:`~bayes_tactile.workflows.compare.compute.resolve_designs`).
    """
    out = {"comparison": f"{cfg.name}, mode {cfg.mode} ({cfg.source})"}
    for i, spec in enumerate(cfg.designs, start=1):
        out[f"design {i}"] = (
            f"{spec.label!r}: {geometry_line(spec.resolved())}; eps_r {spec.resolved().eps_r:.6g}"
        )
        out[f"posterior {i}"] = _posterior_line(cfg, spec, inputs)
    if cfg.sweep_field:
        values = ", ".join(f"{v:g}" for v in cfg.sweep_values)
        unit = "" if cfg.sweep_units == "1" else f" {cfg.sweep_units}"
        out["sweep"] = f"{cfg.sweep_field} = {values}{unit} (posterior of design 1)"
        if cfg.base is not None:
            out["sweep"] += (
                f", every other field of sensor {cfg.base.name}: "
                f"{geometry_line(cfg.base.design)}; eps_r {cfg.base.design.eps_r:.6g}"
            )
    m = cfg.metrics
    out["metrics"] = (
        f"sensitivity at {m.low_force:g} N and mean over {m.force_range[0]:g}-"
        f"{m.force_range[1]:g} N; dynamic range where it falls to {m.sensitivity_fraction:g}; "
        f"dC and force resolution at {m.force_at:g} N with a noise of "
        f"{m.capacitance_noise * 1e15:g} fF"
    )
    out["draws"] = f"at most {cfg.draws} per design, seed {cfg.seed}"
    return out


def compare(
    config: str | Path | CompareConfig,
    *,
    out: str | Path | None = None,
    force: bool = False,
    on_message: Callable[[str], None] | None = None,
) -> CompareResult:
    """Run a comparison and write its report, tables and figures.

    Parameters
    ----------
    config : path or CompareConfig
    out : path, optional
        Output directory (default: beside the file, named after the comparison).
    force : bool
        Move a finished comparison aside instead of refusing.
    on_message : callable, optional
        Receives "This is what I understood" once the inputs are verified, before
        anything is computed.

    Raises
    ------
    bayes_tactile.workflows.run.ResultExistsError
        A finished comparison is in the output directory and ``force`` is false.
    bayes_tactile.io.files.ForeignDirectoryError
        The output folder holds files and is not a comparison folder, or is a file,
        the root or the home folder; nothing is written.
    bayes_tactile.io.files.LockedError
        Another process writes the output folder.
    bayes_tactile.io.errors.UserError
        Invalid configuration, a design outside the model's validity, or a run
        directory that is missing, unfinished or damaged.
    """
    from bayes_tactile.workflows.run import ResultExistsError

    cfg = config if isinstance(config, CompareConfig) else load_compare_config(config)
    out_dir = Path(out) if out is not None else Path(cfg.source).resolve().parent / cfg.name
    with output_directory(
        out_dir, COMPARE_KIND, what="comparison folder", recognise=_is_comparison_of_0_7
    ):
        if (out_dir / "comparison.json").exists() and not force:
            raise ResultExistsError(
                f"{out_dir}: holds a finished comparison; pass --force to move it aside"
            )
        inputs = read_inputs(cfg)
        cfg = inputs.config or cfg  # every design on the sensor of its run
        if on_message is not None:
            on_message("\n".join(echo_lines(understood_comparison(cfg, inputs))))
        metrics, summary, messages, per_design = compute_comparison(cfg, out_dir, inputs)
        summary.update(
            {
                "name": cfg.name,
                "mode": cfg.mode,
                "messages": messages,
                "source": cfg.source,
                "version": __version__,
            }
        )
        # Staged and moved into place at the end, comparison.json last: a failure or a
        # kill leaves no partial comparison (and a --force the previous one in place).
        with staged_outputs(out_dir, last=("comparison.json",)) as stage:
            write_comparison_outputs(cfg, stage, summary, per_design)
            atomic_write_json(stage / "comparison.json", jsonable(summary))
            if (out_dir / "comparison.json").exists():
                move_aside(out_dir, COMPARE_FILES)
    return CompareResult(out_dir, cfg.mode, metrics, summary, messages)
