#!/usr/bin/env bash
# The study runner at the paper's scale (--full) on a Slurm cluster: a job
# array whose task i runs shard i of n of every experiment (the (cell, seed)
# jobs j with j % n == i), then one job that starts when every task has
# succeeded and merges the shards into the per-seed CSVs, summaries, plots
# and tables. Run from the repository root on a login node:
#
#   bash docs/study-full.sh                    # 16 shards into runs/
#   SHARDS=32 OUT=runs-2 TIME=24:00:00 bash docs/study-full.sh
#
# A --full run has not been timed (the quick run of every experiment takes
# 73 s of CPU on two cores here); set TIME, the array tasks' wall-clock limit, to suit.
# OUT must be a fresh directory on a file system every node sees: merge
# combines every shard CSV it finds there and does not check that all n are
# present. Sharding changes no byte of the results (tests/study.rs).
set -euo pipefail
SHARDS=${SHARDS:-16}
OUT=${OUT:-runs}
CPUS=${CPUS:-4}
TIME=${TIME:-12:00:00}
cargo build --release --example study
mkdir -p "$OUT"
study="$PWD/target/release/examples/study"
array=$(sbatch --parsable --job-name=betafit-study --array="0-$((SHARDS - 1))" \
  --cpus-per-task="$CPUS" --time="$TIME" --output="$OUT/slurm-%A_%a.out" \
  --wrap "'$study' all --full --shard \$SLURM_ARRAY_TASK_ID/$SHARDS --out '$OUT' --jobs $CPUS")
sbatch --parsable --job-name=betafit-merge --dependency="afterok:${array%%;*}" \
  --time=01:00:00 --output="$OUT/slurm-merge-%j.out" \
  --wrap "'$study' merge --out '$OUT'"
echo "submitted array ${array%%;*} ($SHARDS tasks) and its merge; results in $OUT/"
