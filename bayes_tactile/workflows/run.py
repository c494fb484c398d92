"""One calibration run: a run file in, a run directory out.

The run directory holds ``chain.h5`` (the emcee HDF5 backend, one group per ensemble:
the checkpoint), ``posterior.nc`` (:mod:`bayes_tactile.rundir.posterior_file`),
``config.json`` and ``config.toml``, and ``summary.json``, written last and sealed with
the hashes of the files (:func:`bayes_tactile.rundir.read.seal_summary`): its presence
marks a finished run. The directory carries the marker ``.bayes_tactile.json`` (kind
``run``); a folder of files without it is refused before anything is written.

Faults (docs/faults.md lists each with the test that shows it): every input that can
be refused is refused before the directory is touched, and a run that fails before
its first checkpoint leaves the directory as it found it; a finished run is never
overwritten without ``force`` (``replaced-<time>/``); a second process is refused;
an interrupted run resumes from a checkpoint verified against the log-posterior,
else from ``chain.h5.prev``, else clean; a failed write raises
:class:`~bayes_tactile.io.files.OutputError` naming the file and what is intact.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import hashlib
import json
import os
import platform
import sys
from collections.abc import Callable
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

from bayes_tactile import __version__
from bayes_tactile.data.csv_reader import load_dataset
from bayes_tactile.data.design_checks import check_against_design, fitted_warnings, scale_warnings
from bayes_tactile.data.measurements import Dataset
from bayes_tactile.inference.data_requirements import check_enough_data
from bayes_tactile.inference.posterior import LogPosterior
from bayes_tactile.inference.priors.files import load_prior
from bayes_tactile.inference.sampler import (
    CheckpointError,
    SamplingResult,
    run_ensembles,
)
from bayes_tactile.inference.sampler.adapt import PROPOSAL_K_GOOD, PROPOSAL_K_MAX
from bayes_tactile.inference.sampler.checkpoint import (
    CHECKPOINT,
    PREVIOUS,
    keep_previous,
    recover_checkpoint,
    write_failure,
)
from bayes_tactile.io.errors import ConfigError, UserError
from bayes_tactile.io.files import (
    MARKER,
    OutputError,
    atomic_write_json,
    atomic_write_text,
    check_output_directory,
    directory_lock,
    json_or_none,
    marker_kind,
    move_aside,
    remove_stale_temporaries,
    safe_child,
    write_marker,
)
from bayes_tactile.rundir import display
from bayes_tactile.rundir.posterior_file import (
    build_inference_data,
    post_burn_values,
    summarise,
    write_posterior_file,
)
from bayes_tactile.rundir.read import (
    FAILED,
    Run,
    RunDirectoryError,
    load_run,
    non_finite_entries,
    seal_summary,
    without_non_finite,
)
from bayes_tactile.workflows.config import RunConfig, check_run_name, load_run_config
from bayes_tactile.workflows.echo import echo_lines, understood

RUN_FILES = ["summary.json", "posterior.nc", CHECKPOINT, PREVIOUS, "config.json", "config.toml"]
#: Marker kind of a run directory (:data:`bayes_tactile.io.files.MARKER`).
RUN_KIND = "run"
#: Prior draws at which the log-posterior must be finite somewhere before a run starts.
START_DRAWS = 2000
#: The dependencies whose versions summary.json records.
_VERSIONED = "numpy scipy emcee arviz h5py h5netcdf xarray corner matplotlib".split()


class ResultExistsError(UserError, ValueError):
    """A finished result is in the way (pass ``force=True`` to move it aside)."""


class RunFailedError(UserError, ValueError):
    """The run's results hold a non-finite value: recorded as a failed run, stated once."""


@dataclasses.dataclass(repr=False)
class RunOutcome(display.Headline):
    """What :func:`run` did: the directory, the status and (when finished) the summary.

    A finished run is also there as the ecosystem reads it: :attr:`idata`, the
    posterior as the installed ArviZ's type, and :attr:`run`, the directory read back
    (:func:`~bayes_tactile.rundir.read.load_run`: ``outcome.run.draws()``, the data).
    """

    directory: Path
    status: str
    summary: dict[str, Any] | None
    sampling: SamplingResult | None
    messages: list[str]

    def _headline(self) -> tuple[dict[str, Any], list[tuple[str, str, str, str]]]:
        fields: dict[str, Any] = {"directory": str(self.directory), "status": self.status}
        if self.summary is not None:
            fields["converged"] = bool(self.summary.get("converged"))
        fields["messages"] = len(self.messages)
        return fields, display.parameter_rows(self.summary)

    @functools.cached_property
    def run(self) -> Run:
        """The finished run directory, read back and verified (:func:`load_run`)."""
        if self.summary is None:
            raise RunDirectoryError(
                f"{self.directory}: the run is {self.status}, not finished: no posterior to "
                "read (run it again to resume)"
            )
        return load_run(self.directory)

    @property
    def idata(self) -> Any:
        """``posterior.nc`` as the installed ArviZ's type (InferenceData, or 1.x's DataTree)."""
        return self.run.idata


@dataclasses.dataclass
class _Job:
    """A run's checked inputs, its directory and its messages, shared by its steps."""

    cfg: RunConfig
    dataset: Dataset
    prior: Any
    log_posterior: LogPosterior
    fingerprint: str
    out_dir: Path
    on_message: Callable[[str], None] | None
    messages: list[str] = dataclasses.field(default_factory=list)

    def hashes(self) -> dict[str, str]:
        """The hashes of the configuration, the data and the prior, as config.json has them."""
        return {
            "config_hash": self.cfg.config_hash(),
            "data_sha256": self.dataset.sha256,
            "prior_sha256": self.prior.sha256,
        }

    def note(self, message: str) -> None:
        self.messages.append(message)
        if self.on_message is not None:
            self.on_message(message)


def versions() -> dict[str, str]:
    """Versions of Python, bayes_tactile and its numerical dependencies."""
    out = {"python": platform.python_version(), "bayes_tactile": __version__}
    for name in _VERSIONED:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:  # pragma: no cover
            out[name] = "not installed"
    return out


def _fingerprint(cfg: RunConfig, dataset: Dataset, prior: Any) -> str:
    inputs = {"config": cfg.config_hash(), "data": dataset.sha256, "prior": prior.sha256}
    text = json.dumps({**inputs, "version": __version__}, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()


def run_directory(cfg: RunConfig, out: str | Path | None = None) -> Path:
    """The run directory of ``cfg``: ``out``, or ``<run file's folder>/<name>`` (checked)."""
    if out is not None:
        return Path(out)
    check_run_name(cfg.name, cfg.source)
    return safe_child(Path(cfg.source).resolve().parent, cfg.name)


def load_finished(config: str | Path | RunConfig, *, out: str | Path | None = None) -> RunOutcome:
    """The outcome of a finished run, read from its ``summary.json`` (nothing is sampled)."""
    cfg = config if isinstance(config, RunConfig) else load_run_config(config)
    directory = run_directory(cfg, out)
    finished = load_run(directory)  # verified: schema and the hashes of every file
    summary = dict(finished.summary)
    return RunOutcome(directory, summary["status"], summary, None, list(finished.messages))


def mark_run_directory(directory: str | Path) -> None:
    """Mark ``directory`` (which exists) as a run directory, if it is not marked yet."""
    if marker_kind(directory) != RUN_KIND:
        write_marker(directory, RUN_KIND, written_by=f"bayes_tactile {__version__}")


def _check_startable(cfg: RunConfig, log_posterior: LogPosterior, prior: Any) -> None:
    """Refuse, before anything is written, a run the sampler could not start."""
    ndim = len(log_posterior.sampler_names)
    walkers = cfg.sampler.walkers
    if walkers < 2 * ndim:
        raise ConfigError(
            f"{cfg.source}: sampler.walkers = {walkers}: emcee needs at least 2 * {ndim} = "
            f"{2 * ndim} walkers for the {ndim} sampled parameters {list(log_posterior.names)}"
        )
    if ndim == 0:
        raise ConfigError(
            f"{cfg.source}: the prior ({cfg.prior}) fixes every parameter: nothing to sample"
        )
    rng = np.random.default_rng(np.random.SeedSequence([cfg.sampler.seed, 2]))
    draws = log_posterior.to_sampler(log_posterior.pack(prior.sample(rng, START_DRAWS)))
    if not np.any(np.isfinite(log_posterior(draws))):
        raise ConfigError(
            f"{cfg.source}: the log-posterior is -inf at all {START_DRAWS} draws from the prior "
            f"({cfg.prior}): the data ({cfg.dataset}) sit where the prior has no mass under this "
            "likelihood; widen the prior or the noise scale"
        )


def _undo(out_dir: Path, existed: bool, before: set[str], moved: Path | None) -> None:
    """Put a run directory back as it was (a run that failed before its first checkpoint)."""
    for name in ("config.json", "config.toml", PREVIOUS, MARKER, ".lock"):
        if name not in before:
            with contextlib.suppress(OSError):
                (out_dir / name).unlink()
    if moved is not None:
        for entry in moved.iterdir():
            with contextlib.suppress(OSError):
                os.replace(entry, out_dir / entry.name)
        with contextlib.suppress(OSError):
            moved.rmdir()
    if not existed:
        with contextlib.suppress(OSError):
            out_dir.rmdir()


def _inputs(cfg: RunConfig) -> tuple[Dataset, Any, LogPosterior]:
    """The data, prior and log-posterior of a run, checked before its directory is touched."""
    dataset = load_dataset(cfg.dataset)
    check_against_design(dataset, cfg.design)
    prior = load_prior(cfg.prior)
    log_posterior = LogPosterior(dataset, cfg.design, prior, cfg.likelihood)
    check_enough_data(dataset, log_posterior.names, cfg.likelihood)
    _check_startable(cfg, log_posterior, prior)
    return dataset, prior, log_posterior


def _lock(stack: contextlib.ExitStack, out_dir: Path, existed: bool) -> None:
    """Hold the run directory's lock for ``stack``; a folder made only for it is removed."""
    try:
        stack.enter_context(directory_lock(out_dir))
    except OutputError:
        if not existed:
            with contextlib.suppress(OSError):
                out_dir.rmdir()
        raise


def _take_over(out_dir: Path, state: str, force: bool, note: Callable[[str], None]) -> None:
    """Mark the locked run directory, clear dead temporaries, refuse a finished run."""
    if state != "ours":
        mark_run_directory(out_dir)
    remove_stale_temporaries(out_dir, [*RUN_FILES, MARKER])
    if (out_dir / "summary.json").exists() and not force:
        failure = _recorded_failure(out_dir / "summary.json")
        what = "a finished run" if failure is None else f"a failed run ({failure})"
        raise ResultExistsError(
            f"{out_dir}: holds {what} (summary.json); pass --force to move it to "
            "replaced-<time>/ and run again"
        )


def _recorded_failure(path: Path) -> str | None:
    """The ``failure`` a failed run's summary.json records, or None for any other file."""
    summary = json_or_none(path)
    if isinstance(summary, dict) and summary.get("status") == FAILED:
        return str(summary.get("failure", "no reason recorded"))
    return None


def _resume_point(job: _Job) -> None:
    """Find the checkpoint to resume from (kept as chain.h5.prev), then write the config files."""
    cfg, out_dir = job.cfg, job.out_dir
    resume_from = recover_checkpoint(
        out_dir,
        job.log_posterior,
        cfg.sampler,
        job.fingerprint,
        job.note,
        configuration=("config.json", "config.toml"),
    )
    resolved = {**cfg.to_dict(), **job.hashes(), "written_by": f"bayes_tactile {__version__}"}
    atomic_write_json(out_dir / "config.json", resolved)
    if Path(cfg.source).is_file():
        atomic_write_text(out_dir / "config.toml", Path(cfg.source).read_text(encoding="utf-8"))
    if resume_from:
        keep_previous(out_dir)
        job.note(f"resumed from the checkpoint at step {resume_from} of each ensemble")


def run(
    config: str | Path | RunConfig,
    *,
    out: str | Path | None = None,
    force: bool = False,
    progress: bool | None = None,
    stop_after_chunks: int | None = None,
    command: list[str] | None = None,
    on_message: Callable[[str], None] | None = None,
) -> RunOutcome:
    """Run (or resume) one calibration and write its run directory.

    Parameters
    ----------
    config : path or RunConfig
        Run file (TOML) or a parsed configuration.
    out : path, optional
        Run directory; default ``<run file's folder>/<name>``.
    force : bool
        Move a finished result aside (``replaced-<time>/``) and run again.
    progress : bool, optional
        Override the run file's progress bar setting.
    stop_after_chunks : int, optional
        Stop after this many chunks (the checkpoint is kept); for interruption tests.
    command : list of str, optional
        Command line to record.
    on_message : callable, optional
        Called with each message (checkpoint fallback, resume, moved results) when it
        arises; the messages are also returned and stored in ``summary.json``.

    Returns
    -------
    RunOutcome
        ``directory``, ``status``, ``summary`` (``summary.json``), ``messages``; for a
        finished run ``outcome.idata``, the posterior as the installed ArviZ's type
        (``arviz.summary(outcome.idata)``), and ``outcome.run``, the directory read
        back (:func:`bayes_tactile.load_run`: ``outcome.run.draws()``).

    Raises
    ------
    ResultExistsError
        A finished result exists and ``force`` is false.
    bayes_tactile.io.files.ForeignDirectoryError
        ``out`` holds files and is not a run directory (no marker);
        nothing is written, moved or deleted.
    bayes_tactile.io.files.LockedError
        Another process writes the directory.
    bayes_tactile.io.files.OutputError
        A file could not be written (disk full, read-only); the message names it and
        what is intact.
    ValueError
        Invalid configuration, data or prior (file, key and reason named), or a run
        that cannot start (too few walkers, a posterior that is zero at every prior
        draw); nothing is written.
    """
    cfg = config if isinstance(config, RunConfig) else load_run_config(config)
    out_dir = run_directory(cfg, out)
    dataset, prior, log_posterior = _inputs(cfg)
    fingerprint = _fingerprint(cfg, dataset, prior)
    job = _Job(cfg, dataset, prior, log_posterior, fingerprint, out_dir, on_message)
    note = job.note
    show_progress = cfg.sampler.progress if progress is None else progress
    state = check_output_directory(out_dir, RUN_KIND, what="run directory")
    existed = out_dir.is_dir()
    before = set(os.listdir(out_dir)) if existed else set()
    checkpoint = out_dir / CHECKPOINT
    with contextlib.ExitStack() as stack:
        _lock(stack, out_dir, existed)
        moved = None
        try:
            _take_over(out_dir, state, force, note)
            if force:
                moved = move_aside(out_dir, RUN_FILES)
                if moved is not None:
                    note(f"moved the previous result to {moved}")
            _resume_point(job)
            for text in dataset.notes:
                note(f"note: {text}")
            for warning in scale_warnings(dataset, cfg.design):
                note(f"WARNING: {warning}")
            # "This is what I understood", once every check has passed; shown,
            # not kept among the run's messages (a report rebuilds it with understood()).
            if on_message is not None:
                on_message("\n".join(echo_lines(understood(cfg, dataset, prior))))
            result = _sample(job, stop_after_chunks, show_progress)
            done = result.steps >= cfg.sampler.max_steps or result.stop_reason is not None
            if not (result.converged or done):
                return RunOutcome(out_dir, "interrupted", None, result, job.messages)
            outcome = _finish(job, result, command)
        except BaseException:
            if not checkpoint.exists():
                _undo(out_dir, existed, before, moved)
            raise
        # Finished: the fallback is no longer needed.
        with contextlib.suppress(OSError):
            (out_dir / PREVIOUS).unlink()
        return outcome


def _sample(job: _Job, stop_after_chunks: int | None, show_progress: bool) -> SamplingResult:
    """Run or resume the sampler; a checkpoint the sampler itself refuses is moved aside."""
    cfg, log_posterior, prior = job.cfg, job.log_posterior, job.prior
    checkpoint = job.out_dir / CHECKPOINT
    bar = None
    if show_progress:
        from bayes_tactile.io.progress import progress_bar

        # Steps per ensemble; the total is set once the stopping rule can expect one.
        bar = progress_bar(total=None, desc=cfg.name, unit="step", leave=False)
        bar.set_postfix_str("finding the MAP start")

    def sample() -> SamplingResult:
        return run_ensembles(
            log_posterior,
            log_posterior.sampler_names,
            lambda rng, n: log_posterior.to_sampler(log_posterior.pack(prior.sample(rng, n))),
            cfg.sampler,
            mode_objective=log_posterior.mode_objective,
            checkpoint=checkpoint,
            fingerprint=job.fingerprint,
            stop_after_chunks=stop_after_chunks,
            progress_bar=bar,
        )

    try:
        try:
            return sample()
        except CheckpointError as err:
            bad = move_aside(job.out_dir, [CHECKPOINT, PREVIOUS])
            job.note(f"checkpoint not trusted ({err}); moved to {bad}; starting clean")
            return sample()
    except OSError as err:
        # The checkpoint writer removes its temporary; chain.h5 is the last complete one.
        raise write_failure(checkpoint, err) from err
    finally:
        if bar is not None:
            bar.close()


def _finish(job: _Job, result: SamplingResult, command: list[str] | None) -> RunOutcome:
    """Write posterior.nc, then summary.json (whose presence marks a finished run)."""
    cfg, dataset, prior, log_posterior = job.cfg, job.dataset, job.prior, job.log_posterior
    out_dir, fingerprint, messages, note = job.out_dir, job.fingerprint, job.messages, job.note
    burn, thin = result.burn_and_thin()
    if burn >= result.steps:
        burn, thin = result.steps // 2, 1
        note("tau exceeds half the chain: burn-in set to half the chain (not converged)")
    rng = np.random.default_rng(np.random.SeedSequence([cfg.sampler.seed, 1]))
    # The ESS of the file and of the summary are estimated on every post-burn-in step.
    every_step = post_burn_values(result, log_posterior, burn)
    # Draws near the float range (a noise prior of scale 1e308) overflow while their
    # groups and summary are computed; the infinities and NaNs that result are what
    # the check of non-finite results below reports, failing the run once.
    with np.errstate(over="ignore", invalid="ignore"):
        groups = build_inference_data(
            result,
            log_posterior,
            prior,
            burn=burn,
            thin=thin,
            prior_draws=cfg.sampler.prior_draws,
            rng=rng,
            every_step=every_step,
        )
    rerun = (
        f"{CHECKPOINT} holds the complete chain: free space or make the directory writable and run "
        "again to write the results (nothing is sampled again)"
    )
    try:
        write_posterior_file(groups, out_dir / "posterior.nc")
    except OutputError as err:
        raise OutputError(err.filename, err, rerun) from err
    with np.errstate(over="ignore", invalid="ignore"):
        summary = summarise(
            groups, result, log_posterior, burn=burn, thin=thin, every_step=every_step
        )
    if result.proposal_k is not None and result.proposal_mode != "independence":
        k = np.asarray(result.proposal_k, dtype=float)
        # A k that is not finite: weights too uneven for their tail to be fitted.
        shown = f"{np.max(k):.2f}" if np.all(np.isfinite(k)) else "beyond estimation"
        note(
            "note: the independence proposal fitted to the burn-in has lighter tails than "
            f"the posterior (Pareto k of its importance weights {shown} > "
            + (
                f"{PROPOSAL_K_MAX}): after the burn-in the run used differential evolution "
                "and snooker moves alone"
                if result.proposal_mode == "differential evolution"
                else f"{PROPOSAL_K_GOOD}): half of the steps after the burn-in are "
                "differential evolution, which follows the walkers into the tails"
            )
        )
    if dataset.metadata.get("simulated") != "true":
        # Data drawn from the prior may sit anywhere it has mass: not checked.
        for warning in fitted_warnings(summary["parameters"], dataset.source):
            note(f"WARNING: {warning}")
    summary.update(
        {
            "name": cfg.name,
            "seed": cfg.sampler.seed,
            "versions": versions(),
            **job.hashes(),
            "fingerprint": fingerprint,
            "dataset": cfg.dataset,
            "prior": cfg.prior,
            "command": command if command is not None else list(sys.argv),
            "messages": messages,
        }
    )
    failure = _non_finite_failure(summary)
    if failure is not None:
        summary = without_non_finite(summary)
        summary.update({"status": FAILED, "converged": False, "failure": failure})
        summary["messages"] = [*messages, f"FAILED: {failure}"]
    try:
        # Last: the hashes of posterior.nc and config.json as written, and of the summary.
        summary = seal_summary(summary, out_dir)
        atomic_write_json(out_dir / "summary.json", summary)
    except OutputError as err:
        raise OutputError(err.filename, err, rerun) from err
    if failure is not None:
        raise RunFailedError(
            f"{out_dir}: the run failed: {failure}; summary.json records it (status "
            f"'{FAILED}'), so it is not resumed; change the run file and run again with --force"
        )
    return RunOutcome(out_dir, result.status, summary, result, messages)


def _non_finite_failure(summary: dict[str, Any]) -> str | None:
    """Why a run whose summary holds NaN or infinity failed, naming the values; else None."""
    bad = non_finite_entries(summary)
    if not bad:
        return None
    shown = ", ".join(bad[:4]) + (f" and {len(bad) - 4} more" if len(bad) > 4 else "")
    return (
        f"its results hold {len(bad)} non-finite value(s) (NaN or infinity: {shown}); a chain "
        "too short for its estimates (sampler.check_every, chunk, max_steps) or a prior whose "
        "scale overflows a float gives these"
    )
