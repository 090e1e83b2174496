#!/usr/bin/env bash
# Build the extension, install it into the real Blender (/work/shared/tools/real-blender), and
# run one GUI check under Xvfb RUNS times (1 by default). Run from the worktree:
#
#   tests/blender/gui/run_check.sh check_add_handle_undo "undo survived"   # RUNS=4 for the crash
#   tests/blender/gui/run_check.sh check_refinement_preview "label 'Converged'"
#   tests/blender/gui/run_check.sh check_refinement_preview "label 'Converged'" subspace
#   tests/blender/gui/run_check.sh check_grab_cancel "cancelled"
#   TIMEOUT=1500 tests/blender/gui/run_check.sh check_refinement_preview "label 'Converged'" subspace 420x400
#
# Arguments after MARK go to the check, after Blender's "--".
# A run passes when Blender exits 0 and prints "LAPLACE-CHECK <MARK>".
set -euo pipefail
CHECK=$1
MARK=$2
shift 2
RUNS=${RUNS:-1}
TIMEOUT=${TIMEOUT:-180}  # seconds per run
REAL_BLENDER=${REAL_BLENDER:-/work/shared/tools/real-blender}
rm -rf /tmp/laplace-dist
.venv/bin/python scripts/build_extension.py --platform current --output-dir /tmp/laplace-dist
zip=$(ls /tmp/laplace-dist/*.zip | head -n 1)
"$REAL_BLENDER" run blender --command extension install-file -r user_default -e "$zip"
failed=0
for run in $(seq "$RUNS"); do
  log="/tmp/laplace-$CHECK-$run.log"
  if timeout "$TIMEOUT" "$REAL_BLENDER" gui blender --python "tests/blender/gui/$CHECK.py" -- "$@" >"$log" 2>&1 \
      && grep -qF "LAPLACE-CHECK $MARK" "$log"; then
    echo "run $run: $(grep 'LAPLACE-CHECK' "$log" | tr '\n' ' ')"
  else
    echo "run $run: FAILED (see $log)"; failed=1
  fi
done
exit $failed
