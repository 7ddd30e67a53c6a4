#!/usr/bin/env bash
# Train the 18-cell grid, evaluate every run, and build the Table I layout, in one go.
#   bash sweeps/run_grid.sh ablation_small results/ablation_small   # this CPU's scale (~1 hour on 2 cores)
#   bash sweeps/run_grid.sh ablation_smoke /tmp/smoke_grid          # seconds a run
# Arguments: experiment preset (src/vmfcontact/conf/experiment/), output directory (runs go to <out>_runs/).
set -euo pipefail
cd "$(dirname "$0")/.."
EXP=${1:-ablation_small}
OUT=${2:-results/$EXP}
PY=${PY:-.venv/bin/python}
RUNS="${OUT}_runs"
OMP_NUM_THREADS=1 "$PY" train.py -m "experiment=$EXP" hydra/launcher=joblib hydra.launcher.n_jobs=2 \
  "hydra.sweep.dir=$RUNS" || echo "[grid] some runs failed; the table lists them"
for d in "$RUNS"/*/; do
  if [ -f "$d/checkpoints/last.ckpt" ]; then "$PY" -m vmfcontact.evaluate "run_dir=$d" || echo "[grid] evaluation of $d failed"; fi
done
"$PY" -m vmfcontact.table "runs_dir=$RUNS" "out=$OUT"
