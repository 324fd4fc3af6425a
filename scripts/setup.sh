#!/usr/bin/env bash
# Create .venv and install senseexpo_gym with its test dependencies, as a fresh machine needs.
# CPU PyTorch goes first: a plain `torch` requirement with no torch installed would pull a multi-GB CUDA build.
set -euo pipefail
cd "$(dirname "$0")/.."
python3 -m venv .venv
.venv/bin/python -m pip install --quiet --upgrade pip
.venv/bin/python -m pip install --quiet "torch==2.13.0"
.venv/bin/python -m pip install --quiet -e ".[test]"
.venv/bin/python -c "import senseexpo_gym, torch; print('senseexpo_gym', senseexpo_gym.__version__, '| torch', torch.__version__)"
