#!/bin/sh
# The long run of the fuzz harness (tests/fuzz.rs): ROUNDS mutations per input (default 200)
# from SEED (default: the time), each fed to the command that reads it; every input must end
# in exit 0 or 2 with one message, never a panic, a hang or a write outside its folders.
#   scripts/fuzz.sh [ROUNDS] [SEED]
# A failure names its input and round; rerun with the same SEED to replay it.
set -eu
cd "$(dirname "$0")/.."
rounds=${1:-200}
seed=${2:-$(date +%s)}
echo "fuzz: $rounds rounds per input, FUZZ_SEED=$seed"
FUZZ_ROUNDS=$rounds FUZZ_SEED=$seed cargo test --release --test fuzz -- --nocapture --test-threads 1
