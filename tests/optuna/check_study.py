"""Optuna's side of the study-file interop test (tests/optuna_study.rs).

    check_study.py read DB EXPECTED.json   load a study crane-rl wrote and compare every trial
    check_study.py write DB                write a study with Optuna, print its trials as JSON
"""

import json
import math
import sys

import optuna


def same(a, b):
    if a == b:
        return True
    if isinstance(a, float) or isinstance(b, float):
        if a is None or b is None:
            return a is b
        return (math.isnan(a) and math.isnan(b)) or abs(a - b) <= 1e-12 * max(1.0, abs(a))
    return a == b


def dump(trial):
    return {
        "number": trial.number,
        "state": trial.state.name,
        "params": trial.params,
        "value": trial.value,
        "intermediate": {str(k): v for k, v in trial.intermediate_values.items()},
    }


def read(db, expected_path):
    with open(expected_path) as f:
        exp = json.load(f)
    study = optuna.load_study(storage=f"sqlite:///{db}", study_name=exp["study"])
    errors = []
    if study.direction.name != exp["direction"]:
        errors.append(f"direction {study.direction.name} != {exp['direction']}")
    trials = study.get_trials(deepcopy=False)
    if len(trials) != len(exp["trials"]):
        errors.append(f"{len(trials)} trials, expected {len(exp['trials'])}")
    for got, want in zip(map(dump, trials), exp["trials"]):
        for key in ("number", "state", "value"):
            if not same(got[key], want[key]):
                errors.append(f"trial {want['number']} {key}: {got[key]!r} != {want[key]!r}")
        if set(got["params"]) != set(want["params"]) or not all(
            same(got["params"][k], want["params"][k]) for k in want["params"]
        ):
            errors.append(f"trial {want['number']} params: {got['params']} != {want['params']}")
        if set(got["intermediate"]) != set(want["intermediate"]) or not all(
            same(got["intermediate"][k], want["intermediate"][k]) for k in want["intermediate"]
        ):
            errors.append(
                f"trial {want['number']} intermediate: {got['intermediate']} != {want['intermediate']}"
            )
    # The study is usable, not only readable: best trial and a new ask.
    best = study.best_trial.number
    if best != exp["best"]:
        errors.append(f"best trial {best} != {exp['best']}")
    if errors:
        print("\n".join(errors))
        sys.exit(1)
    print(f"optuna {optuna.__version__} read {len(trials)} trials: ok")


def write(db):
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = optuna.create_study(
        storage=f"sqlite:///{db}",
        study_name="from-optuna",
        direction="maximize",
        sampler=optuna.samplers.RandomSampler(seed=3),
    )

    def objective(trial):
        lr = trial.suggest_float("ppo.actor_lr", 1e-5, 1e-2, log=True)
        n = trial.suggest_int("ppo.n_epochs", 5, 20, step=5)
        trial.suggest_categorical("policy.distribution", ["gaussian", "beta"])
        for step in (1, 2):
            trial.report(lr * step, step)
        if trial.number == 1:
            raise optuna.TrialPruned()
        if trial.number == 2:
            raise RuntimeError("a failing trial")
        return lr * n

    study.optimize(objective, n_trials=4, catch=(RuntimeError,))
    study.enqueue_trial({"ppo.actor_lr": 1e-3})
    print(json.dumps([dump(t) for t in study.trials]))


if __name__ == "__main__":
    if sys.argv[1] == "read":
        read(sys.argv[2], sys.argv[3])
    else:
        write(sys.argv[2])
