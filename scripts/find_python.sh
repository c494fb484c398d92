#!/usr/bin/env bash
# The interpreter of one Python line (`scripts/find_python.sh 3.13`): python3.13 on PATH (if it runs),
# else the newest pyenv install of that line. Exits 1, saying so, when there is none.
set -euo pipefail
line="${1:?usage: find_python.sh X.Y}"
# A pyenv shim is on PATH for every installed line but runs only the selected ones:
# the candidate must start.
if command -v "python$line" >/dev/null 2>&1 && "python$line" -c "" >/dev/null 2>&1; then
    command -v "python$line"
    exit 0
fi
root="${PYENV_ROOT:-$HOME/.pyenv}"
found=$(ls -d "$root"/versions/"$line".*/bin/python3 2>/dev/null | sort -V | tail -n 1 || true)
if [[ -n "$found" && -x "$found" ]]; then
    echo "$found"
    exit 0
fi
echo "find_python.sh: no Python $line (not on PATH as python$line, not under $root/versions)" >&2
exit 1
