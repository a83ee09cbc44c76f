#!/usr/bin/env bash
# Set up the environment, then estimate disparity for the shipped sample pair (assets/sample/)
# into out/demo/ and compare it with the pair's known ground truth.
#
#   MONSTERPP_WEIGHTS=/path/to/Mix_all_large.pth bash scripts/demo.sh
#   bash scripts/demo.sh --weights /path/to/Mix_all_large.pth [more monsterpp predict options]
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
PY="$(bash "$ROOT/scripts/setup_env.sh")"
OUT="${MONSTERPP_DEMO_OUT:-$ROOT/out/demo}"
SAMPLE="$ROOT/assets/sample"

"$PY" -m monsterpp.cli predict --left "$SAMPLE/left.png" --right "$SAMPLE/right.png" --out "$OUT" "$@"

"$PY" - "$OUT/left.pfm" "$SAMPLE/disp_gt.pfm" <<'PYEOF'
import sys
import numpy as np
from monsterpp.data.formats import read_pfm

pred, gt = read_pfm(sys.argv[1]), read_pfm(sys.argv[2])
err = np.abs(pred - gt)
print(f"demo: end-point error against the sample's ground truth: mean {err.mean():.2f} px, "
      f"{100 * (err > 3).mean():.1f}% of pixels off by more than 3 px")
print(f"demo: outputs in {sys.argv[1][:-len('left.pfm')]} (left.pfm, left.png, left_color.png)")
PYEOF
