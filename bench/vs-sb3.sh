#!/bin/sh
# Whole-process PPO throughput of crane-rl and Stable-Baselines3 (one torch thread) on the same
# LunarLanderContinuous settings; run on an idle machine.
#   bench/vs-sb3.sh [--paired] PYTHON [STEPS] [CRANE_RL_BINARY]
# STEPS (default 65536) should be a multiple of 16384, one rollout of either setting, so that
# both tools train exactly STEPS steps.
# PYTHON is a virtual environment's python with stable-baselines3 and gymnasium[box2d]
# (docs/benchmarks.md). Settings: RL-zoo's (bench/lunar-zoo.toml, the script's default)
# and the paper's larger crane learner (bench/lunar-big.toml, the script's --big).
#
# Default (a lone run, as a user runs crane-rl): crane-rl, then SB3, then crane-rl again, one
# after the other; crane-rl's figure is the mean of its two runs, which bracket SB3's, so a
# drift of the host's speed during SB3's minute shifts both sides alike. "crane-rl" is the
# whole process (start-up, final evaluation and files included); "loop" is its training loop
# alone (progress.csv's wall time), which is how SB3's figure is timed (model.learn() only).
#
# --paired: both at the same time, each pinned to its own core (taskset): SB3 trains once on
# core 0 while crane-rl, with one environment thread, trains again and again on core 1 until
# SB3 is done; crane-rl's figure is its steps over the time of its completed runs. Both see the
# same host over the same minute, so the ratio is the steadiest this machine gives, but for
# crane-rl on one core: a lone run also steps its envs on the second core.
set -eu
paired=0
if [ "${1:-}" = --paired ]; then paired=1; shift; fi
py=${1:?usage: bench/vs-sb3.sh [--paired] PYTHON [STEPS] [CRANE_RL_BINARY]}
steps=${2:-65536}
bin=${3:-target/release/crane-rl}
here=$(cd "$(dirname "$0")/.." && pwd)
tmp=$(mktemp -d)
pin=""
trap 'rm -rf "$tmp"' EXIT
# GNU date: a python3 -c here would add its start-up (about 0.3 s on this machine) to crane-rl's time.
now() { date +%s.%N; }
# All arithmetic in awk (no python3 between timed runs, where its start-up would compete).
calc() { awk "BEGIN { printf \"${2:-%.9g}\\n\", $1 }"; }
sb3() { # setting [taskset prefix...]: prints SB3's steps/s
  setting=$1; shift
  flag=""; [ "$setting" = big ] && flag="--big"
  OMP_NUM_THREADS=1 "$@" "$py" "$here/bench/sb3_ppo_lunar.py" "$steps" $flag \
    | sed -n 's/^sb3_ppo_steps_per_s=//p'
}
train() { # setting out [train flags...]: one crane-rl training, pinned as $pin says; prints
  # "steps whole-process-seconds training-loop-seconds"
  setting=$1; out=$2; shift 2
  t0=$(now)
  if ! RAYON_NUM_THREADS=1 $pin "$bin" train --config "$here/bench/lunar-$setting.toml" \
    --no-progress --set train.total_timesteps="$steps" --out "$out" "$@" > "$out.log" 2>&1; then
    cat "$out.log" >&2
    return 1
  fi
  t1=$(now)
  tail -n 1 "$out/progress.csv" | awk -F, -v s="$(calc "$t1 - $t0")" '{ print $2, s, $NF }'
}
ours() { # setting out: prints "whole-process loop" steps/s of one lone training
  r=$(train "$@") || return 1
  set -- $r
  echo "$(calc "$1 / $2" %.0f) $(calc "$1 / $3" %.0f)"
}
ratio() { echo "$(calc "$1 / $2" %.1f)x"; }

if [ "$paired" = 0 ]; then
  echo "| setting | SB3 steps/s | crane-rl before / after SB3 | crane-rl (mean) | ratio | loop (mean) | loop ratio |"
  echo "|---|---|---|---|---|---|---|"
  for setting in zoo big; do
    first=$(ours "$setting" "$tmp/$setting-1")
    s=$(sb3 "$setting")
    second=$(ours "$setting" "$tmp/$setting-2")
    set -- $first $second
    w1=$1; l1=$2; w2=$3; l2=$4
    w=$(( (w1 + w2) / 2 )); l=$(( (l1 + l2) / 2 ))
    echo "| $setting | $s | $w1 / $w2 | $w | $(ratio "$w" "$s") | $l | $(ratio "$l" "$s") |"
  done
  exit 0
fi

pin="taskset -c 1"
echo "| setting | SB3 steps/s (core 0) | crane-rl steps/s (core 1, one env thread) | runs | ratio |"
echo "|---|---|---|---|---|"
for setting in zoo big; do
  sb3 "$setting" taskset -c 0 > "$tmp/sb3" &
  pid=$!
  runs=0; total_steps=0; total_s=0
  while kill -0 "$pid" 2> /dev/null; do
    if ! run=$(train "$setting" "$tmp/$setting-p" --set train.env_threads=1); then
      # SB3 and its pipeline run in a subshell: stop its children, then the subshell.
      pkill -P "$pid" 2> /dev/null || true
      kill "$pid" 2> /dev/null || true
      exit 1
    fi
    # Only a run that ended inside SB3's run counts: both then ran over the same interval.
    if kill -0 "$pid" 2> /dev/null; then
      set -- $run
      runs=$((runs + 1))
      total_steps=$((total_steps + $1))
      total_s=$(calc "$total_s + $2")
    fi
    rm -rf "$tmp/$setting-p" "$tmp/$setting-p.log"
  done
  wait "$pid"
  s=$(cat "$tmp/sb3")
  if [ "$runs" = 0 ]; then
    echo "| $setting | $s | no crane-rl run ended within SB3's: use more STEPS | 0 | |"
    continue
  fi
  o=$(calc "$total_steps / $total_s" %.0f)
  echo "| $setting | $s | $o | $runs | $(ratio "$o" "$s") |"
done
