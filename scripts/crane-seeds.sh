#!/bin/sh
# The crane's regression check: trains a crane config on 10 seeds (1.2 M steps each, `--jobs`
# as many as there are cores) and prints, per seed, the final model's success on the 25
# validation episodes of its last evaluation and on 25 test episodes, deterministic and
# sampled, and how many seeds never reach the goal. One to three minutes for crane-gaussian on
# 2 cores (release build); the bounded families' larger networks take 10 to 15 minutes.
#   scripts/crane-seeds.sh [CONFIG] [SEEDS] [OUT] [--set TABLE.KEY=VALUE ...]
# CONFIG defaults to configs/crane-gaussian.toml, SEEDS to 10 (seeds 0..9; or a list such as
# 1000,1001,1002), OUT to a temporary folder removed afterwards. Further arguments go to
# `crane-rl eval` as they are (an ablation: --set ppo.normalize_reward=false). CRANE_RL
# (default target/release/crane-rl) is the binary to run.
# Choose settings by the validation column, never by the test ones: the test episodes are
# for the figures you report.
# Exit status: 0 when every seed's deterministic test success is at least MIN_SUCCESS
# (default 0.7), 1 when one falls short or the sweep failed, 2 for bad input (from crane-rl).
set -eu
here=$(cd "$(dirname "$0")/.." && pwd)
config=${1:-$here/configs/crane-gaussian.toml}
seeds=${2:-10}
out=${3:-}
if [ $# -gt 3 ]; then shift 3; else shift $#; fi
bin=${CRANE_RL:-$here/target/release/crane-rl}
min=${MIN_SUCCESS:-0.7}
if [ -z "$out" ]; then
  tmp=$(mktemp -d)
  trap 'rm -rf "$tmp"' EXIT
  out=$tmp/sweep
fi
# A periodic evaluation only chooses the best model, which this check does not score; the final
# weights are the same bits with or without it.
status=0
"$bin" eval --config "$config" --seeds "$seeds" --episodes 25 --no-progress \
  --set train.eval_freq=0 --out "$out" "$@" > "$out.log" 2>&1 || status=$?
if [ "$status" -ne 0 ]; then
  cat "$out.log" >&2
  exit "$status"
fi
# The validation success of each seed: the final evaluation, the last row of its eval.csv.
for log in "$out"/base/seed*/eval.csv; do
  seed=${log%/eval.csv}
  seed=${seed##*/seed}
  awk -F, -v s="$seed" 'NR == 1 { for (i = 1; i <= NF; i++) c[$i] = i; next }
    { v = $c["success_rate"] } END { print s "," v }' "$log"
done > "$out.validation"
# runs.csv: one row per seed, model, mode and action; the final model's rows.
awk -F, -v min="$min" '
  FNR == NR { val[$1] = $2; next }
  FNR == 1 { for (i = 1; i <= NF; i++) col[$i] = i; next }
  $col["model"] == "final" && $col["variant"] == "base" {
    s = $col["seed"]
    if (!(s in seen)) { seen[s] = 1; order[++n] = s }
    if ($col["mode"] == "deterministic") { det[s] = $col["success_rate"]; coll[s] = $col["collision_rate"] }
    else samp[s] = $col["success_rate"]
  }
  END {
    printf "%-8s %12s %12s %12s %10s\n", "seed", "validation", "test (det)", "test (smp)", "collision"
    for (k = 1; k <= n; k++) {
      s = order[k]
      printf "%-8s %12.2f %12.2f %12.2f %10.2f\n", s, val[s], det[s], samp[s], coll[s]
      sv += val[s]; sd += det[s]; ss += samp[s]; sc += coll[s]
      if (det[s] == 0) zero++
      if (det[s] + 0 < min + 0) short++
    }
    printf "%-8s %12.3f %12.3f %12.3f %10.3f\n", "mean", sv / n, sd / n, ss / n, sc / n
    printf "seeds at 0 test success: %d of %d; below %s: %d\n", zero, n, min, short
    exit short > 0
  }' "$out.validation" "$out/runs.csv"
