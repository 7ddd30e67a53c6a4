#!/usr/bin/env bash
# Prepares benchmarks/gpu_check.sh for a GPU machine that has PyTorch and Lightning but no package index
# (the lent machines of this project's workplace, and many cluster nodes). Run it here, where pip and pybullet
# work; it writes two ignored folders, which travel with the working tree:
#   .whl/                         pure-Python wheels of what such an image lacks (hydra-core, omegaconf,
#                                 antlr4 runtime, normflows; < 1 MB). gpu_check.sh installs them into
#                                 /tmp/site when an import fails, and never touches the image's torch.
#   data/cache/smoke_everyday     the smoke preset's scenes (pybullet is not needed on the GPU machine)
#   data/cache/smoke_ood
# Usage:  bash benchmarks/gpu_prepare.sh      (then the command it prints; idempotent)
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-.venv/bin/python}; [ -x "$PY" ] || PY=python
# Versions: the ones pyproject.toml admits and this project is tested with. Built with --no-deps: their own
# needs (numpy, torch, PyYAML, packaging) are on a PyTorch image.
WHEELS=(hydra-core==1.3.8 omegaconf==2.3.1 antlr4-python3-runtime==4.9.3 normflows==1.7.3)
mkdir -p .whl
"$PY" -m pip wheel -q --no-deps --only-binary=hydra-core,omegaconf -w .whl "${WHEELS[@]}" 2>&1 \
    | grep -v "is ignored: it is neither" || true
for w in .whl/*.whl; do
    case "$w" in *-none-any.whl) ;; *) echo "not a pure-Python wheel: $w" >&2; exit 1 ;; esac
done
OMP_NUM_THREADS=1 "$PY" - <<'EOF'
import tempfile

from hydra.utils import instantiate

from vmfcontact.train import compose_config

with tempfile.TemporaryDirectory() as d:  # the smoke preset's data, generated once into data/cache/
    instantiate(compose_config(["experiment=smoke"], d).data, _convert_="all").prepare_data()
EOF
size=$(git ls-files -z | du -cb --files0-from=- | tail -1 | cut -f1)
extra=$(du -cb .whl data/cache/smoke_everyday data/cache/smoke_ood | tail -1 | cut -f1)
echo "travels: $(( (size + extra) / 1048576 )) MiB (tracked files + .whl + smoke data; the device tool's limit is 64)"
echo "then, on the GPU machine (carrying .whl, data/cache/smoke_everyday and data/cache/smoke_ood):"
echo "  PYTHON=python bash benchmarks/gpu_check.sh"
