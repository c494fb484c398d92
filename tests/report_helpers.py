"""Small calibration runs per test session, shared by the report and prediction tests.

The runs are deliberately short (4 ensembles x 16 walkers x 1000 steps): they take
seconds and do not converge (tau is about 18-20 steps after the adaptive moves'
300-step first phase, so the rule needs 1,300 steps or more), which is what the
report's NOT CONVERGED banner is for.
:func:`small_run` fits Table 1; :func:`own_sensor_run` fits data simulated from the
model for another sensor (D_e = 50 um, eight depths), as a user's own would be.
"""

from __future__ import annotations

import dataclasses
import html.parser
from pathlib import Path

import numpy as np

from bayes_tactile.physics import model
from bayes_tactile.physics.design import PAPER, SensorDesign
from bayes_tactile.workflows.run import run

from .calib_helpers import write_csv, write_run

SMALL_SAMPLER = {
    "ensembles": 4,
    "walkers": 16,
    "max_steps": 1000,
    "stop_early": False,  # the full 1000 steps, not converged
    "check_every": 100,
    "chunk": 500,
    "prior_draws": 1000,
    "seed": 7,
}

_CACHE: dict[str, Path] = {}


def small_run(tmp_path_factory) -> Path:
    """Return the session's small run directory, running it on first use."""
    if "small" not in _CACHE:
        root = tmp_path_factory.mktemp("small-run")
        config = write_run(root, name="small-run", sampler=SMALL_SAMPLER)
        outcome = run(config, out=root / "run", progress=False, command=["pytest"])
        assert outcome.summary is not None
        _CACHE["small"] = outcome.directory
    return _CACHE["small"]


#: The simulated sensor: the paper's geometry with a 50 um electrode gap, eps_r = 2.7.
OWN_DESIGN_UM = {"D_e": 50.0, "eps_r": 2.7}
#: The parameters and noise the own-sensor data are simulated with (SI).
OWN_TRUTH = {"mu0": 180e3, "q": 0.3, "gamma": -0.1, "sigma_F": 0.05, "sigma_dC": 0.05e-15}
#: Depths (um); the force at OWN_SUSPICIOUS_UM is set below the one before it, so
#: the general check must find it (and only it).
OWN_DEPTHS_UM = np.arange(20.0, 161.0, 20.0)
OWN_SUSPICIOUS_UM = 100.0


def own_design() -> SensorDesign:
    """The simulated sensor's design (SI)."""
    return dataclasses.replace(PAPER, D_e=OWN_DESIGN_UM["D_e"] * 1e-6, eps_r=OWN_DESIGN_UM["eps_r"])


def own_sensor_data(directory: Path) -> Path:
    """Write the simulated data set (seeded) and return its path."""
    design = own_design()
    U = OWN_DEPTHS_UM * 1e-6
    rng = np.random.default_rng(50)
    F = OWN_TRUTH["mu0"] * model.force_per_mu0(U, design)
    dC = model.capacitance_change(U, OWN_TRUTH["q"], OWN_TRUTH["gamma"], design)
    F = F + OWN_TRUTH["sigma_F"] * rng.standard_normal(U.size)
    dC = dC + OWN_TRUTH["sigma_dC"] * rng.standard_normal(U.size)
    i = int(np.flatnonzero(OWN_DEPTHS_UM == OWN_SUSPICIOUS_UM)[0])
    F[i] = F[i - 1] - 0.1  # a force below the shallower one: a recording slip
    return write_csv(directory, "own-50um", OWN_DEPTHS_UM, F, dC * 1e15)


def own_sensor_run(tmp_path_factory) -> Path:
    """Return the session's run on simulated data of another sensor, running it once."""
    if "own" not in _CACHE:
        root = tmp_path_factory.mktemp("own-run")
        data = own_sensor_data(root)
        config = write_run(
            root,
            name="own-sensor",
            dataset=str(data),
            sampler=SMALL_SAMPLER,
            design={"base": "paper", "units": "um", **OWN_DESIGN_UM},
            likelihood={
                "observables": ["F", "dC"],
                "F": {"family": "normal", "noise": "absolute", "sigma": "sampled"},
                "dC": {"family": "normal", "noise": "absolute", "sigma": "sampled"},
            },
        )
        outcome = run(config, out=root / "run", progress=False, command=["pytest"])
        assert outcome.summary is not None
        _CACHE["own"] = outcome.directory
    return _CACHE["own"]


class PageParser(html.parser.HTMLParser):
    """Collect tags, headings, tables and banners; fail on mismatched tags."""

    VOID = {"meta", "img", "br", "hr", "link", "input", "col", "source"}

    def __init__(self) -> None:
        super().__init__(convert_charrefs=True)
        self.tags: list[tuple[str, dict[str, str]]] = []
        self.stack: list[str] = []
        self.errors: list[str] = []
        self.h2: list[str] = []
        self.tables: list[list[list[str]]] = []
        self.banner_titles: list[tuple[str, int]] = []
        self._text: list[str] | None = None
        self._cell: list[str] | None = None
        self._in_banner_title = False
        self._first_section_at: int | None = None

    def handle_starttag(self, tag, attrs):
        attrs = {k: v or "" for k, v in attrs}
        self.tags.append((tag, attrs))
        if tag == "section" and self._first_section_at is None:
            self._first_section_at = len(self.tags)
        if tag not in self.VOID:
            self.stack.append(tag)
        if tag == "h2":
            self._text = []
        if tag == "table":
            self.tables.append([])
        if tag == "tr":
            self.tables[-1].append([])
        if tag in ("td", "th"):
            self._cell = []
        if tag == "div" and "banner-title" in attrs.get("class", ""):
            self._in_banner_title = True
            self._text = []

    def handle_endtag(self, tag):
        if tag in self.VOID:
            return
        if not self.stack or self.stack[-1] != tag:
            self.errors.append(f"</{tag}> closes {self.stack[-1:] or 'nothing'}")
        else:
            self.stack.pop()
        if tag == "h2" and self._text is not None:
            self.h2.append("".join(self._text).strip())
            self._text = None
        if tag in ("td", "th") and self._cell is not None:
            self.tables[-1][-1].append("".join(self._cell).strip())
            self._cell = None
        if tag == "div" and self._in_banner_title:
            position = len(self.tags)
            self.banner_titles.append(("".join(self._text or []).strip(), position))
            self._in_banner_title = False
            self._text = None

    def handle_data(self, data):
        if self._text is not None:
            self._text.append(data)
        if self._cell is not None:
            self._cell.append(data)

    @property
    def top_banners(self) -> list[str]:
        """Banner titles before the first section (under the page title)."""
        first = self._first_section_at or len(self.tags) + 1
        return [title for title, at in self.banner_titles if at < first]


def parse(text: str) -> PageParser:
    parser = PageParser()
    parser.feed(text)
    parser.close()
    return parser
