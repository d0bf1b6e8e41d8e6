#!/usr/bin/env bash
# Re-record the reference bags through the ROS closed loop (lockstep, deterministic).
# Usage: bags/record.sh [NAME ...]   (default: all). Run from the repository root after make setup.
set -euo pipefail
cd "$(dirname "$0")/.."
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
declare -A SCENARIOS=(
  [severe_step_mu0.2]="--reference step --mu 0.2"
  [severe_step_mu0.35]="--reference step --mu 0.35"
  [severe_step_mu0.6]="--reference step --mu 0.6"
  [severe_modified_mu0.2]="--reference modified --mu 0.2"
  [severe_modified_mu0.35]="--reference modified --mu 0.35"
  [severe_modified_mu0.6]="--reference modified --mu 0.6"
  [severe_modified_sine_mu]="--reference modified --mu-profile sine:0.35,0.1,0.5 --duration 3"
)
names=("$@")
[ ${#names[@]} -gt 0 ] || names=($(printf '%s\n' "${!SCENARIOS[@]}" | sort))
for name in "${names[@]}"; do
  rm -rf "bags/$name" "out/bags/$name"
  .venv/bin/ewb-bringup --mode lockstep --force 30000 ${SCENARIOS[$name]} \
    --out "out/bags/$name" --record "bags/$name" > /dev/null
  echo "$name: $(du -sh "bags/$name" | cut -f1)"
done
