#!/usr/bin/env bash
# GPU checks of issue 17, < 10 minutes on one GPU; one line per check (untested until a device is lent).
#   bash benchmarks/gpu_check.sh            (from the repository root; .venv/bin/python or $PYTHON)
set -uo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-.venv/bin/python}; [ -x "$PY" ] || PY=python
OUT=${OUT:-$(mktemp -d)}
export WANDB_MODE=offline WANDB_SILENT=true
"$PY" -c 'import torch; print(f"device   {torch.cuda.get_device_name(0)}, torch {torch.__version__}, cuda {torch.version.cuda}")' || exit 1
check() {  # check NAME SECONDS train.py-overrides...: one line, ok with the wall time and global_step, or the last error line
  local name=$1 limit=$2; shift 2
  local dir="$OUT/$name" t0=$SECONDS
  if timeout "$limit" "$PY" train.py experiment=smoke logger=none max_steps=12 pretrain_steps=6 "$@" "hydra.run.dir=$dir" >"$dir.log" 2>&1; then
    echo "$name $(printf '%*s' $((8 - ${#name})) '')ok in $((SECONDS - t0)) s, global_step $("$PY" -c "import json; print(json.load(open('$dir/metrics.json'))['global_step'])")"
  else
    echo "$name $(printf '%*s' $((8 - ${#name})) '')FAILED (rc $?): $(grep -v '^\s' "$dir.log" | grep -iE 'error|exception' | tail -1)"
  fi
}
check smoke 180 trainer=gpu encoder=pointnext loss=bayes recon=true          # also generates data/cache/smoke_* once
check ddp1 120 trainer=ddp trainer.devices=1 encoder=pointnext loss=bayes recon=true
check bf16 90 trainer=gpu trainer.precision=bf16-mixed encoder=spotr loss=bayes recon=true
check fp16 90 trainer=gpu trainer.precision=16-mixed encoder=pointnet2 loss=bayes recon=true
timeout 60 "$PY" benchmarks/gpu_check.py fps || echo "fps      FAILED"
timeout 90 "$PY" benchmarks/gpu_check.py latency || echo "latency  FAILED"
timeout 180 "$PY" benchmarks/gpu_check.py memory || echo "memory   FAILED"
