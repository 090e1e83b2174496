#!/usr/bin/env bash
# Build the extension, install it into the real Blender (/work/shared/tools/real-blender),
# and run check_refinement_preview.py under Xvfb RUNS times (1 by default). Run from the worktree.
set -euo pipefail
RUNS=${RUNS:-1}
REAL_BLENDER=${REAL_BLENDER:-/work/shared/tools/real-blender}
rm -rf /tmp/laplace-dist
.venv/bin/python scripts/build_extension.py --platform current --output-dir /tmp/laplace-dist
zip=$(ls /tmp/laplace-dist/*.zip | head -n 1)
"$REAL_BLENDER" run blender --command extension install-file -r user_default -e "$zip"
failed=0
for run in $(seq "$RUNS"); do
  if timeout 180 "$REAL_BLENDER" gui blender --python tests/blender/gui/check_refinement_preview.py \
      >"/tmp/laplace-preview-check-$run.log" 2>&1 \
      && grep -q "LAPLACE-CHECK label .Converged." "/tmp/laplace-preview-check-$run.log"; then
    echo "run $run: $(grep 'LAPLACE-CHECK' "/tmp/laplace-preview-check-$run.log" | tr '\n' ' ')"
  else
    echo "run $run: FAILED (see /tmp/laplace-preview-check-$run.log)"; failed=1
  fi
done
exit $failed
