#!/bin/bash
# Idle-machine training time of arm_reach_vision, one run at a time: a checkout with the convergence
# test on seeds 0-2, and one of the previous default (b91600e) on seed 0.
#
#   bash idle_timing.sh NEW_CHECKOUT OLD_CHECKOUT OUT_DIR     (PYTHON: the interpreter, default python)
#
# Each run's minutes of training are the sum of seconds.total in OUT_DIR/NAME/metrics.jsonl; the
# command's wall time goes to OUT_DIR/times.txt.
set -u
new=$(realpath "$1"); old=$(realpath "$2"); out=$(realpath -m "$3")
python=${PYTHON:-$(command -v python)}
python=$(cd "$(dirname "$python")" && pwd)/$(basename "$python")  # absolute, the venv kept
mkdir -p "$out"
run() {  # name checkout seed
  local start end status
  start=$(date +%s.%N)
  (cd "$2" && MUJOCO_GL=egl PYTHONPATH="$2" "$python" -m gps.cli --quiet run experiments/arm_reach_vision \
      --seed "$3" --out "$out/$1") > "$out/$1.log" 2>&1
  status=$?
  end=$(date +%s.%N)
  echo "$1 exit $status wall $(python3 -c "print(round(($end - $start) / 60, 2))") min" >> "$out/times.txt"
}
run new_seed0 "$new" 0
run new_seed1 "$new" 1
run new_seed2 "$new" 2
run base_seed0 "$old" 0
