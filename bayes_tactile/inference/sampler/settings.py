"""Settings of the emcee driver (the ``[sampler]`` table of a run file), checked on creation."""

from __future__ import annotations

import dataclasses
import math

from bayes_tactile.io.errors import ConfigError

__all__ = ["SamplerSettings"]


@dataclasses.dataclass(frozen=True)
class SamplerSettings:
    """Settings of the emcee driver.

    Attributes
    ----------
    ensembles : int
        Independent emcee ensembles (K >= 4 for a meaningful R-hat across them).
    walkers : int
        Walkers per ensemble (even, at least twice the number of parameters).
    chunk : int
        Steps between checkpoints (a multiple of ``check_every``).
    check_every : int
        Steps between convergence checks (emcee's documentation checks every 100).
    max_steps : int
        Cap on steps per ensemble; reaching it ends with status "not_converged".
    tau_factor : float
        Converged when every ensemble is longer than ``tau_factor`` times its
        integrated autocorrelation time (emcee's guidance: 50).
    tau_rtol : float
        ... and the tau estimate changed by less than this fraction since the last check.
    tau_stability : {"pooled", "each"}
        Which tau estimates the ``tau_rtol`` condition is applied to: ``"pooled"``
        (default), one estimate per parameter from the walkers of all ensembles
        together; ``"each"``, every ensemble's own estimate of every parameter (the
        rule of bayes_tactile 0.1.0, which waits on the noisiest of ``ensembles x
        ndim`` estimates). The ``tau_factor`` length condition always holds for every
        ensemble's own estimate.
    seed : int
        Root of every random stream of the run (numpy SeedSequence).
    init_scale : float
        Radius of the initial ball around the MAP, in units of the prior's scale.
    prior_draws : int
        Draws from the prior stored in ``posterior.nc``.
    moves : {"de-snooker", "stretch"}
        emcee proposal: differential evolution (80%) with snooker updates (20%), or
        the default stretch move.
    progress : bool
        Show a progress bar.
    """

    ensembles: int = 4
    walkers: int = 32
    chunk: int = 1000
    check_every: int = 100
    max_steps: int = 40_000
    tau_factor: float = 50.0
    tau_rtol: float = 0.01
    tau_stability: str = "pooled"
    seed: int = 1430
    init_scale: float = 1e-3
    prior_draws: int = 4000
    moves: str = "de-snooker"
    progress: bool = True

    def __post_init__(self) -> None:
        ints = {
            "ensembles": 1,
            "walkers": 2,
            "chunk": 1,
            "check_every": 1,
            "max_steps": 1,
            "prior_draws": 1,
        }
        for name, low in ints.items():
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < low:
                raise ConfigError(f"sampler.{name} = {value!r}: must be an integer >= {low}")
        if self.walkers % 2:
            raise ConfigError(
                f"sampler.walkers = {self.walkers}: must be even (emcee's stretch move)"
            )
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ConfigError(f"sampler.seed = {self.seed!r}: must be a non-negative integer")
        for name in ("tau_factor", "tau_rtol", "init_scale"):
            value = getattr(self, name)
            if (
                isinstance(value, bool)
                or not isinstance(value, (int, float))
                or not (math.isfinite(value) and value > 0)
            ):
                raise ConfigError(f"sampler.{name} = {value!r}: must be a positive number")
        if self.chunk % self.check_every:
            raise ConfigError(
                f"sampler.chunk = {self.chunk} must be a multiple of "
                f"sampler.check_every = {self.check_every}"
            )
        if self.max_steps < self.chunk:
            raise ConfigError(
                f"sampler.max_steps = {self.max_steps} is below sampler.chunk = {self.chunk}"
            )
        if self.tau_stability not in ("pooled", "each"):
            raise ConfigError(
                f"sampler.tau_stability = {self.tau_stability!r}; allowed: 'pooled', 'each'"
            )
        if self.moves not in ("de-snooker", "stretch"):
            raise ConfigError(f"sampler.moves = {self.moves!r}; allowed: 'de-snooker', 'stretch'")
        if not isinstance(self.progress, bool):
            raise ConfigError(f"sampler.progress = {self.progress!r}: must be true or false")
