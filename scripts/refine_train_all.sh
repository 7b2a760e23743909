#!/bin/sh
# Train the three shipped refinement policies one after another, on one core, resumable:
# run it again with the same OUT and each tool continues from its checkpoint, and the teacher's
# searches already made are read back from OUT/TOOL/searched. Each run takes the settings of the
# shipped policy's card (calli train refine's default: searched residuals cloned with DAgger,
# then a fixed number of SAC steps for the critics), 15-30 minutes a tool on a loaded core.
#   nohup nice -n 15 sh scripts/refine_train_all.sh runs/refine > /tmp/refine-train.log 2>&1 &
set -e
OUT=${1:-runs/refine}
export OMP_NUM_THREADS=1
for tool in ${TOOLS:-brush fude marker}; do
    calli --quiet train refine --tool "$tool" --out "$OUT"
done
