#!/usr/bin/env bash
# A Slurm job array of crane-rl workers on one study in PostgreSQL. Every task runs the same
# command; the database hands out the trials. Submit from the shared folder:
#
#   sbatch --array=0-15 deploy/slurm-workers.sh tune configs/tune/crane-beta.toml
#   sbatch --array=0-7  deploy/slurm-workers.sh sweep
#
# Set CRANE_RL_STORAGE (postgresql://user@host:5432/db; the password in ~/.pgpass, mode 0600)
# and CRANE_RL_STUDY before submitting (sbatch passes the environment on), and keep the
# repository, its build and the output folders on a file system every node mounts at the same
# path.
#SBATCH --job-name=crane-rl-worker
#SBATCH --cpus-per-task=1
#SBATCH --mem=2G
#SBATCH --time=24:00:00
#SBATCH --requeue
set -euo pipefail
: "${CRANE_RL_STORAGE:?set CRANE_RL_STORAGE to postgresql://user@host:port/db}"
: "${CRANE_RL_STUDY:?set CRANE_RL_STUDY to the study name}"
export RAYON_NUM_THREADS=1
bin="${CRANE_RL_BIN:-./target/release/crane-rl}"
case "${1:-}" in
  tune)
    # The same tune command on every task: a study of --trials finished trials in all.
    exec "$bin" tune --config "$2" --trials "${CRANE_RL_TRIALS:-100}" \
      --storage "$CRANE_RL_STORAGE" --study "$CRANE_RL_STUDY" \
      --out "runs/tune-$CRANE_RL_STUDY" ;;
  sweep)
    # Runs enqueued by `crane-rl eval --storage ... --study ...` (run once, anywhere).
    exec "$bin" worker --storage "$CRANE_RL_STORAGE" --study "$CRANE_RL_STUDY" --jobs 1 ;;
  *)
    echo "usage: $0 tune CONFIG | sweep" >&2
    exit 2 ;;
esac
