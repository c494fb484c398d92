"""Prior distributions of the model parameters, read from declarative TOML files.

The package, in the style of bilby's prior package (without ``eval``):

* :mod:`.registry`: the parameter registry, the one parameter order used everywhere,
  units and the eq. 15 aliases ``C10``, ``C01``;
* :mod:`.distributions`: the distribution families, each with ONE log density
  (:meth:`Distribution.log_density`), vectorised over an array of values;
* :mod:`.joint`: the joint prior :class:`Prior`, the product of the marginals
  restricted to ``mu0 = C1 - C2 > 0`` and positive ``q``, ``sigma_*``, ``nu_*``;
* :mod:`.compiled`: the joint prior compiled into one function of sampler columns
  (:func:`compile_prior`), calling the same family densities;
* :mod:`.files`: the TOML prior-file parser (:func:`load_prior`).

Inside, every distribution is on the canonical parameters in SI units:
``C1``, ``C2`` [Pa] (a ``[C10]`` or ``[C01]`` table becomes a distribution of
``C1 = 2 C10`` or ``C2 = -2 C01`` through :class:`Affine`, eq. 15 and docs/paper.md
§7), ``q``, ``gamma`` [-], and the noise parameters the likelihoods use:
``sigma_F`` [N], ``sigma_F_rel`` [-], ``nu_F`` [-], ``sigma_dC`` [F],
``sigma_dC_rel`` [-], ``nu_dC`` [-].

Positivity is checked on the support, not on a sample: a prior for ``q``, ``sigma_*``
or ``nu_*`` must have support in ``[0, inf)`` (uniform with ``lower >= 0``,
lognormal, halfnormal, truncnormal with ``lower >= 0``, or fixed ``> 0``), and the
value 0 itself gets ``-inf``. For ``nu_*`` put most of the mass above 1 (a Student-t
with ``nu < 1`` has no mean); this is advice, not enforced.
"""

from __future__ import annotations

from typing import Any

#: Where each public name lives. Loaded on first use (PEP 562), so importing the
#: registry (the parameter names, as the sampler settings and a run directory's
#: reader do) does not pull in scipy.stats with the distribution families.
_HOME = {
    **dict.fromkeys(("CompiledPrior", "compile_prior"), "compiled"),
    **dict.fromkeys(
        (
            "DISTRIBUTIONS",
            "Affine",
            "Distribution",
            "Fixed",
            "HalfNormal",
            "LogNormal",
            "Normal",
            "PriorError",
            "StudentT",
            "TruncNormal",
            "Uniform",
            "affine",
        ),
        "distributions",
    ),
    **dict.fromkeys(
        (
            "MAX_BYTES",
            "PRIORS_DIR",
            "SHIPPED_PRIORS",
            "load_prior",
            "prior_from_mapping",
            "prior_from_toml",
        ),
        "files",
    ),
    **dict.fromkeys(("MIN_CONSTRAINT_PROBABILITY", "Prior", "PriorEntry"), "joint"),
    **dict.fromkeys(
        (
            "ALIASES",
            "NOISE_PARAMETERS",
            "PARAMETERS",
            "POSITIVE_PARAMETERS",
            "REQUIRED",
            "UNITS",
        ),
        "registry",
    ),
}


def __getattr__(name: str) -> Any:
    if name not in _HOME:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    # Static imports, one per home (no import by computed name: tests/test_bad_input.py).
    home = _HOME[name]
    if home == "compiled":
        from bayes_tactile.inference.priors import compiled as module
    elif home == "distributions":
        from bayes_tactile.inference.priors import distributions as module
    elif home == "files":
        from bayes_tactile.inference.priors import files as module
    elif home == "joint":
        from bayes_tactile.inference.priors import joint as module
    else:
        from bayes_tactile.inference.priors import registry as module
    return getattr(module, name)


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_HOME))


#: Every name above, each loaded from its home on first use.
__all__ = list(_HOME)
