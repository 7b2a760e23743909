#!/bin/sh
# Train the three shipped refinement policies one after another, on one core, resumable:
# run it again with the same OUT and each tool continues from its checkpoint. Each run takes
# the settings of the shipped policy's card (calli train refine's default); the brush and the
# fude pen stop at their step count, the marker's SAC at MINUTES (its card's recipe).
#   nohup nice -n 15 sh scripts/refine_train_all.sh runs/refine 20 > /tmp/refine-train.log 2>&1 &
set -e
OUT=${1:-runs/refine}
MINUTES=${2:-20}
export OMP_NUM_THREADS=1
for tool in ${TOOLS:-brush fude marker}; do
    if [ "$tool" = marker ]; then
        calli --quiet train refine --tool "$tool" --out "$OUT" --minutes "$MINUTES"
    else
        calli --quiet train refine --tool "$tool" --out "$OUT"
    fi
done
