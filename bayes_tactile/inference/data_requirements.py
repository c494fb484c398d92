"""How many loading points a likelihood needs: too little data refused before sampling."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from bayes_tactile.data.measurements import DataError

#: The material parameters each observable's mean sees (eqs. 10, 12), by the sampled
#: names that carry them: the force's mu0 = C1 - C2 is one parameter however many of
#: C1 and C2 are sampled.
_MEAN = {"F": (("mu0", ("C1", "C2")),), "dC": (("q", ("q",)), ("gamma", ("gamma",)))}


def fitted_parameters(observable: Any, sampled: Sequence[str]) -> list[str]:
    """The parameters the likelihood of ``observable`` fits from its points."""
    names = [
        label
        for label, carriers in _MEAN[observable.observable]
        if any(c in sampled for c in carriers)
    ]
    names += [p for p in observable.sampled_parameters() if p in sampled]
    return names


def check_enough_data(dataset: Any, sampled: Sequence[str], likelihood: Any) -> None:
    """Refuse data with fewer loading points (or depths) than the likelihood fits parameters."""
    n = dataset.n
    depths = int(np.unique(dataset.U).size)
    for observable in likelihood.observables:
        name = observable.observable
        fitted = fitted_parameters(observable, sampled)
        need_depths = 2 if name == "dC" and "gamma" in fitted else 1
        if n >= len(fitted) and depths >= need_depths:
            continue
        if n < len(fitted):
            short = (
                f"at least {len(fitted)} loading points (U > 0), one per parameter, so that "
                "the fit does not pass through every point with its noise scale driven to 0"
            )
        else:
            short = (
                f"at least {need_depths} distinct depths: at one depth (U/D_e)^gamma is a "
                "constant and q and gamma trade off exactly"
            )
        raise DataError(
            f"{dataset.source}: {n} loading point(s) (U > 0) at {depths} distinct depth(s) "
            f"cannot identify the {len(fitted)} parameters the {name} likelihood fits "
            f"({', '.join(fitted)}): it needs {short}; add measurements, or fix a parameter "
            f"('fixed = VALUE' in the prior file, a number for sigma under "
            f"[likelihood.{name}])"
        )
