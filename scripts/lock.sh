#!/usr/bin/env bash
# Rewrite constraints.txt, the exact versions the README's two environments install
# (scripts/demo.sh and scripts/test.sh pass it to pip with -c). Run after changing a
# dependency in pyproject.toml, then run scripts/test.sh and commit both files:
#   bash scripts/lock.sh
# It builds a throw-away environment from pyproject.toml alone (every extra the scripts
# use), with the CPU torch the scripts pin, and freezes it.
set -euo pipefail
cd "$(dirname "$0")/.."
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
python3 -m venv "$tmp/venv"
"$tmp/venv/bin/pip" install -q --upgrade pip
"$tmp/venv/bin/pip" install -q "torch==2.13.0"
"$tmp/venv/bin/pip" install -q -e ".[dev,tf,viewer]"
{
  echo "# Exact versions for the README's environments (scripts/demo.sh, scripts/test.sh)."
  echo "# Written by scripts/lock.sh with $("$tmp/venv/bin/python" --version); do not edit by hand."
  # torch's local label (+cpu) is dropped: "torch==X" also admits the CPU build X+cpu
  "$tmp/venv/bin/pip" freeze --exclude-editable | sed -E 's/^(torch==[^+]+)\+.*/\1/'
} > constraints.txt.tmp
mv constraints.txt.tmp constraints.txt
echo "wrote constraints.txt ($(grep -vc '^#' constraints.txt) packages)"
