#!/bin/sh
# Whole-process PPO throughput of crane-rl and Stable-Baselines3 (one torch thread) on the same
# LunarLanderContinuous settings, each pair run one right after the other; run on an idle machine.
#   scripts/vs-sb3.sh PYTHON [STEPS] [CRANE_RL_BINARY]
# STEPS (default 65536) should be a multiple of 16384, one rollout of either setting, so that
# both tools train exactly STEPS steps.
# PYTHON is a virtual environment's python with stable-baselines3 and gymnasium[box2d]
# (README, "Benchmarks"). Settings: RL-zoo's (configs/bench/lunar-zoo.toml, the script's default)
# and the paper's larger crane learner (configs/bench/lunar-big.toml, the script's --big).
set -eu
py=${1:?usage: scripts/vs-sb3.sh PYTHON [STEPS] [CRANE_RL_BINARY]}
steps=${2:-65536}
bin=${3:-target/release/crane-rl}
here=$(cd "$(dirname "$0")/.." && pwd)
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
now() { python3 -c 'import time; print(time.time())'; }
echo "| setting | SB3 steps/s | crane-rl steps/s | ratio |"
echo "|---|---|---|---|"
for setting in zoo big; do
  flag=""; [ "$setting" = big ] && flag="--big"
  sb3=$(OMP_NUM_THREADS=1 "$py" "$here/bench/sb3_ppo_lunar.py" "$steps" $flag | sed -n 's/^sb3_ppo_steps_per_s=//p')
  t0=$(now)
  RAYON_NUM_THREADS=1 "$bin" train --config "$here/configs/bench/lunar-$setting.toml" --no-progress \
    --set train.total_timesteps="$steps" --out "$tmp/$setting" > /dev/null 2>&1
  t1=$(now)
  done_steps=$(tail -n 1 "$tmp/$setting/progress.csv" | cut -d, -f2)
  ours=$(python3 -c "print(round($done_steps / ($t1 - $t0)))")
  echo "| $setting | $sb3 | $ours | $(python3 -c "print(f'{$ours / $sb3:.1f}x')") |"
done
