"""The peers benchmark (benchmarks/peers.py) without its peers: it says so, and fails nothing.

NumPyro and PyMC are an optional extra (`bench`) that the test venv never has; the
benchmark must then report "peer not installed" for each, run nothing, and its report
must render. Cost: building the paper problem, well under a second.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from benchmarks import peer_models, peers


@pytest.fixture(autouse=True)
def _no_peers():
    if any(peers.installed(p) for p in peers.PEERS):
        pytest.skip("a peer is installed here: the benchmark would run it (make bench-peers)")


def test_reports_peer_not_installed(tmp_path):
    result = peers.bench_peers(rounds=1, sizes=("paper", 50), workdir=tmp_path)
    size = result["sizes"]["paper"]
    assert size["data_points"] == 5
    assert size["peers"] == {
        "numpyro": {"status": "peer not installed"},
        "pymc": {"status": "peer not installed"},
    }
    assert "ours" not in size  # nothing to compare against: nothing timed
    assert result["sizes"]["50"]["data_points"] == 50  # a synthetic run file was written
    text = "\n".join(peers.peers_lines(result))
    assert text.count("peer not installed") == 4


def test_expert_jacobian_is_the_change_of_variables():
    # log p_z(z) = log p_u(u) + log|du/dz|: the package's own density pushed through the
    # map must agree with the Jacobian stated in peer_models, up to a constant. Checked
    # by finite differences of u(z): central, step 1e-6 in z, so truncation ~1e-12 and
    # rounding ~1e-16 * |u| / 1e-6 ~ 1e-10 relative per entry; 1e-7 on the log-det.
    c = {"s_C": 1e6}
    rng = np.random.default_rng(3)
    u = peers.check_points(rng, 5)
    z, jac = peer_models.unconstrained_from_package("expert", u, c)
    sqrt2_s = math.sqrt(2.0) * c["s_C"]

    def u_of(zrow):
        mu0 = math.exp(zrow[0]) * peer_models.KPA
        t = zrow[1] * sqrt2_s
        return np.array(
            [(mu0 + t) / 2, (t - mu0) / 2, *zrow[2:5], zrow[5] + math.log(peer_models.FF)]
        )

    logdets = []
    for row in z:
        assert np.allclose(u_of(row), u[len(logdets)], rtol=1e-12)
        h = 1e-6
        J = np.column_stack([(u_of(row + h * e) - u_of(row - h * e)) / (2 * h) for e in np.eye(6)])
        logdets.append(math.log(abs(np.linalg.det(J))))
    diff = np.asarray(logdets) - jac
    assert np.ptp(diff) < 1e-7  # the same constant at every point
