#!/usr/bin/env bash
# Runs the dense-capture table (issue 11) for one scene, part by part, in priority order:
# every variant at k = 20 (all methods, trainer seed 0; then uniform and conmax3d with
# trainer seed 1) before k = 40. Each part resumes, so the script can be stopped and rerun.
#
#   bash scripts/run_dense_parts.sh beer bench_results/dense_beer
#   bash scripts/run_dense_parts.sh bonsai bench_results/dense_bonsai
#
# Run one scene per process (one core each): the two result folders are summarised apart.
# The configs predate the 2026-12-16 rename ("conmax3d" there is today's conmax3d-concepts,
# "conmax3d-view" today's conmax3d): to resume the recorded folders, run from the checkout
# they ran at (0c0a9f8); today's code would redo every run (docs/benchmarks.md).
set -euo pipefail
scene="$1"
results="$2"
here="$(cd "$(dirname "$0")/.." && pwd)"
export CONMAX3D_DATA="${CONMAX3D_DATA:-$here/../shared/data}"
for k in 20 40; do
  for variant in clean blur pause exposure; do
    for part in a b; do
      conmax3d bench "$here/benchmarks/configs/dense_${scene}_${variant}_k${k}${part}.toml" "$results"
    done
  done
done
