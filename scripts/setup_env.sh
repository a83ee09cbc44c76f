#!/usr/bin/env bash
# Create (or reuse) the project's virtual environment and install monsterpp into it, editable.
# Idempotent: a second run with an unchanged pyproject.toml returns at once.
# Prints the path of the environment's python on stdout (everything else goes to stderr), so that
# callers can do:  PY="$(bash scripts/setup_env.sh)"
#
# Environment: MONSTERPP_VENV (default: <repo>/.venv), PYTHON (interpreter that creates it, default
# python3), MONSTERPP_FORCE_SETUP=1 (reinstall even if nothing changed).
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="${MONSTERPP_VENV:-$ROOT/.venv}"
# The one list of extras every setup installs: the test suite needs dev (pytest, playwright), export
# (onnx, onnxruntime), eval (opencv-python-headless, ...), train, video (PyAV), app (Gradio) and docs
# (mkdocs, mkdocs-material, mkdocstrings: tests/docs builds the site with --strict), ros (rosbags), ros2
# (rclpy and the standard messages: the node's tests run over real DDS) and deploy (openvino, nncf).
# Add new extras here and nowhere else.
EXTRAS="dev,export,eval,train,video,app,docs,ros,ros2,deploy"
# Pinned, and installed before anything else: resolving the package's loose torch>=2.2 from the
# index would pull a multi-GB CUDA build, while this version has a CPU wheel at hand.
TORCH_PIN="torch==2.13.0"

if [ ! -x "$VENV/bin/python" ]; then
    echo "setup: creating virtual environment $VENV" >&2
    "${PYTHON:-python3}" -m venv "$VENV" >&2
fi
PY="$VENV/bin/python"

stamp="$VENV/.monsterpp-setup"
want="$(sha256sum "$ROOT/pyproject.toml" | cut -d' ' -f1) $TORCH_PIN $EXTRAS $ROOT"
if [ "${MONSTERPP_FORCE_SETUP:-0}" != 1 ] && [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$want" ] \
    && "$PY" -c "import torch, monsterpp" >/dev/null 2>&1; then
    echo "$PY"
    exit 0
fi

echo "setup: installing $TORCH_PIN and monsterpp[$EXTRAS] into $VENV" >&2
"$PY" -m pip install --quiet "$TORCH_PIN" >&2
# The pin is repeated so that no extra's requirements can move torch off it.
"$PY" -m pip install --quiet -e "$ROOT[$EXTRAS]" "$TORCH_PIN" >&2
echo "$want" > "$stamp"
echo "$PY"
