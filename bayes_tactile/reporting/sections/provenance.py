"""Section 7, how to reproduce the run.

Seed, hashes, versions, the run file as given and the resolved configuration.
"""

from __future__ import annotations

import json

from bayes_tactile import __version__
from bayes_tactile.reporting.html import Section
from bayes_tactile.reporting.sections.common import ReportContext
from bayes_tactile.rundir.read import sealed_file


def reproducibility(ctx: ReportContext) -> Section:
    """Section 7: hashes, versions, the run file as given and the resolved configuration."""
    s, config = ctx.summary, ctx.run.config
    section = Section("7. Reproducibility")
    command = s.get("command")
    command_text = " ".join(command) if isinstance(command, list) else str(command)
    rows = [
        ["run name", s.get("name", "")],
        ["run directory", str(ctx.run.path.resolve())],
        ["command", command_text],
        ["seed", str(s.get("seed", ""))],
        ["dataset", s.get("dataset", "")],
        ["data sha256", s.get("data_sha256", "")],
        ["prior", s.get("prior", "")],
        ["prior sha256", s.get("prior_sha256", "")],
        ["config hash (sha256 of the resolved config)", s.get("config_hash", "")],
        ["run fingerprint", s.get("fingerprint", "")],
        ["report made by", f"bayes_tactile {__version__}"],
    ]
    ctx.table(section, "reproducibility", ["item", "value"], rows)
    versions = s.get("versions", {})
    ctx.table(
        section,
        "versions",
        ["package", "version"],
        [[k, v] for k, v in versions.items()],
        caption="Versions the run used",
    )
    if s.get("messages"):
        section.subheading("Messages of the run")
        section.bullets(s["messages"])
    # Only the run file the run sealed is shown (verified when the run was loaded).
    toml = sealed_file(ctx.run.summary, ctx.run.path, "config.toml")
    if toml is not None:
        section.subheading("Run file as given (config.toml)")
        section.preformatted(toml.read_text(encoding="utf-8"))
    section.subheading("Resolved configuration (config.json)")
    section.preformatted(json.dumps(config, indent=2))
    section.paragraph(
        "To reproduce: bayes-tactile run <run file> --out <dir> with the versions above, then "
        "bayes-tactile report <dir>. The same seed, config and data give the same chains."
    )
    return section
