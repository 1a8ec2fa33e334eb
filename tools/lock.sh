#!/usr/bin/env bash
# Remake constraints.txt, the lock of exact versions that CI and the README's commands install:
# a fresh venv takes the newest versions pyproject.toml's ranges admit for '.[test]' (every
# extra the tests use), and pip freeze records them. Run from anywhere; review the diff, run
# .ci/run, and say in the commit which versions moved.
set -euo pipefail
cd "$(dirname "$0")/.."
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
python3 -m venv "$tmp/venv"
"$tmp/venv/bin/pip" install -q '.[test]'
{
  echo "# The exact versions CI and the README's two commands install: pip install -c constraints.txt ..."
  echo "# pyproject.toml keeps ranges for library use; this lock is what the published numbers were made"
  echo "# with (MuJoCo $("$tmp/venv/bin/python" -c 'import mujoco; print(mujoco.__version__)'); .ci/run also proves MuJoCo 4.0.1). Python 3.11. Remade by tools/lock.sh."
  "$tmp/venv/bin/pip" freeze --all --exclude pip --exclude afc_mj --exclude afc-mj  # --all keeps setuptools, which torch depends on
} > constraints.txt
echo "wrote constraints.txt"
