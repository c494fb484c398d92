"""The HDF5 checkpoint ``chain.h5``: write, read, verify and recover.

emcee's HDF5 backend layout, one group per ensemble, with the run's fingerprint and a
SHA-256 per group. The file is built in memory and written through an atomic rename,
so a failed write leaves the previous checkpoint intact.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import io
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any, Protocol

import emcee
import h5py
import numpy as np

from bayes_tactile import __version__
from bayes_tactile.inference.chain_metadata import describe_ensemble
from bayes_tactile.io.errors import UserError
from bayes_tactile.io.files import OutputError, atomic_path, move_aside

#: The checkpoint's name in a run directory.
CHECKPOINT = "chain.h5"
#: The checkpoint an unfinished run last resumed from (a hard link; its fallback).
PREVIOUS = "chain.h5.prev"


class CheckpointError(UserError, RuntimeError):
    """A checkpoint that cannot be trusted (corrupt, truncated, or from another run)."""


@dataclasses.dataclass
class EnsembleChain:
    """Chain of one ensemble: coordinates (steps, walkers, ndim), log-probabilities, acceptances."""

    chain: np.ndarray
    log_prob: np.ndarray
    accepted: np.ndarray
    random_state: Any
    #: The SHA-256 stored with this ensemble in the checkpoint (None when not read from one).
    checksum: str | None = None

    @property
    def steps(self) -> int:
        """Number of stored steps."""
        return int(self.chain.shape[0])


def _group(k: int) -> str:
    return f"ensemble_{k}"


def _reset_group(file: Any, name: str, walkers: int, ndim: int) -> None:
    """Create the group ``name`` of ``file`` with emcee's ``HDFBackend.reset``."""
    emcee.backends.HDFBackend(file, name=name).reset(walkers, ndim)


def _stored(group: Any, name: str) -> np.ndarray:
    """``HDFBackend.get_value(name)``: the first ``iteration`` rows of a dataset."""
    iteration = group.attrs["iteration"]
    if iteration <= 0:
        # HDFBackend.get_value's refusal (read_checkpoint reports it as corrupt).
        raise AttributeError("You must run the sampler with 'store == True' first")
    return group[name][0:iteration:1]


def _random_state(group: Any) -> list[Any] | None:
    """``HDFBackend.random_state``: the ``random_state_*`` attributes in sorted order."""
    elements = [v for k, v in sorted(group.attrs.items()) if k.startswith("random_state_")]
    return elements if len(elements) else None


def read_checkpoint(
    path: Path,
    *,
    ensembles: int,
    walkers: int,
    ndim: int,
    fingerprint: str,
    verify_checksum: bool = True,
) -> list[EnsembleChain] | None:
    """Load a checkpoint, or None when there is none."""
    if not path.exists():
        return None
    try:
        with h5py.File(path, "r") as f:
            found = f.attrs.get("fingerprint")
            if found != fingerprint:
                raise CheckpointError(
                    f"{path}: checkpoint belongs to another configuration "
                    f"(fingerprint {found!r}, expected {fingerprint!r})"
                )
            chains = []
            for k in range(ensembles):
                group = f[_group(k)]
                stored = group.attrs.get(CHECKSUM_ATTR)
                shape = (group.attrs["nwalkers"], group.attrs["ndim"])
                if shape != (walkers, ndim):
                    raise CheckpointError(
                        f"{path}: ensemble {k} has shape {shape}, expected {(walkers, ndim)}"
                    )
                n = group.attrs["iteration"]
                if n == 0:
                    return None
                chain, log_prob = _stored(group, "chain"), _stored(group, "log_prob")
                if chain.shape[0] != n or not np.all(np.isfinite(chain)):
                    raise CheckpointError(
                        f"{path}: ensemble {k} chain is truncated or holds non-finite values"
                    )
                state = _random_state(group)
                if state is None:
                    raise CheckpointError(f"{path}: ensemble {k} has no random state")
                if isinstance(stored, bytes):
                    stored = stored.decode("ascii", "replace")
                if stored is None:
                    raise CheckpointError(
                        f"{path}: ensemble {k} has no checksum (attribute {CHECKSUM_ATTR}): "
                        "not written by this version of bayes_tactile, or edited"
                    )
                accepted = np.array(group["accepted"][...])
                c = EnsembleChain(chain, log_prob, accepted, state, str(stored))
                if verify_checksum:
                    check_checksum(path, k, c)
                chains.append(c)
    except CheckpointError:
        raise
    except (
        OSError,
        KeyError,
        ValueError,
        AttributeError,
        RuntimeError,
        TypeError,
        IndexError,
    ) as err:  # noqa: E501
        raise CheckpointError(
            f"{path}: checkpoint is corrupt or truncated ({type(err).__name__}: {err})"
        ) from None
    if len({c.steps for c in chains}) != 1:
        raise CheckpointError(
            f"{path}: ensembles have different lengths {[c.steps for c in chains]}"
        )
    return chains


CHECKSUM_ATTR = "bayes_tactile_sha256"


def ensemble_checksum(
    iteration: int,
    chain: np.ndarray,
    log_prob: np.ndarray,
    accepted: np.ndarray,
    random_state: Any,
) -> str:
    """SHA-256 of everything a resume reads from one ensemble's checkpoint group."""
    h = hashlib.sha256()
    h.update(f"iteration={int(iteration)};".encode())
    for name, array in (
        ("chain", chain[:iteration]),
        ("log_prob", log_prob[:iteration]),
        ("accepted", accepted),
    ):
        a = np.ascontiguousarray(np.asarray(array, dtype="<f8"))
        h.update(f"{name}{a.shape};".encode())
        h.update(a.tobytes())
    kind, keys, pos, has_gauss, cached = tuple(random_state)
    h.update(f"random_state={kind};{int(pos)};{int(has_gauss)};{float(cached)!r};".encode())
    h.update(np.ascontiguousarray(np.asarray(keys, dtype="<u4")).tobytes())
    return h.hexdigest()


def check_checksum(path: Path, k: int, c: EnsembleChain) -> None:
    """Raise :class:`CheckpointError` unless ``c`` matches the checksum stored with it."""
    try:
        actual = ensemble_checksum(c.steps, c.chain, c.log_prob, c.accepted, c.random_state)
    except (TypeError, ValueError) as err:
        raise CheckpointError(
            f"{path}: ensemble {k}: the random state is malformed ({err})"
        ) from None
    if c.checksum != actual:
        raise CheckpointError(
            f"{path}: ensemble {k}: checksum mismatch (stored {str(c.checksum)[:16]}..., "
            f"computed {actual[:16]}...): the chain, log-probabilities, acceptance counts "
            "or random state were altered on disk"
        )


def _image(
    path: Path,
    chains: list[EnsembleChain],
    fingerprint: str,
    walkers: int,
    ndim: int,
    names: tuple[str, ...] = (),
) -> io.BytesIO:
    """The checkpoint file extended by the new steps of ``chains``, built in memory."""
    buf = io.BytesIO(path.read_bytes() if path.exists() else b"")
    with h5py.File(buf, "a") as f:
        f.attrs["fingerprint"] = fingerprint
        f.attrs["format"] = "emcee HDFBackend groups, one per ensemble"
        f.attrs["written_by"] = f"bayes_tactile {__version__}"
        missing = [k for k in range(len(chains)) if _group(k) not in f]
    for k in missing:
        _reset_group(buf, _group(k), walkers, ndim)
    with h5py.File(buf, "a") as f:
        for k, c in enumerate(chains):
            g = f[_group(k)]
            describe_ensemble(g, names)
            have = int(g.attrs["iteration"])
            n = c.steps
            if n > have:
                g["chain"].resize(n, axis=0)
                g["log_prob"].resize(n, axis=0)
                g["chain"][have:n] = c.chain[have:n]
                g["log_prob"][have:n] = c.log_prob[have:n]
                g["accepted"][:] = c.accepted
                for i, v in enumerate(c.random_state):
                    g.attrs[f"random_state_{i}"] = v
                g.attrs["iteration"] = n
                g.attrs[CHECKSUM_ATTR] = ensemble_checksum(
                    n, c.chain, c.log_prob, c.accepted, c.random_state
                )
    return buf


def write_checkpoint(
    path: Path,
    chains: list[EnsembleChain],
    fingerprint: str,
    walkers: int,
    ndim: int,
    names: tuple[str, ...] = (),
) -> None:
    """Write (or extend) the checkpoint ``path`` atomically."""
    path = Path(path)
    try:
        buf = _image(path, chains, fingerprint, walkers, ndim, names)
        # The view is released on the way out, also when the write fails (a disk
        # full): a view left open would stop the buffer from being freed cleanly.
        with atomic_path(path) as tmp, open(tmp, "wb") as fh, buf.getbuffer() as view:
            fh.write(view)
    except OSError as err:
        raise write_failure(path, err) from err


def write_failure(path: Path, error: OSError) -> OutputError:
    """The :class:`OutputError` of a checkpoint ``path`` that could not be written."""
    steps = checkpoint_steps(path) if path.exists() else 0
    intact = (
        f"the last complete checkpoint (step {steps} of each ensemble) is intact; free space "
        "or make the directory writable and run again to resume"
        if steps
        else "no checkpoint was written"
    )
    return OutputError(path, error, intact)


def checkpoint_steps(path: Path) -> int:
    """Steps per ensemble in a checkpoint that was written by this process (no verification)."""
    try:
        with h5py.File(path, "r") as f:
            return min(int(f[g].attrs["iteration"]) for g in f if g.startswith("ensemble_"))
    except Exception:
        return 0


class _Density(Protocol):
    """A vectorised log-posterior in sampler coordinates, named by ``sampler_names``."""

    sampler_names: tuple[str, ...]

    def __call__(self, u: np.ndarray) -> np.ndarray: ...


class _ForeignCheckpoint(CheckpointError):
    """A readable checkpoint of another configuration."""


def verify_checkpoint(
    path: str | Path,
    log_posterior: _Density,
    settings: Any,
    fingerprint: str,
) -> int:
    """Check a checkpoint before a run resumes from it; return its steps per ensemble."""
    path = Path(path)
    if not path.exists():
        return 0
    K, W, ndim = settings.ensembles, settings.walkers, len(log_posterior.sampler_names)
    try:
        with h5py.File(path, "r") as f:
            found = f.attrs.get("fingerprint")
    except Exception as err:  # h5py raises OSError, RuntimeError, ... for damaged files
        raise CheckpointError(
            f"{path}: not a readable HDF5 file ({type(err).__name__}: {err})"
        ) from None
    if found != fingerprint:
        raise _ForeignCheckpoint(
            f"{path}: checkpoint of another configuration "
            f"(fingerprint {found!r}, expected {fingerprint!r})"
        )
    try:
        chains = read_checkpoint(
            path, ensembles=K, walkers=W, ndim=ndim, fingerprint=fingerprint, verify_checksum=False
        )
    except CheckpointError:
        raise
    except Exception as err:
        raise CheckpointError(
            f"{path}: checkpoint is corrupt ({type(err).__name__}: {err})"
        ) from None
    if not chains:
        return 0
    for k, c in enumerate(chains):
        n = c.steps
        accepted = np.asarray(c.accepted, dtype=float)
        if accepted.shape != (W,) or not np.all(
            (accepted >= 0) & (accepted <= n) & (accepted == np.round(accepted))
        ):
            raise CheckpointError(f"{path}: ensemble {k}: acceptance counts outside 0..{n}")
        stored = np.asarray(c.log_prob, dtype=float)
        if stored.shape != (n, W) or not np.all(np.isfinite(stored)):
            raise CheckpointError(f"{path}: ensemble {k}: log-probabilities missing or not finite")
        state = c.random_state
        try:
            sound = (
                state[0] == "MT19937" and np.shape(state[1]) == (624,) and 0 <= int(state[2]) <= 624
            )
        except (TypeError, ValueError, IndexError):
            sound = False
        if not sound:
            raise CheckpointError(f"{path}: ensemble {k}: the random state is not an MT19937 state")
        flat = np.asarray(c.chain, dtype=float).reshape(n * W, ndim)
        flat_lp = stored.reshape(n * W)
        for start in range(0, n * W, 65536):
            stop = min(start + 65536, n * W)
            recomputed = np.asarray(log_posterior(flat[start:stop]), dtype=float)
            expected = flat_lp[start:stop]
            # The margin absorbs a change of summation order, not an altered byte.
            bad = ~(np.abs(recomputed - expected) <= 1e-11 * np.maximum(1.0, np.abs(expected)))
            if bad.any():
                i = start + int(np.flatnonzero(bad)[0])
                raise CheckpointError(
                    f"{path}: ensemble {k}, step {i // W + 1}, walker {i % W}: the stored "
                    f"log-posterior {float(flat_lp[i])!r} is not the log-posterior "
                    f"{float(recomputed[i - start])!r} of the stored parameters "
                    "(the file was altered)"
                )
        # Last, what the checks above cannot see (the random state, the low bits).
        check_checksum(path, k, c)
    return chains[0].steps


def recover_checkpoint(
    out_dir: Path,
    log_posterior: _Density,
    settings: Any,
    fingerprint: str,
    note: Callable[[str], None],
    *,
    configuration: tuple[str, ...] = (),
) -> int:
    """Verify ``chain.h5`` (or fall back to ``chain.h5.prev``); return the steps to resume from."""
    checkpoint, previous = out_dir / CHECKPOINT, out_dir / PREVIOUS
    if not checkpoint.exists() and previous.exists():
        os.replace(previous, checkpoint)
        note(
            f"{CHECKPOINT} is missing; using {PREVIOUS}, the checkpoint this run last resumed from"
        )
    try:
        return verify_checkpoint(checkpoint, log_posterior, settings, fingerprint)
    except _ForeignCheckpoint as err:
        bad = move_aside(out_dir, [CHECKPOINT, PREVIOUS, *configuration])
        note(
            f"checkpoint not trusted ({err}); moved it and its configuration to {bad}; "
            "starting clean"
        )
        return 0
    except CheckpointError as err:
        bad = move_aside(out_dir, [CHECKPOINT])
        assert bad is not None  # the checkpoint found untrustworthy exists
        if not previous.exists():
            note(
                f"checkpoint not trusted ({err}); moved to {bad}; no earlier checkpoint: "
                "starting clean"
            )
            return 0
        try:
            steps = verify_checkpoint(previous, log_posterior, settings, fingerprint)
        except CheckpointError as err_previous:
            os.replace(previous, bad / PREVIOUS)
            note(
                f"checkpoint not trusted ({err}); moved to {bad}, with {PREVIOUS}, not trusted "
                f"either ({err_previous}); starting clean"
            )
            return 0
        os.replace(previous, checkpoint)
        note(
            f"checkpoint not trusted ({err}); moved to {bad}; falling back to {PREVIOUS}, the "
            f"checkpoint at step {steps} of each ensemble"
        )
        return steps


def keep_previous(out_dir: Path) -> None:
    """Hard-link the verified ``chain.h5`` as ``chain.h5.prev``, the run's fallback."""
    tmp = out_dir / f".{PREVIOUS}.tmp-{os.getpid()}"
    try:
        os.link(out_dir / CHECKPOINT, tmp)
        os.replace(tmp, out_dir / PREVIOUS)
    except OSError:
        pass  # no hard links on this file system: no fallback, the run is unaffected
    finally:
        with contextlib.suppress(OSError):
            tmp.unlink()
