#!/usr/bin/env bash
# Set up vmfcontact on a fresh machine: a virtual environment in the checkout (.venv), the pinned torch build
# asked for first (CPU by default, so no dependency can pull a multi-GB CUDA build), then the project in
# editable mode with its test tools, and the Debian library open3d needs (libusb-1.0-0).
#
#   scripts/setup.sh                        # CPU torch
#   TORCH_VARIANT=cu124 scripts/setup.sh    # a CUDA build (cu118, cu121, cu124, cu126, cu128, ...)
#   TORCH_VARIANT=pypi scripts/setup.sh     # whatever PyPI serves for this platform
#   TORCH_INDEX_URL=https://download.pytorch.org/whl/cu126 scripts/setup.sh   # an index; its last path part is the variant
#   scripts/setup.sh --plan                 # print the decision (variant, index, pip spec, install or keep) and exit
#
# Idempotent: a second run with unchanged pyproject.toml, torch version and variant only re-checks the stack.
# The stamp records the variant, and an installed build of another variant (e.g. +cpu when cu124 is asked
# for) is replaced: the pip spec carries the local version (torch==X+cu124), which +cpu does not satisfy.
set -euo pipefail
cd "$(dirname "$0")/.."

PYTHON=${PYTHON:-python3}
VENV=${VENV:-.venv}
TORCH_VERSION=${TORCH_VERSION:-2.13.0}
PLAN=0
[ "${1:-}" = "--plan" ] && PLAN=1

# --- the torch build: variant, index, pip spec --------------------------------------------------------------
# index_mode: "given" (TORCH_INDEX_URL set: only that index), "fallback" (pip's configured indices first,
# e.g. a local mirror or wheel folder that carries the build, then PyTorch's index for the variant), "none" (pypi)
if [ -n "${TORCH_INDEX_URL:-}" ]; then
  TORCH_VARIANT=${TORCH_VARIANT:-$(basename "${TORCH_INDEX_URL%/}")}
  index_mode=given
else
  TORCH_VARIANT=${TORCH_VARIANT:-cpu}
  index_mode=none
  if [ "$TORCH_VARIANT" != pypi ]; then TORCH_INDEX_URL="https://download.pytorch.org/whl/$TORCH_VARIANT"; index_mode=fallback; fi
fi
case "$TORCH_VARIANT" in
  cpu|cu[0-9]*|rocm[0-9]*|xpu) torch_spec="torch==$TORCH_VERSION+$TORCH_VARIANT" ;;
  pypi) torch_spec="torch==$TORCH_VERSION" ;;
  *) echo "[setup] ERROR: TORCH_VARIANT=$TORCH_VARIANT: use cpu, cu<version> (e.g. cu124), rocm<version>, xpu or pypi" >&2; exit 2 ;;
esac

# installed_ok "<torch.__version__> <torch.version.cuda>": does the installed build serve the variant?
installed_ok() {
  local version=${1%% *} cuda=${1##* }
  [ "${version%%+*}" = "$TORCH_VERSION" ] || return 1
  case "$TORCH_VARIANT" in
    pypi) return 0 ;;
    cpu) [ "$version" = "$TORCH_VERSION+cpu" ] ;;
    cu[0-9]*)  # a local tag must match; PyPI's untagged Linux wheels are CUDA builds: accept when CUDA is there
      if [ "$version" != "${version%%+*}" ]; then [ "$version" = "$TORCH_VERSION+$TORCH_VARIANT" ]; else [ "$cuda" != None ]; fi ;;
    *) [ "$version" = "$TORCH_VERSION+$TORCH_VARIANT" ] ;;
  esac
}

stamp="$VENV/.vmfcontact-setup"
want="$(sha256sum pyproject.toml | cut -c1-16)-torch$TORCH_VERSION-$TORCH_VARIANT-${TORCH_INDEX_URL:-pypi}"
installed=""
[ -x "$VENV/bin/python" ] && installed=$("$VENV/bin/python" -c 'import torch; print(torch.__version__, torch.version.cuda)' 2>/dev/null || true)
action=install
if [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$want" ] && [ -n "$installed" ] && installed_ok "$installed"; then
  action=keep
fi
if [ "$PLAN" = 1 ]; then
  printf 'variant=%s\nindex_url=%s\nindex_mode=%s\nspec=%s\ninstalled=%s\nstamp=%s\naction=%s\n' \
    "$TORCH_VARIANT" "${TORCH_INDEX_URL:-}" "$index_mode" "$torch_spec" "${installed:-none}" "$want" "$action"
  exit 0
fi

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
if [ "$action" = keep ]; then
  echo "[setup] $VENV is up to date (torch $installed, variant $TORCH_VARIANT)"
else
  [ -x "$VENV/bin/python" ] || "$PYTHON" -m venv "$VENV"
  "$VENV/bin/python" -m pip install -q --upgrade pip setuptools wheel
  if [ "$index_mode" = given ]; then
    echo "[setup] installing $torch_spec first, from $TORCH_INDEX_URL"
    "$VENV/bin/python" -m pip install -q "$torch_spec" --index-url "$TORCH_INDEX_URL"
  elif [ "$index_mode" = fallback ]; then
    echo "[setup] installing $torch_spec first (pip's configured indices, else $TORCH_INDEX_URL)"
    "$VENV/bin/python" -m pip install -q "$torch_spec" 2>/dev/null \
      || "$VENV/bin/python" -m pip install -q "$torch_spec" --index-url "$TORCH_INDEX_URL"
  else
    echo "[setup] installing $torch_spec first"
    "$VENV/bin/python" -m pip install -q "$torch_spec"
  fi
  installed=$("$VENV/bin/python" -c 'import torch; print(torch.__version__, torch.version.cuda)')
  if ! installed_ok "$installed"; then
    echo "[setup] ERROR: asked for torch $TORCH_VERSION ($TORCH_VARIANT) but the environment has torch $installed" >&2
    exit 1
  fi
  echo "[setup] installing vmfcontact (editable) and its dependencies"
  # The constraint keeps every later resolution on the torch just installed (== matches its local tag too).
  echo "torch==$TORCH_VERSION" >"$VENV/torch-constraint.txt"
  PIP_CONSTRAINT="$VENV/torch-constraint.txt" "$VENV/bin/python" -m pip install -q -e ".[test]"
  echo "$want" >"$stamp"
fi
"$VENV/bin/python" -m pip check >/dev/null || { "$VENV/bin/python" -m pip check; exit 1; }
echo "[setup] done: $("$VENV/bin/python" -c 'import torch; print("torch", torch.__version__, "cuda", torch.version.cuda, "GPU visible:", torch.cuda.is_available())')"
