#!/usr/bin/env python3
"""Projects the paper's whole protocol's wall time on this machine.

For each shipped config (configs/{crane,lunar}-{gaussian,kumaraswamy,beta}.toml) it trains two
runs at once, as the sweeper and the tuner use a 2-core machine (one training per core), for
a short budget with the config's own evaluations, and takes the pair's combined steps per
second of wall time (evaluation and checkpoints included). It multiplies by the protocol's
step counts (docs/protocol.md):

  tune     100 trials x 1.2 M steps x the fraction of the budget a trial trains on average
           (the median pruner stops some early; --tune-fraction, or measured from a study's
           run folders with --study-dir)
  retrain  the top 3 x 10 seeds x 1.2 M
  swap     the top 3 x 10 seeds x 1.2 M again with the other family, for the Gaussian and
           Kumaraswamy configs only (the protocol swaps every retrained rank)

The shipped configs run the small networks; the tuner's trials and the retrained ranks run
the networks and batches it chose, often four times slower. `--tuned results/protocol` times,
for each pair, the three configs a protocol run's study chose (`tune/PAIR/best-1..3.toml`) and
projects from their mean speed instead (the shipped config where a study has not finished).

Run on an idle machine:
  python3 bench/project-protocol.py --bin target/release/crane-rl [--steps 98304]
      [--study-dir runs/tune-crane-beta-1h | --tune-fraction 0.64] [--tuned results/protocol]
      [--peak 229.8] [--jobs 2]
With --peak (one core's GFLOP/s, `cargo bench --bench gemm`) it prints beside each row the
floor: the FLOPs of those runs' products at the peak (bench/protocol-floor.py counts them).
Only the standard library is needed. The run folders go to a temporary folder, removed after.
"""
import argparse, csv, importlib.util, os, subprocess, sys, tempfile, tomllib


def floor_module():
    """bench/protocol-floor.py, whose FLOP count the floor column uses."""
    path = os.path.join(os.path.dirname(os.path.abspath(__file__)), "protocol-floor.py")
    spec = importlib.util.spec_from_file_location("protocol_floor", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod

CONFIGS = [f"{e}-{d}" for e in ("crane", "lunar") for d in ("gaussian", "kumaraswamy", "beta")]
RUN = 1_200_000


def last_row(path):
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows:
        sys.exit(f"{path}: no rows")
    return rows[-1]


def pair_rate(binary, config, steps, jobs, tmp):
    """Combined steps/s of `jobs` trainings of `config` run at once (seeds 0..jobs-1)."""
    procs, dirs = [], []
    # As the sweeper and tuner do with --jobs: each training takes its share of the cores
    # (train.env_threads = "auto" would give a lone `train` all of them).
    threads = max(1, (os.cpu_count() or 1) // jobs)
    for seed in range(jobs):
        out = os.path.join(tmp, f"{os.path.basename(config)}-{seed}")
        dirs.append(out)
        procs.append(subprocess.Popen(
            [binary, "train", "--config", config, "--seed", str(seed), "--out", out, "--no-progress",
             "--set", f"train.total_timesteps={steps}", "--set", f"train.env_threads={threads}"],
            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
            env={**os.environ, "RAYON_NUM_THREADS": "1"}))
    for p in procs:
        _, err = p.communicate()
        if p.returncode != 0:
            sys.exit(f"{config}: training failed: {err.strip()[-500:]}")
    # Each run's own steps over its own wall clock at its last update (periodic evaluations
    # in, the short run's final evaluation out: a 1.2 M run has one per 24 periodic ones).
    rows = [last_row(os.path.join(d, "progress.csv")) for d in dirs]
    rate = sum(int(r["timesteps"]) / float(r["wall_s"]) for r in rows)
    # What is not rollout or update: evaluations, checkpoints, logs.
    shares = []
    for d, r in zip(dirs, rows):
        with open(os.path.join(d, "progress.csv"), newline="") as f:
            work = sum(float(x["rollout_s"]) + float(x["update_s"]) for x in csv.DictReader(f))
        shares.append(1.0 - work / float(r["wall_s"]))
    return rate, sum(shares) / len(shares)


def tune_fraction(study_dir):
    """Mean fraction of the per-trial budget the trials of a study trained."""
    trials = os.path.join(study_dir, "trials")
    fracs = []
    for t in sorted(os.listdir(trials)):
        d = os.path.join(trials, t)
        try:
            budget = None
            with open(os.path.join(d, "config.toml")) as f:
                for line in f:
                    if line.strip().startswith("total_timesteps"):
                        budget = int(line.split("=")[1].strip().replace("_", ""))
            done = int(last_row(os.path.join(d, "progress.csv"))["timesteps"])
        except (OSError, ValueError, KeyError):
            continue
        if budget:
            fracs.append(min(1.0, done / budget))
    if not fracs:
        sys.exit(f"{study_dir}: no trial run folders with progress")
    return sum(fracs) / len(fracs), len(fracs)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bin", default="target/release/crane-rl")
    ap.add_argument("--steps", type=int, default=98_304, help="steps per measured run")
    ap.add_argument("--jobs", type=int, default=2, help="trainings at once (one per core)")
    ap.add_argument("--tune-fraction", type=float, default=None)
    ap.add_argument("--study-dir", default=None)
    ap.add_argument("--configs", nargs="*", default=CONFIGS)
    ap.add_argument("--keep", default=None, help="keep the run folders here")
    ap.add_argument("--peak", type=float, default=None,
                    help="one core's peak in GFLOP/s (cargo bench --bench gemm): adds the floor")
    ap.add_argument("--tuned", default=None,
                    help="a protocol folder: time its studies' best-1..3.toml instead")
    a = ap.parse_args()
    if a.study_dir:
        frac, n = tune_fraction(a.study_dir)
        src = f"measured on {n} trials of {a.study_dir}"
    else:
        frac, src = (a.tune_fraction if a.tune_fraction is not None else 1.0), "given"
    print(f"tune budget fraction {frac:.3f} ({src})")
    floor_of = floor_module().training_flops if a.peak else None
    print("| config | steps/s, %d at once | evaluation share | tune h | retrain h | swap h | total h |"
          % a.jobs + (" floor h |" if a.peak else ""))
    print("|---|---|---|---|---|---|---|" + ("---|" if a.peak else ""))
    total = total_floor = 0.0
    with tempfile.TemporaryDirectory(prefix="crane-rl-projection-") as tmp:
        if a.keep:
            os.makedirs(a.keep, exist_ok=False)
            tmp = a.keep
        for name in a.configs:
            configs = [f"configs/{name}.toml"]
            if a.tuned:
                best = [os.path.join(a.tuned, "tune", name, f"best-{k}.toml") for k in (1, 2, 3)]
                if all(os.path.exists(b) for b in best):
                    configs = best
            rated = []
            for i, c in enumerate(configs):
                sub = os.path.join(tmp, f"{name}-{i}")
                os.makedirs(sub)
                rated.append(pair_rate(a.bin, c, a.steps, a.jobs, sub))
            rate = len(rated) / sum(1.0 / r for r, _ in rated)
            share = sum(sh for _, sh in rated) / len(rated)
            swaps = 0 if name.endswith("beta") else 3 * 10
            runs = 100 * frac + 3 * 10 + swaps
            tune = 100 * RUN * frac / rate / 3600
            retrain = 3 * 10 * RUN / rate / 3600
            swap = swaps * RUN / rate / 3600
            h = tune + retrain + swap
            total += h
            floor = ""
            if a.peak:
                # The mean over the timed configs of the products of one 1.2 M-step run.
                flops = sum(floor_of(tomllib.load(open(c, "rb")), RUN) for c in configs)
                fh = runs * flops / len(configs) / (a.peak * 1e9) / a.jobs / 3600
                total_floor += fh
                floor = f" {fh:.2f} |"
            if a.tuned and len(configs) == 1:
                name += " (shipped)"
            print(f"| {name} | {rate:,.0f} | {share:.1%} | {tune:.1f} | {retrain:.1f} | {swap:.1f} "
                  f"| {h:.1f} |{floor}", flush=True)
    tail = f" **{total_floor:.2f}** (projection / floor {total / total_floor:.1f}) |" if a.peak else ""
    print(f"| **protocol** | | | | | | **{total:.1f}** |{tail}")


if __name__ == "__main__":
    main()
