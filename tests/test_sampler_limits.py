"""Sampler settings that could not complete are refused before any work.

``walkers = 2000000000``, ``prior_draws = 100000000000``, ``chunk = max_steps =
100000000000`` and ``ensembles = 1000000000`` would allocate TiB (or hang spawning
seeds); ``ensembles = 1`` sampled and then failed at the summary. Each is refused by
SamplerSettings, with one line naming the key, the value and the allowed range, and
exit 2 before the run directory exists. The memory bound is checked against known
answers (bytes = walkers x max_steps x parameters x 8 x ensembles, times PEAK_FACTOR).
"""

from __future__ import annotations

import pytest

from bayes_tactile.cli.app import main
from bayes_tactile.inference.sampler import SamplerSettings
from bayes_tactile.inference.sampler.settings import (
    PEAK_FACTOR,
    PRIOR_DRAW_VALUES,
    machine_memory,
)
from bayes_tactile.io.errors import ConfigError, UserError

from .fault_helpers import one_line, tree, write_fault_run

HUGE = 100_000_000_000


@pytest.mark.parametrize(
    ("table", "key", "value", "allowed"),
    [
        ({"walkers": 2_000_000_000}, "walkers", 2_000_000_000, "2 <= walkers <= "),
        ({"prior_draws": HUGE}, "prior_draws", HUGE, "1 <= prior_draws <= "),
        ({"chunk": HUGE, "max_steps": HUGE}, "max_steps", HUGE, f"sampler.chunk ({HUGE}) <= "),
        ({"ensembles": 1_000_000_000}, "ensembles", 1_000_000_000, "2 <= ensembles <= "),
    ],
)
def test_settings_that_exceed_memory_are_refused_in_one_line_before_any_work(
    tmp_path, capsys, table, key, value, allowed
):
    memory = machine_memory()
    if memory is None:
        pytest.skip("os.sysconf does not give this machine's memory: no memory bound")
    run_file = write_fault_run(tmp_path, name="huge", **table)
    before = tree(tmp_path)
    assert main(["run", str(run_file), "--no-progress"]) == 2
    err = one_line(capsys.readouterr().err)
    assert err.startswith(f"bayes-tactile run: error: {run_file}: sampler.{key} = {value}: ")
    assert f"this machine's {memory:.3g} bytes of memory (os.sysconf)" in err
    assert f"allowed: {allowed}" in err or f"given: {allowed}" in err
    assert tree(tmp_path) == before  # no run directory, nothing written


def test_one_ensemble_is_refused_because_r_hat_needs_two(tmp_path, capsys):
    run_file = write_fault_run(tmp_path, name="one", ensembles=1)
    before = tree(tmp_path)
    assert main(["run", str(run_file), "--no-progress"]) == 2
    assert one_line(capsys.readouterr().err) == (
        f"bayes-tactile run: error: {run_file}: sampler.ensembles = 1: must be an integer >= 2 "
        "(R-hat compares independent ensembles and needs two)"
    )
    assert tree(tmp_path) == before


def test_memory_bound_known_answers():
    s = SamplerSettings(ensembles=4, walkers=32, max_steps=40_000)
    need = 32 * 40_000 * 4 * 8 * 4  # walkers x max_steps x parameters x 8 x ensembles
    assert s.chain_bytes(4) == need == 163_840_000
    s.check_memory(4, memory=PEAK_FACTOR * need)  # exactly enough
    with pytest.raises(ConfigError) as refused:
        s.check_memory(4, memory=PEAK_FACTOR * need - 1)
    # Every key is at its default, so the first (walkers) is named; one byte short of
    # 32 walkers leaves 31, rounded down to even.
    message = str(refused.value)
    assert message.startswith("sampler.walkers = 32: the chain needs walkers x max_steps x ")
    assert "32 x 40000 x 4 x 8 x 4 = 1.64e+08 bytes" in message
    assert message.endswith("allowed with the other settings as given: 2 <= walkers <= 30")
    SamplerSettings(ensembles=4, walkers=30, max_steps=40_000).check_memory(
        4, memory=PEAK_FACTOR * need - 1
    )
    assert isinstance(refused.value, UserError) and isinstance(refused.value, ValueError)


def test_prior_draws_bound_known_answer():
    small = {"walkers": 2, "chunk": 1000, "max_steps": 1000, "ensembles": 2}
    memory = PEAK_FACTOR * 1000 * PRIOR_DRAW_VALUES * 8  # exactly 1000 draws
    assert PEAK_FACTOR * SamplerSettings(**small).chain_bytes(1) < memory  # the chain fits
    SamplerSettings(**small, prior_draws=1000).check_memory(1, memory=memory)
    with pytest.raises(ConfigError, match=r"prior_draws = 1001: .* 1 <= prior_draws <= 1000$"):
        SamplerSettings(**small, prior_draws=1001).check_memory(1, memory=memory)
