#!/usr/bin/env bash
# Run the benchmark suite of issue 6 and write benchmarks/results.json (and the profile).
# Run from the repository root:  bash benchmarks/run.sh
set -euo pipefail
cd "$(dirname "$0")/.."
suffusion bench --json benchmarks/results.json "$@"
suffusion bench --profile benchmarks/profile_triaxial_fast.txt > /dev/null
