#!/usr/bin/env bash
# Side-by-side benchmark: ours (pacer bench) and PyTorch on the same weights and frame.
# Usage: bench/reference/run.sh [OUT_DIR] [SAMPLES]   (PYTHON defaults to /work/venv-torch/bin/python)
set -euo pipefail
cd "$(dirname "$0")/../.."
OUT=${1:-/tmp/pacer-reference}
SAMPLES=${2:-30}
PYTHON=${PYTHON:-/work/venv-torch/bin/python}
cargo build --release -p pacer-cli
mkdir -p "$OUT"
./target/release/pacer bench --only infer,train --samples "$SAMPLES" --dump "$OUT" --json "$OUT/ours.json"
"$PYTHON" bench/reference/torch_reference.py "$OUT" --samples "$SAMPLES"
