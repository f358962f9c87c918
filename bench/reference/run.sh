#!/usr/bin/env bash
# Side-by-side benchmark: ours (pacer bench) and PyTorch on the same weights and frame.
# Usage: [PYTHON=venv/bin/python] bench/reference/run.sh [OUT_DIR] [SAMPLES]
# PYTHON defaults to the python3 on PATH; it needs torch, numpy and safetensors (README.md).
set -euo pipefail
cd "$(dirname "$0")/../.."
OUT=${1:-/tmp/pacer-reference}
SAMPLES=${2:-30}
PYTHON=${PYTHON:-python3}
if ! "$PYTHON" -c 'import torch, numpy, safetensors' 2>/dev/null; then
    echo "run.sh: $PYTHON cannot import torch, numpy and safetensors; set PYTHON=... to a venv that has them (bench/reference/README.md)" >&2
    exit 2
fi
cargo build --release -p pacer-cli
mkdir -p "$OUT"
./target/release/pacer bench --only infer,train --samples "$SAMPLES" --dump "$OUT" --json "$OUT/ours.json"
"$PYTHON" bench/reference/torch_reference.py "$OUT" --samples "$SAMPLES"
# Ours again after the peers: on a shared machine the two runs of ours bracket the peers' run,
# and the report gives the ratios against both.
./target/release/pacer bench --only infer,train --samples "$SAMPLES" --json "$OUT/ours-after.json"
"$PYTHON" bench/reference/torch_reference.py "$OUT" --report
