#!/usr/bin/env bash
# Data of the estimator's CPU budget (docs/estimator.md, "CPU budget"): world A = 20 min fixed-object +
# 10 min moving-object, world B = moving-object from another seed (the cross-world row). Each set is
# synthesized, ingested and labelled with audio-aligned onsets; world truth stays in the raw sessions.
#
#   recipes/cpu_budget_data.sh OUT [FIXED_MIN MOVING_MIN WORLD_B_MIN]
#
# Re-running skips the sets whose labelled root already exists.
set -euo pipefail
OUT=${1:?usage: cpu_budget_data.sh OUT [FIXED_MIN MOVING_MIN WORLD_B_MIN]}
FIXED_MIN=${2:-20}
MOVING_MIN=${3:-10}
WORLD_B_MIN=${4:-5}
WORKERS=${WORKERS:-2}
VIBEACT=${VIBEACT:-vibeact}
mkdir -p "$OUT"

build() {  # name kind minutes seed
    local name=$1 kind=$2 minutes=$3 seed=$4
    if [[ -d "$OUT/${name}_labelled" ]]; then echo "$name: labelled already, skipped"; return; fi
    local t0=$SECONDS
    rm -rf "$OUT/raw/$name" "$OUT/$name"
    $VIBEACT synth --kind "$kind" --minutes "$minutes" --seed "$seed" --out "$OUT/raw/$name" \
        --session-minutes 2.5 --workers "$WORKERS"
    $VIBEACT ingest "$OUT/raw/$name" --repo-id "local/$name" --root "$OUT/$name" --workers "$WORKERS"
    $VIBEACT label --repo-id "local/$name" --root "$OUT/$name" --out "$OUT/${name}_labelled.tmp" \
        --onsets audio --workers "$WORKERS"
    mv "$OUT/${name}_labelled.tmp" "$OUT/${name}_labelled"
    echo "$name: $kind ${minutes} min seed $seed built in $((SECONDS - t0)) s"
}

build moving_a moving-object "$MOVING_MIN" 1301
build fixed_a fixed-object "$FIXED_MIN" 1302
build moving_b moving-object "$WORLD_B_MIN" 2301
for name in moving_a fixed_a moving_b; do
    echo "== label quality: $name"
    $VIBEACT label-quality --repo-id "local/$name" --root "$OUT/${name}_labelled"
done
