#!/bin/sh
# Train the three shipped refinement policies one after another, on one core, resumable:
# run it again with the same OUT and each tool continues from its checkpoint.
#   nohup nice -n 15 sh scripts/refine_train_all.sh runs/refine 25 > /tmp/refine-train.log 2>&1 &
set -e
OUT=${1:-runs/refine}
MINUTES=${2:-25}
export OMP_NUM_THREADS=1
for tool in ${TOOLS:-brush fude marker}; do
    calli --quiet train refine --tool "$tool" --out "$OUT" --minutes "$MINUTES"
done
