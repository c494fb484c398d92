"""The reported ESS of the paper's posterior against the spread of independent ensembles.

tests/test_ess_calibration.py checks the MCSE on a Gaussian target; this checks it where
it matters, on ``runs/paper-table1.toml`` with its default sampler: 48 seeds (5000-5047),
4 independent ensembles each. Each ensemble's posterior mean is expressed in the MCSE
the package reports (benchmarks/ess_spread.py, ``standardised_spread``); if the reported
ESS is right their mean square is chi2(n - 1) / (n - 1) with n = 192. The band is that
distribution's 0.125% and 99.875% quantiles ([0.72, 1.34]: 99.75% for each of the four
quantities, 99% for all four together). The default moves give 0.88-1.21 on these
seeds and 0.87-1.04 on seeds 6000-6047. What the test can show: an ESS overstated about 1.6 times or more (the
statistic's sd is about 0.1 when the means are Gaussian, more when rare long stays in
the tails make them heavy-tailed); smaller overstatements are the benchmark's to
measure (``python -m benchmarks.ess_spread``, RESULTS.md sections l. and n.). About
1.5 minutes on one core.
"""

from __future__ import annotations

import pytest
from scipy import stats

from benchmarks import ess_spread


@pytest.mark.slow
def test_reported_ess_of_the_paper_posterior_matches_the_spread_of_independent_ensembles():
    runs = ess_spread.collect(48)
    for name in ess_spread.QUANTITIES:
        value, n = ess_spread.standardised_spread(runs, name)
        lo, hi = stats.chi2.ppf([0.00125, 0.99875], n - 1) / (n - 1)
        assert lo <= value <= hi, (name, value, lo, hi)
