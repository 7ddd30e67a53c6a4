#!/usr/bin/env bash
# Set up vmfcontact on a fresh machine: a virtual environment in the checkout (.venv), the pinned CPU
# torch first (so no dependency can pull a multi-GB CUDA build), then the project in editable mode with its
# test tools, and the Debian library open3d needs (libusb-1.0-0).
# Idempotent: a second run with an unchanged pyproject.toml only re-checks the stack.
set -euo pipefail
cd "$(dirname "$0")/.."

PYTHON=${PYTHON:-python3}
VENV=${VENV:-.venv}
TORCH_VERSION=${TORCH_VERSION:-2.13.0}

# 1. libusb for open3d ------------------------------------------------------------------------------
if ! ldconfig -p 2>/dev/null | grep -q 'libusb-1.0.so.0'; then
  echo "[setup] open3d needs libusb-1.0-0; installing it with apt-get"
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  if ! { $SUDO apt-get update -qq && $SUDO apt-get install -y -qq libusb-1.0-0; } >/tmp/vmfcontact-apt.log 2>&1; then
    echo "[setup] ERROR: could not install the Debian package libusb-1.0-0 (see /tmp/vmfcontact-apt.log)." >&2
    echo "[setup]        open3d will fail to import ('libusb-1.0.so.0: cannot open shared object file')." >&2
    echo "[setup]        Install it yourself: sudo apt-get install libusb-1.0-0   (Fedora: dnf install libusbx)" >&2
    exit 1
  fi
fi

# 2. virtual environment, torch pinned first --------------------------------------------------------
stamp="$VENV/.vmfcontact-setup"
want="$(sha256sum pyproject.toml | cut -c1-16)-torch$TORCH_VERSION"
if [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$want" ]; then
  echo "[setup] $VENV is up to date"
else
  [ -x "$VENV/bin/python" ] || "$PYTHON" -m venv "$VENV"
  "$VENV/bin/python" -m pip install -q --upgrade pip setuptools wheel
  echo "[setup] installing torch==$TORCH_VERSION (CPU) first"
  # TORCH_INDEX_URL (e.g. https://download.pytorch.org/whl/cpu or .../cu124) picks a build; by default pip's own.
  "$VENV/bin/python" -m pip install -q "torch==$TORCH_VERSION" ${TORCH_INDEX_URL:+--index-url "$TORCH_INDEX_URL"}
  echo "[setup] installing vmfcontact (editable) and its dependencies"
  # The constraint keeps every later resolution on the torch just installed.
  echo "torch==$TORCH_VERSION" >"$VENV/torch-constraint.txt"
  PIP_CONSTRAINT="$VENV/torch-constraint.txt" "$VENV/bin/python" -m pip install -q -e ".[test]"
  echo "$want" >"$stamp"
fi
"$VENV/bin/python" -m pip check >/dev/null || { "$VENV/bin/python" -m pip check; exit 1; }
echo "[setup] done: $("$VENV/bin/python" -c 'import torch; print("torch", torch.__version__)')"
