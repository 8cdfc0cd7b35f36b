#!/bin/sh
# Commits the compact state of a protocol folder to git while `crane-rl protocol` runs, so that
# a fresh clone on another machine continues it (docs/protocol.md, "Publishing a run"):
#   scripts/protocol-commit.sh [DIR]   (DIR: results/protocol; PROTOCOL: configs/protocol.toml)
# The protocol's processes are paused (SIGSTOP) while the files are staged, so each study file
# is staged with its rollback journal if a transaction was under way, and resumed (SIGCONT)
# after. Trial folders, checkpoints and models are left out by .gitignore, except the final
# models of the seeds the report replays (its index.md names them), which are added by name;
# runs still training are left out whole.
# Only the folder is staged: other changes in the work tree stay as they are, and anything
# else already staged is refused (the commit takes the index as it is: a commit with the folder
# as pathspec would put back the models taken out of the index).
set -eu
dir=${1:-results/protocol}
[ -f "$dir/protocol.lock" ] || { echo "$dir: not a protocol folder (no protocol.lock)" >&2; exit 2; }
if ! git diff --cached --quiet -- ":(exclude)$dir"; then
  echo "changes outside $dir are staged; commit or unstage them first" >&2
  exit 2
fi
pids=$(pgrep -f "crane-rl[^ ]* protocol " || true)
resume() { [ -z "$pids" ] || kill -CONT $pids 2>/dev/null || true; }
trap resume EXIT
[ -z "$pids" ] || kill -STOP $pids
git add -A -- "$dir"
# "gaussian [crane-gaussian-1, swap-kumaraswamy], best seed (3, ..." -> the run's final model.
# Models a rewritten report no longer replays leave the index (the files stay on disk).
named=$(mktemp)
if [ -f "$dir/report/index.md" ]; then
  sed -n 's/.*\[\([A-Za-z0-9_.-]*\)\(, \([A-Za-z0-9_.-]*\)\)\{0,1\}\], \(best\|median\) seed (\([0-9]*\),.*/\1 \3 \5/p' \
    "$dir/report/index.md" | while read -r sweep variant seed; do
      [ -n "$seed" ] || { seed=$variant; variant=base; }
      model="$dir/retrain/$sweep/$variant/seed$seed/model.safetensors"
      if [ -f "$model" ]; then git add -f -- "$model"; echo "$model" >> "$named"; fi
    done
fi
git ls-files -- "$dir" | grep '/model\.safetensors$' | grep -vxF -f "$named" | while read -r model; do
  git rm -q --cached -- "$model"
done
rm -f "$named"
# A run still training is left out: its checkpoint is not committed, so a clone could not
# continue it, and without its folder the clone trains it again from the start.
if [ -d "$dir/retrain" ]; then
  find "$dir/retrain" -name config.toml | while read -r cfg; do
    run=${cfg%/config.toml}
    [ -f "$run/test_episodes.csv" ] || git reset -q -- "$run"
  done
fi
resume
trap - EXIT
if git diff --cached --quiet -- "$dir"; then
  echo "$dir: nothing new to commit"
  exit 0
fi
state=$("${CRANE_RL:-target/release/crane-rl}" protocol --config "${PROTOCOL:-configs/protocol.toml}" --out "$dir" --status 2>/dev/null \
  | awk '$2 ~ /\// && $2 !~ /^0\// {printf "%s %s, ", $1, $2}' | sed 's/, $//')
git commit -q -m "results/protocol: the run's state (${state:-no stage begun})"
git log --oneline -1
