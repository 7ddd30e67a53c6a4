#!/usr/bin/env bash
# GPU checks of issue 17, one printed line per check, all within $BUDGET seconds (default 420).
#   bash benchmarks/gpu_prepare.sh               (first, where pip and pybullet work: wheels + smoke data)
#   bash benchmarks/gpu_check.sh                 (from the repository root; .venv/bin/python, $PYTHON or python)
#   GPU_CHECK_DEVICE=cpu bash benchmarks/gpu_check.sh   (a dry run of every line on the CPU, small sizes)
# On an image without the package index, the wheels in .whl/ are installed into /tmp/site when an import
# fails; the project itself is used from src/ (no install needed). Logs go to $LOGS (default a temp folder).
# On this workplace's lent machine (the device tool), after gpu_prepare.sh, one call:
#   command: PYTHON=python LOGS=/tmp/gc bash benchmarks/gpu_check.sh; cp /tmp/gc/*.log "$OUT"/
#   carry:   .whl data/cache/smoke_everyday data/cache/smoke_ood      timeout_s: 480
set -uo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-.venv/bin/python}; [ -x "$PY" ] || PY=python
LOGS=${LOGS:-$(mktemp -d)}; mkdir -p "$LOGS"
DEVICE=${GPU_CHECK_DEVICE:-cuda}
DEADLINE=$((SECONDS + ${BUDGET:-420}))
export WANDB_MODE=offline WANDB_SILENT=true PYTHONUNBUFFERED=1 PYTHONPATH="$PWD/src${PYTHONPATH:+:$PYTHONPATH}"
if ! "$PY" -c 'import hydra, omegaconf, normflows' 2>/dev/null; then
    ls .whl/*.whl >/dev/null 2>&1 || { echo "setup    FAILED: hydra/normflows missing and no .whl/ (run benchmarks/gpu_prepare.sh)"; exit 1; }
    "$PY" -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade --target /tmp/site .whl/*.whl \
        || { echo "setup    FAILED: pip install of .whl/"; exit 1; }
    export PYTHONPATH="$PYTHONPATH:/tmp/site"
fi
if [ "$DEVICE" = cuda ]; then
    GPU=(trainer=gpu); DDP=(trainer=ddp trainer.devices=1); SIZE=()
    "$PY" -c 'import torch; print(f"device   {torch.cuda.get_device_name(0)}, torch {torch.__version__}, cuda {torch.version.cuda}")' || exit 1
else  # the same lines on the CPU: trainer=cpu / ddp_cpu, and gpu_check.py at small sizes
    GPU=(trainer=cpu); DDP=(trainer=ddp_cpu trainer.devices=1); SIZE=(--device cpu --points 2048 --batch 2 --scale tiny)
    export OMP_NUM_THREADS=${OMP_NUM_THREADS:-1}
    echo "device   cpu (dry run), torch $("$PY" -c 'import torch; print(torch.__version__)')"
fi
left() { local l=$((DEADLINE - SECONDS)); echo $((l < $1 ? (l > 1 ? l : 1) : $1)); }  # min(cap, time left)
check() {  # check NAME CAP train.py-overrides...: one line, ok with the wall time and global_step, or the last error line
  local name=$1 cap; cap=$(left "$2"); shift 2
  local dir="$LOGS/$name" t0=$SECONDS rc
  timeout "$cap" "$PY" train.py experiment=smoke logger=none max_steps=12 pretrain_steps=6 "$@" "hydra.run.dir=$dir" >"$dir.log" 2>&1
  rc=$?
  if [ $rc -eq 0 ]; then
    echo "$name $(printf '%*s' $((8 - ${#name})) '')ok in $((SECONDS - t0)) s, global_step $("$PY" -c "import json; print(json.load(open('$dir/metrics.json'))['global_step'])")"
  else
    echo "$name $(printf '%*s' $((8 - ${#name})) '')FAILED (rc $rc$([ $rc -eq 124 ] && echo ", over $cap s")): $(grep -v '^\s' "$dir.log" | grep -iE 'error|exception' | tail -1)"
  fi
}
bench() {  # bench WHAT CAP: one benchmarks/gpu_check.py check
  local cap rc; cap=$(left "$2")
  timeout "$cap" "$PY" benchmarks/gpu_check.py "$1" "${SIZE[@]}" 2>"$LOGS/$1.log"
  rc=$?
  [ $rc -eq 0 ] || echo "$1 $(printf '%*s' $((8 - ${#1})) '')FAILED (rc $rc$([ $rc -eq 124 ] && echo ", over $cap s")): $(grep -iE 'error|exception' "$LOGS/$1.log" | tail -1)"
}
check smoke 90 "${GPU[@]}" encoder=pointnext loss=bayes recon=true
check ddp1 75 "${DDP[@]}" encoder=pointnext loss=bayes recon=true
check bf16 60 "${GPU[@]}" trainer.precision=bf16-mixed encoder=spotr loss=bayes recon=true
check fp16 60 "${GPU[@]}" trainer.precision=16-mixed encoder=pointnet2 loss=bayes recon=true
bench fps 40
bench latency 60
bench memory 120
bench syncs 40
echo "done     in $SECONDS s (logs in $LOGS)"
