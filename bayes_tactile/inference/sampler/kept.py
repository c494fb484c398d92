"""Which steps of a run are kept: the burn-in, the thinning, and the cap on kept draws."""

from __future__ import annotations

import math

import numpy as np

#: Most draws ``posterior.nc`` keeps (all ensembles), which bounds the file's size; the
#: ESS of what is kept is reported either way.
MAX_KEPT_DRAWS = 8000


def burn_and_thin(tau: np.ndarray, origin: int) -> tuple[int, int]:
    """Burn-in ``origin + 2 max(tau)`` and thinning ``ceil(max(tau))`` steps."""
    tau_max = float(np.max(tau))
    return int(origin) + int(np.ceil(2.0 * tau_max)), max(1, int(np.ceil(tau_max)))


def kept_steps(
    tau: np.ndarray, origin: int, steps: int, ensembles: int, walkers: int
) -> tuple[int, int]:
    """Burn-in and thinning of a chain of ``steps`` steps: :func:`burn_and_thin`, capped."""
    burn, thin = burn_and_thin(tau, origin)
    after = steps - burn
    if after > 0 and walkers and ensembles:
        # At most this many kept steps: ceil(after / thin) <= most.
        most = max(1, MAX_KEPT_DRAWS // (ensembles * walkers))
        thin = max(thin, math.ceil(after / most))
    return burn, thin
