#!/usr/bin/env bash
# The pip user's quick start, from the built wheel, in a fresh venv outside the
# repository: `scripts/check_wheel.sh [PYTHON]` (default python3).
#
# Builds the sdist and, from it, the wheel; installs the wheel into a new venv with the
# versions of the line's lock as constraints (constraints install nothing by themselves,
# so a dependency the package forgot to declare is missing there); then, in an empty
# folder, copies both worked examples, runs the paper's, reports and predicts from it.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
python="${1:-python3}"
line=$("$python" -c 'import sys; print("%d.%d" % sys.version_info[:2])')
lock="$root/requirements/py$line.lock"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
echo "check_wheel: Python $line in $work"

"$python" -m venv "$work/build-env"
"$work/build-env/bin/python" -m pip install --quiet pip==26.3 build==1.3.0
"$work/build-env/bin/python" -m build --outdir "$work/dist" "$root" >/dev/null
wheel=$(ls "$work"/dist/bayes_tactile-*.whl)
echo "check_wheel: built $(basename "$wheel") and $(basename "$(ls "$work"/dist/*.tar.gz)")"
for shipped in shipped/priors/weakly-informative.toml shipped/sensors/paper-20um.toml \
        shipped/runs/example-own-sensor.toml shipped/data/example-own-sensor.csv; do
    "$python" -m zipfile -l "$wheel" | grep -q "bayes_tactile/$shipped" \
        || { echo "check_wheel: the wheel lacks bayes_tactile/$shipped" >&2; exit 1; }
done
"$python" -m zipfile -l "$wheel" | grep -q "dist-info/licenses/LICENSE" \
    || { echo "check_wheel: the wheel lacks its LICENSE" >&2; exit 1; }

"$python" -m venv "$work/user"
"$work/user/bin/python" -m pip install --quiet pip==26.3
"$work/user/bin/python" -m pip install --quiet -c "$lock" "$wheel"
bt="$work/user/bin/bayes-tactile"
mkdir "$work/lab"
cd "$work/lab"
"$bt" --version
"$bt" example paper-table1 .
"$bt" example example-own-sensor .
"$bt" run runs/paper-table1.toml --no-progress
"$bt" report runs/paper-table1 --out reports/paper-table1
test -s reports/paper-table1/index.html
"$bt" predict runs/paper-table1 --dC 3 --unit fF
"$work/user/bin/python" -m bayes_tactile --version
# Without the `dask` extra, a cluster is refused with how to install it.
"$work/user/bin/python" - <<'PY'
from bayes_tactile.io.errors import UserError
from bayes_tactile.workflows.campaign.execute import require_distributed

try:
    require_distributed("tcp://127.0.0.1:8786")
except UserError as error:
    assert "pip install 'bayes_tactile[dask]'" in str(error), error
else:
    raise SystemExit("check_wheel: distributed is installed without the dask extra")
PY
echo "check_wheel: the quick start passed from the wheel on Python $line"
