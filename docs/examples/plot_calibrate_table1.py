# ruff: noqa: D205, D400 - sphinx-gallery reads the title and its underline from the docstring
"""
Calibrate the paper's sensor: report, prediction, design comparison
====================================================================

From nothing to a calibrated sensor in a few seconds: the paper's Table 1 (five
depths, a force and a capacitance change at each), its 20 um sensor, the default
likelihood (Student-t forces, Gaussian capacitance) and weakly-informative priors.
The sampler settings are reduced so that the page builds quickly (2 ensembles of
16 walkers, a low step cap); ``runs/paper-table1.toml`` is the full configuration
(4 ensembles of 32 walkers), and ``make run`` runs it with its report.

This script is executed at every build of the documentation: what it prints and
plots below is what the current code does.
"""

# %%
# A run file
# ----------
# A run is described by one TOML file. It names the data (a shipped dataset or a
# CSV path), the sensor (a sensor file) and the prior, and chooses the likelihood
# and the sampler settings. Paths are relative to the run file; here the run file
# is written into a temporary folder, so the sensor file is given as an absolute
# path.

import tempfile
from pathlib import Path

import bayes_tactile

repo = Path(bayes_tactile.__file__).resolve().parent.parent
work = Path(tempfile.mkdtemp(prefix="bayes-tactile-tutorial-"))
run_file = work / "tutorial.toml"
_ = run_file.write_text(
    f"""
name = "tutorial"

[data]
dataset = "paper-table1"

[sensor]
file = "{(repo / "sensors" / "paper-20um.toml").as_posix()}"

[prior]
file = "weakly-informative"

[likelihood.F]
family = "student_t"
nu = 4

[likelihood.dC]
family = "normal"

[sampler]
ensembles = 2
walkers = 16
chunk = 500
max_steps = 20000
seed = 1430
progress = false
"""
)

# %%
# The baseline: the paper's least squares
# ---------------------------------------
# ``bayes-tactile fit`` (here :func:`bayes_tactile.fit_baseline`) is the paper's
# deterministic method: linear least squares of eq. 10 for ``mu0`` and non-linear
# least squares of eq. 12 for ``q*eps_r`` and ``gamma``.

data = bayes_tactile.load_dataset("paper-table1")
baseline = bayes_tactile.fit_baseline(data, bayes_tactile.PAPER)
print(f"mu0 = {baseline.mu0_Pa / 1e3:.1f} +- {baseline.mu0_Pa_se / 1e3:.1f} kPa")
print(f"q = {baseline.q:.4f} +- {baseline.q_se:.4f}")
print(f"gamma = {baseline.gamma:.4f} +- {baseline.gamma_se:.4f}")

# %%
# The Bayesian calibration
# ------------------------
# :func:`bayes_tactile.run` is what ``bayes-tactile run`` calls. It prints what it
# understood, samples until converged (or the step cap) and writes the run
# directory: ``chain.h5``, ``posterior.nc``, ``summary.json``, ``config.json``.

outcome = bayes_tactile.run(run_file, on_message=print)
run_dir = work / "tutorial"
print(sorted(p.name for p in run_dir.iterdir() if not p.name.startswith(".")))

# %%
# The summary: each parameter's posterior mean, sd and 90% interval, with R-hat
# across the independent ensembles and the ensemble ESS.

import json  # noqa: E402

summary = json.loads((run_dir / "summary.json").read_text())
print("status:", summary["status"])
for name in ("mu0", "q", "gamma", "sigma_F", "sigma_dC"):
    s = summary["parameters"][name]
    print(
        f"{name:9s} mean {s['mean']:.4g}  sd {s['sd']:.3g}  "
        f"90% [{s['q05']:.4g}, {s['q95']:.4g}]  R-hat {s['r_hat']:.3f}  "
        f"bulk ESS {s['ess_bulk']:.0f}"
    )

# %%
# The same posterior as ArviZ reads it: ``outcome.idata`` is ``posterior.nc`` as the
# installed ArviZ's type (``arviz.InferenceData`` on 0.23, a ``DataTree`` on 1.x), and
# the draws of ``outcome.run`` (the run directory read back, ``load_run``) come as
# labelled arrays with their SI units.

posterior = outcome.idata.posterior
print(sorted(posterior.data_vars)[:6], dict(posterior.sizes))
labelled = outcome.run.draws().to_xarray()
print(labelled["mu0"].attrs["units"], labelled.sizes["draw"])

# %%
# A prediction: the force behind a reading
# ----------------------------------------
# ``bayes-tactile predict RUN_DIR --dC 3`` (here
# :func:`bayes_tactile.forces_from_capacitances`): the force behind a capacitance
# decrease of 1, 3 and 4.5 fF, each with its 90% predictive interval (parameter and
# measurement noise). The answer is a ``pandas.DataFrame``, one row per reading,
# each column's unit in ``table.attrs["units"]``.

calibrated = bayes_tactile.load_run(run_dir)
table = bayes_tactile.forces_from_capacitances(calibrated, [1.0, 3.0, 4.5], unit="fF")
print(table[["value", "median", "lower", "upper", "extrapolated"]])
for row in table.itertuples():
    beyond = " (beyond the calibration depths)" if row.extrapolated else ""
    print(
        f"C0 - C = {row.value:g} fF -> F = {row.median:.3f} N "
        f"(90%: {row.lower:.3f} to {row.upper:.3f} N){beyond}"
    )

# %%
# A figure: the calibration curve with its uncertainty
# ----------------------------------------------------
# The posterior draws through the model (:func:`bayes_tactile.predict.core.curves`):
# each draw gives a force-capacitance curve; the band is the 5-95% range of the
# mean curve across draws, the points are Table 1.

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from bayes_tactile import predict  # noqa: E402

draws = calibrated.draws(max_draws=400)
U = predict.default_U_grid(calibrated.design)
F, dC = predict.curves(draws, calibrated.design, U)
F_grid = np.linspace(0.2, 4.5, 200)
dC_on_F = predict.interpolate_to_force(F, dC, F_grid)
lo, mid, hi = np.nanquantile(-dC_on_F * 1e15, [0.05, 0.5, 0.95], axis=0)

fig, ax = plt.subplots(figsize=(6, 4))
ax.fill_between(F_grid, lo, hi, alpha=0.3, label="90% band of the mean curve")
ax.plot(F_grid, mid, label="posterior median")
ax.plot(data.F, -data.dC * 1e15, "ko", label="Table 1")
ax.set_xlabel("force F [N]")
ax.set_ylabel("capacitance decrease C0 - C [fF]")
ax.legend()
fig.tight_layout()

# %%
# A figure: what the data determine
# ---------------------------------
# The data fix ``mu0 = C1 - C2`` and ``q * eps_r`` and ``gamma``; ``C1`` and ``C2``
# one by one are the prior's (the model sees only their difference). The joint
# posterior of ``q`` and ``gamma``, each dot a draw, beside the marginal of ``mu0``
# with the paper's value.

from bayes_tactile.physics import paper  # noqa: E402

fig, (left, right) = plt.subplots(1, 2, figsize=(8, 3.5))
left.plot(draws["q"], draws["gamma"], ".", ms=2, alpha=0.5)
left.set_xlabel("q")
left.set_ylabel("gamma")
left.set_title("q and gamma trade off")
mu0 = (draws["C1"] - draws["C2"]) / 1e3
right.hist(mu0, bins=40, density=True, alpha=0.6)
right.axvline(paper.VALUES["mu0"] / 1e3, color="k", ls="--", label="the paper's mu0")
right.set_xlabel("mu0 = C1 - C2 [kPa]")
right.set_ylabel("posterior density")
right.legend()
fig.tight_layout()

# %%
# The report
# ----------
# ``bayes-tactile report RUN_DIR --out DIR`` (the function
# :func:`bayes_tactile.reporting.report.build_report`) writes a self-contained HTML
# page with the headline numbers, the curves, the posterior, what the data
# determine, the sampler's checks and whether the model fits; the how-to guide on
# reading the diagnostics walks through it. It is not run here: its figures and
# LOO take longer than the whole calibration.
#
# .. code-block:: sh
#
#     bayes-tactile report runs/paper-table1 --out reports/paper-table1

# %%
# A design comparison
# -------------------
# Which electrode gap should the next sensor have? ``bayes-tactile compare FILE``
# (here :func:`bayes_tactile.workflows.compare.core.compare`) propagates the
# posterior through candidate designs. In ``transfer`` mode q and gamma are carried
# over from the calibrated 20 um sensor: an assumption the output flags.

compare_file = work / "gaps.toml"
compare_file.write_text(
    """
name = "gaps"
mode = "transfer"

[calibration]
run = "tutorial"

[metrics]
low_force = 0.5
force_range = [0.5, 4.0]
sensitivity_fraction = 0.5
force_at = 2.0
capacitance_noise = 0.05

[[designs]]
label = "D_e = 20 um"
units = "um"
D_e = 20

[[designs]]
label = "D_e = 50 um"
units = "um"
D_e = 50
"""
)
result = bayes_tactile.compare(compare_file)
for label, m in result.metrics.items():
    lo, mid, hi = np.quantile(m.sensitivity_low * 1e15, [0.05, 0.5, 0.95])
    print(f"{label}: sensitivity at 0.5 N {mid:.3f} fF/N (90%: {lo:.3f} to {hi:.3f})")
for message in result.messages:
    print("note:", message)

# %%
# The two designs' sensitivities as distributions: each is the posterior pushed
# through that design's geometry, so the comparison carries the calibration's
# uncertainty.

fig, ax = plt.subplots(figsize=(6, 3.5))
for label, m in result.metrics.items():
    ax.hist(m.sensitivity_low * 1e15, bins=40, density=True, alpha=0.5, label=label)
ax.set_xlabel("sensitivity at 0.5 N [fF/N]")
ax.set_ylabel("posterior density")
ax.legend()
fig.tight_layout()

# %%
# The temporary folder is removed; a real run lives beside its run file.

import shutil  # noqa: E402

shutil.rmtree(work)
