"""Settings of the emcee driver (the ``[sampler]`` table of a run file), checked on creation."""

from __future__ import annotations

import dataclasses
import math

from bayes_tactile.inference.convergence import ESS_MIN
from bayes_tactile.inference.priors.registry import PARAMETERS
from bayes_tactile.inference.sampler.kept import MAX_KEPT_DRAWS
from bayes_tactile.io.errors import ConfigError
from bayes_tactile.io.limits import machine_memory

#: Memory a run holds at its peak, in units of its chain's bytes (see the module docstring).
PEAK_FACTOR = 8
#: float64 values stored per prior draw: every parameter and the four derived quantities
#: (mu0, C10, C01, q_eps_r).
PRIOR_DRAW_VALUES = len(PARAMETERS) + 4


#: The convergence rules of ``sampler.stop``.
STOP_RULES = ("ess",)


@dataclasses.dataclass(frozen=True)
class SamplerSettings:
    """Settings of the emcee driver."""

    ensembles: int = 4
    walkers: int = 32
    chunk: int = 1000
    check_every: int = 100
    max_steps: int = 40_000
    stop: str = "ess"
    stop_early: bool = True
    tau_factor: float = 50.0
    ess_target: float = ESS_MIN
    seed: int = 1430
    init_scale: float = 1e-3
    prior_draws: int = 4000
    moves: str = "adaptive"
    adapt_steps: int = 300
    progress: bool = True

    def __post_init__(self) -> None:
        ints = {
            "ensembles": 2,
            "walkers": 2,
            "chunk": 1,
            "check_every": 1,
            "max_steps": 1,
            "prior_draws": 1,
            "adapt_steps": 2,
        }
        for name, low in ints.items():
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < low:
                why = (
                    " (R-hat compares independent ensembles and needs two)"
                    if name == "ensembles"
                    else ""
                )
                raise ConfigError(f"sampler.{name} = {value!r}: must be an integer >= {low}{why}")
        if self.walkers % 2:
            raise ConfigError(
                f"sampler.walkers = {self.walkers}: must be even (emcee's stretch move)"
            )
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ConfigError(f"sampler.seed = {self.seed!r}: must be a non-negative integer")
        for name in ("tau_factor", "ess_target", "init_scale"):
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
        if self.ess_target > MAX_KEPT_DRAWS:
            raise ConfigError(
                f"sampler.ess_target = {self.ess_target!r}: at most {MAX_KEPT_DRAWS}, the draws "
                "posterior.nc keeps, whose ESS is about that many at most"
            )
        if self.stop not in STOP_RULES:
            raise ConfigError(
                f"sampler.stop = {self.stop!r}; allowed: " + ", ".join(map(repr, STOP_RULES))
            )
        if self.moves not in ("adaptive", "de-snooker", "stretch"):
            raise ConfigError(
                f"sampler.moves = {self.moves!r}; allowed: 'adaptive', 'de-snooker', 'stretch'"
            )

        for name in ("progress", "stop_early"):
            if not isinstance(getattr(self, name), bool):
                raise ConfigError(
                    f"sampler.{name} = {getattr(self, name)!r}: must be true or false"
                )
        self.check_memory(1)

    def to_table(self) -> dict:
        """The settings as a ``[sampler]`` table (a run's resolved configuration and its hash)."""
        return dataclasses.asdict(self)

    @property
    def adapt_at(self) -> int:
        """The step at which the adaptive moves fit their proposal; 0 when they do not."""
        if self.moves != "adaptive" or self.max_steps < self.adapt_steps + self.check_every:
            return 0
        return self.adapt_steps

    def chain_bytes(self, parameters: int) -> int:
        """Bytes of the chain: ``walkers x max_steps x parameters x 8 x ensembles``."""
        return self.walkers * self.max_steps * parameters * 8 * self.ensembles

    def check_memory(self, parameters: int, memory: int | None = None) -> None:
        """Refuse settings whose run would not fit in memory with ``parameters`` sampled."""
        memory = machine_memory() if memory is None else memory
        if memory is None:
            return
        budget = memory // PEAK_FACTOR
        need = self.chain_bytes(parameters)
        if need > budget:
            defaults = {f.name: f.default for f in dataclasses.fields(self)}
            key = max(
                ("walkers", "max_steps", "ensembles"),
                key=lambda k: getattr(self, k) / defaults[k],
            )
            per_unit = need // getattr(self, key)
            top = budget // per_unit
            low = {
                "walkers": "2",
                "max_steps": f"sampler.chunk ({self.chunk})",
                "ensembles": "2",
            }[key]
            if key == "walkers":
                top -= top % 2
            also = (
                f", so sampler.chunk must come down to {top} or less too"
                if key == "max_steps" and self.chunk > top
                else ""
            )
            raise ConfigError(
                f"sampler.{key} = {getattr(self, key)}: the chain needs walkers x max_steps x "
                f"parameters x 8 bytes x ensembles = {self.walkers} x {self.max_steps} x "
                f"{parameters} x 8 x {self.ensembles} = {need:.3g} bytes and a run holds about "
                f"{PEAK_FACTOR} times its chain ({PEAK_FACTOR * need:.3g} bytes), more than this "
                f"machine's {memory:.3g} bytes of memory (os.sysconf); allowed with the other "
                f"settings as given: {low} <= {key} <= {top}{also}"
            )
        prior_need = self.prior_draws * PRIOR_DRAW_VALUES * 8
        if prior_need > budget:
            top = budget // (PRIOR_DRAW_VALUES * 8)
            raise ConfigError(
                f"sampler.prior_draws = {self.prior_draws}: the prior draws need prior_draws x "
                f"{PRIOR_DRAW_VALUES} values x 8 bytes = {prior_need:.3g} bytes and building "
                f"them holds about {PEAK_FACTOR} times that ({PEAK_FACTOR * prior_need:.3g} "
                "bytes), more than this machine's "
                f"{memory:.3g} bytes of memory (os.sysconf); allowed: 1 <= prior_draws <= {top}"
            )
