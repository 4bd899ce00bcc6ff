#!/usr/bin/env bash
# The CLI end to end: four participants' sessions -> dataset -> H labels and tags -> stats ->
# a participant-disjoint split, audited -> an .rrd for the Rerun viewer.
#
#   examples/workflow.sh [OUT_DIR]        (uses .venv/bin/pointdata when run from the repo)
set -euo pipefail
here="$(cd "$(dirname "$0")/.." && pwd)"
PD=${POINTDATA:-"$here/.venv/bin/pointdata"}
out=${1:-$(mktemp -d)}
mkdir -p "$out"
cd "$out"

for i in 1 2 3 4; do  # one short session per participant, each with its own latency and a dropout
  "$PD" synth "P0$i-take1" --seconds 3 --participant "P0$i" --latency-s "0.0$((2 * i))" --dropout 1 --seed "$i" >/dev/null 2>&1
done
"$PD" ingest P0*-take1 --out ds -q
"$PD" validate ds
"$PD" labels set ds --where "P" --pointing true          # every MoCap-labelled frame shows pointing
"$PD" tags add ds --tag occlusion --where "participant == 'P02' and frame_index < 15"
"$PD" stats ds --by participant --png stats.png > stats.txt && head -n 12 stats.txt
"$PD" split ds --name main --test-fraction 0.25 --val-fraction 0.25 --seed 0
"$PD" split check ds main --images
"$PD" inspect ds --session P01-take1 --save P01.rrd
echo "workflow done in $out"
