"""What a notebook shows: a short repr and a small HTML table for each result.

``run(...)``'s outcome, a loaded run, a prediction and a comparison each carry
posteriors, datasets or sample arrays; their repr is the headline (what, status,
and per parameter the median and 90% interval in its unit), under 2,000 characters.
"""

from __future__ import annotations

import html.parser

import pytest

from bayes_tactile import compare, load_run, plan, run, run_campaign, run_sbc
from bayes_tactile.rundir import display
from bayes_tactile.rundir.readout import force_from_capacitance
from bayes_tactile.workflows.run import RunOutcome

from .stream_helpers import compare_file, force_only_files, plan_file, tiny_run_file

PARAMETERS = ("C1", "C2", "q", "gamma", "mu0", "sigma_F", "sigma_dC")


class _Cells(html.parser.HTMLParser):
    """Header and data cells of an HTML fragment; fails on a mismatched tag."""

    def __init__(self) -> None:
        super().__init__(convert_charrefs=True)
        self.stack: list[str] = []
        self.th: list[str] = []
        self.td: list[str] = []

    def handle_starttag(self, tag, attrs):
        self.stack.append(tag)

    def handle_endtag(self, tag):
        assert self.stack and self.stack.pop() == tag, (tag, self.stack)

    def handle_data(self, data):
        if self.stack and self.stack[-1] in ("th", "td"):
            getattr(self, self.stack[-1]).append(data)


def _cells(fragment: str) -> _Cells:
    parser = _Cells()
    parser.feed(fragment)
    parser.close()
    assert parser.stack == []
    return parser


@pytest.fixture(scope="module")
def outcome(tmp_path_factory) -> RunOutcome:
    folder = tmp_path_factory.mktemp("reprs")
    return run(tiny_run_file(folder), progress=False)


def _check_parameter_table(text: str, fragment: str) -> None:
    assert len(text) < display.MAX_REPR, len(text)
    assert "parameter" in text and "90% interval" in text
    cells = _cells(fragment)
    assert cells.th == ["parameter", "median", "90% interval", "unit"]
    for name in PARAMETERS:
        assert f"\n  {name} " in text, name
        assert name in cells.td, name
    assert "kPa" in cells.td and "fF" in cells.td


def test_the_outcome_of_run_is_a_headline(outcome):
    text = repr(outcome)
    assert text.startswith(f"RunOutcome(directory={str(outcome.directory)!r}, ")
    assert "status='not_converged'" in text and "converged=False" in text
    assert "ess_tail" not in text and "array(" not in text  # not the summary, not the chains
    _check_parameter_table(text, outcome._repr_html_())


def test_a_loaded_run_is_a_headline(outcome):
    loaded = load_run(outcome.directory)
    text = repr(loaded)
    assert text.startswith("Run(name='tiny', ")
    assert "converged=False" in text and "2 ensembles x 16 walkers x 300 steps" in text
    _check_parameter_table(text, loaded._repr_html_())
    assert "<strong>Run</strong>" in loaded._repr_html_()


def test_an_interrupted_outcome_has_no_table(tmp_path):
    text = repr(RunOutcome(tmp_path, "interrupted", None, None, ["resumed"]))
    assert text == f"RunOutcome(directory={str(tmp_path)!r}, status='interrupted', messages=1)"


def test_a_prediction_is_its_median_and_interval(outcome):
    p = force_from_capacitance(outcome.directory, 3.0, seed=1)
    text = repr(p)
    assert len(text) < display.MAX_REPR
    assert text.startswith("Prediction(run='tiny', given='capacitance change 3 fF (C0 - C)'")
    assert f"{p.median:.4g}" in text and f"[{p.lower:.4g}, {p.upper:.4g}]" in text
    cells = _cells(p._repr_html_())
    assert cells.th == ["quantity", "median", "90% interval", "unit"]
    assert cells.td == ["force", f"{p.median:.4g}", f"[{p.lower:.4g}, {p.upper:.4g}]", "N"]


def test_a_comparison_is_its_ranking(outcome, tmp_path):
    result = compare(compare_file(tmp_path, outcome.directory))
    text = repr(result)
    assert len(text) < display.MAX_REPR
    assert text.startswith("CompareResult(name='gaps', ") and "mode='transfer'" in text
    cells = _cells(result._repr_html_())
    assert cells.th[:3] == ["rank", "design", "mean sensitivity"]
    assert {"narrow", "wide"} <= set(cells.td) and "fF/N" in cells.td


def test_a_plan_is_its_readings(outcome, tmp_path):
    result = plan(plan_file(tmp_path, outcome.directory))
    text = repr(result)
    assert len(text) < display.MAX_REPR
    assert text.startswith("PlanResult(name='next', ") and "nats" in text
    cells = _cells(result._repr_html_())
    assert cells.th == ["reading", "depth (um)", "gain", "SE", "unit"]
    depths = [f"{step['depth_um']:g}" for step in result.summary["steps"]]
    assert len(depths) == 2 and set(depths) <= set(cells.td)


def test_a_campaign_and_an_sbc_are_their_statuses(tmp_path):
    files = force_only_files(tmp_path)
    campaign = run_campaign(files["campaign"], workers=1, progress=False)
    text = repr(campaign)
    assert len(text) < display.MAX_REPR
    assert text.startswith("CampaignResult(name='campaign', members=1, ")
    (member,) = campaign.statuses
    assert [member, campaign.statuses[member]] == _cells(campaign._repr_html_()).td
    sbc = run_sbc(files["sbc"], run=False, progress=False)
    text = repr(sbc)
    assert text.startswith("SBCResult(name='sbc', replicates=2, counts='2 pending'")
    assert "verdict=None" in text and len(text) < display.MAX_REPR
    assert "<table>" not in sbc._repr_html_()  # nothing finished: nothing tested


def test_long_fields_and_many_rows_are_cut():
    rows = [(f"p{i}", "1", "[0, 2]", "kPa") for i in range(40)]
    text = display.headline_repr("Thing", {"path": "x" * 5000}, rows)
    assert len(text) < display.MAX_REPR
    assert "... and 28 more" in text and "xxx..." in text
    fragment = display.headline_html("Thing", {"path": "<b>"}, rows)
    assert "&lt;b&gt;" in fragment and "... and 28 more" in fragment
