#!/usr/bin/env python3
"""The hours a protocol run took, stage by stage, beside its floor: the matrix products alone.

Reads a protocol folder (results/protocol): for each tune stage its study (every trial's
network, batch and epochs, how far it trained before the pruner stopped it, and its wall
time), for each retrain stage its runs (config.toml and progress.csv). A stage's hours are the
sum of its trainings' wall times over `--jobs` (trainings at once, one per core), as
`crane-rl protocol --status` counts them; its floor is the FLOPs of the products those
trainings had to compute, over the core's peak (`cargo bench --bench gemm` prints it) and
`--jobs`. The FLOPs count as benches/gemm counts them, 2·m·k·n per product: per environment
step the actor's and the critic's forward pass (acting), and per sample and epoch of each
update both networks' forward and backward pass (the backward's two products per layer, one
for the first layer, whose input needs no gradient). Evaluation episodes, the environments,
the distributions' kernels, Adam and everything else count as zero, so the floor is below any
run's reachable time; `hours / floor` says how far a stage is from its products alone.

  python3 bench/protocol-floor.py results/protocol --peak 233.6 [--jobs 2]

Only the standard library is needed (Python 3.11+ for tomllib); it reads and writes nothing
else.
"""
import argparse, csv, datetime, json, os, sqlite3, sys, tomllib

OBS = {"crane": 7, "lunar": 8}
ACT = {"crane": 4, "lunar": 2}


def layers(sizes):
    return list(zip(sizes[:-1], sizes[1:]))


def net_flops(cfg):
    """(forward, forward + backward) FLOPs per sample of the actor and critic together."""
    env, pol = cfg["env"]["id"], cfg["policy"]
    obs, act = OBS[env], ACT[env]
    # A config that leaves log_std out has the default, a state-independent ln σ.
    log_std = pol.get("log_std", "state_independent")
    one_head = pol["distribution"] == "gaussian" and log_std == "state_independent"
    actor = [obs, *pol["actor_hidden"], act if one_head else 2 * act]
    critic = [obs, *pol["critic_hidden"], 1]
    fwd = back = 0
    for net in (actor, critic):
        for i, (k, n) in enumerate(layers(net)):
            fwd += 2 * k * n
            back += 2 * k * n * (1 if i == 0 else 2)
    return fwd, fwd + back


def training_flops(cfg, steps, epochs=None):
    """Products of a training of `steps` environment steps (`epochs` per update, or the
    config's)."""
    fwd, both = net_flops(cfg)
    epochs = cfg["ppo"]["n_epochs"] if epochs is None else epochs
    return steps * (fwd + epochs * both)


def with_param(cfg, key, value):
    table, name = key.split(".", 1)
    cfg = {k: dict(v) if isinstance(v, dict) else v for k, v in cfg.items()}
    cfg[table][name] = value
    return cfg


def tune_stage(folder):
    """(trainings, seconds, FLOPs) of a finished study's trials (its best-1.toml gives the
    settings the search space leaves alone); a study still running counts as none."""
    if not os.path.exists(os.path.join(folder, "best-1.toml")):
        return 0, 0.0, 0.0
    base = tomllib.load(open(os.path.join(folder, "best-1.toml"), "rb"))
    total = base["train"]["total_timesteps"]
    db = sqlite3.connect(f"file:{os.path.join(folder, 'study.db')}?mode=ro", uri=True)
    evals = db.execute("select max(step) from trial_intermediate_values").fetchone()[0] or 1
    n = secs = flops = 0
    trials = db.execute(
        "select trial_id, datetime_start, datetime_complete from trials "
        "where datetime_complete is not null").fetchall()
    for tid, start, end in trials:
        cfg = base
        for key, value, dist in db.execute(
                "select param_name, param_value, distribution_json from trial_params "
                "where trial_id = ?", (tid,)):
            d = json.loads(dist)
            if d["name"] == "CategoricalDistribution":
                value = d["attributes"]["choices"][int(value)]
                value = json.loads(value) if isinstance(value, str) else value
            cfg = with_param(cfg, key, value)
        done = db.execute("select max(step) from trial_intermediate_values where trial_id = ?",
                          (tid,)).fetchone()[0] or 0
        t = datetime.datetime.fromisoformat
        secs += (t(end) - t(start)).total_seconds()
        flops += training_flops(cfg, total * done / evals)
        n += 1
    return n, secs, flops


def retrain_stage(folders):
    """(trainings, seconds, FLOPs) of the finished runs of a pair's retrain sweeps."""
    n = secs = flops = 0
    for sweep in folders:
        for variant in sorted(os.listdir(sweep)):
            vdir = os.path.join(sweep, variant)
            if not os.path.isdir(vdir):
                continue
            for seed in sorted(os.listdir(vdir)):
                run = os.path.join(vdir, seed)
                if not os.path.exists(os.path.join(run, "test_episodes.csv")):
                    continue
                cfg = tomllib.load(open(os.path.join(run, "config.toml"), "rb"))
                rows = list(csv.DictReader(open(os.path.join(run, "progress.csv"))))
                steps = [int(r["timesteps"]) for r in rows]
                for r, before in zip(rows, [0] + steps):
                    flops += training_flops(cfg, int(r["timesteps"]) - before,
                                            int(r["epochs_done"]))
                secs += float(rows[-1]["wall_s"])
                n += 1
    return n, secs, flops


def fail(message):
    print(f"protocol-floor: {message}", file=sys.stderr)
    sys.exit(2)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folder", help="a protocol folder, e.g. results/protocol")
    ap.add_argument("--peak", type=float, required=True, help="one core's peak, GFLOP/s")
    ap.add_argument("--jobs", type=int, default=2, help="trainings at once (one per core)")
    a = ap.parse_args()
    tune_dir, retrain_dir = os.path.join(a.folder, "tune"), os.path.join(a.folder, "retrain")
    if not os.path.isdir(tune_dir):
        fail(f"{a.folder}: not a protocol folder (no tune/)")
    print("| stage | trainings | hours | floor (products at the peak) | hours / floor |")
    print("|---|---|---|---|---|")
    all_h = all_floor = 0.0
    for pair in sorted(os.listdir(tune_dir)):
        sweeps = sorted(os.path.join(retrain_dir, d) for d in os.listdir(retrain_dir)
                        if d.rsplit("-", 1)[0] == pair) if os.path.isdir(retrain_dir) else []
        for stage, (n, secs, flops) in [(f"tune:{pair}", tune_stage(os.path.join(tune_dir, pair))),
                                        (f"retrain:{pair}", retrain_stage(sweeps))]:
            if n == 0:
                continue
            h = secs / a.jobs / 3600
            floor = flops / (a.peak * 1e9) / a.jobs / 3600
            all_h, all_floor = all_h + h, all_floor + floor
            print(f"| {stage} | {n} | {h:.2f} | {floor:.2f} | {h / floor:.1f} |")
    if all_floor == 0:
        fail(f"{a.folder}: no finished stage yet")
    print(f"| **in all** | | **{all_h:.2f}** | **{all_floor:.2f}** | **{all_h / all_floor:.1f}** |")


if __name__ == "__main__":
    main()
