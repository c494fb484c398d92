"""Prior distributions of the model parameters, read from declarative TOML files.

The package, in the style of bilby's prior package (without ``eval``):

* :mod:`.registry`: the parameter registry, the one parameter order used everywhere,
  units and the eq. 15 aliases ``C10``, ``C01``;
* :mod:`.distributions`: the distribution families, each a small class holding its
  parameters, delegating to ``scipy.stats`` and writing one vectorised log density;
* :mod:`.joint`: the joint prior :class:`Prior`, the product of the marginals
  restricted to ``mu0 = C1 - C2 > 0`` and positive ``q``, ``sigma_*``, ``nu_*``, and
  its one vectorised density :meth:`Prior.log_density`;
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
