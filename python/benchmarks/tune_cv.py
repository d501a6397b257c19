#!/usr/bin/env python3
"""Choose the attitude filter's defaults by leave-one-trial-out cross-validation over the BROAD trials you have.

Every default is a choice among candidate values (``GRID``; the shipped value is always one of them). The choice is
made by coordinate descent from the shipped defaults: each option in turn takes the candidate value that minimises
the objective on the training trials, the others held, sweeping until nothing changes (at most ``--sweeps``). The
objective is the mean 9D total RMSE plus the mean 6D inclination RMSE (one parameter set serves both).

- **Out-of-fold**: for each trial, the descent runs on the other trials and the chosen set is scored on the held-out
  one; the mean of those scores is the figure to expect on trials the defaults were not fitted to.
- **All trials**: the descent on all trials gives the set to ship; its score is in-sample (biased low).
- **One option at a time**: for every option and candidate value, leave-one-trial-out chooses between the starting
  set and the set with that one value changed; the out-of-fold mean of that choice says whether the change (a
  heuristic on or off) carries over to unseen trials.

The grid is centred on the shipped defaults, which were tuned by hand on these same trials before this script
existed: the out-of-fold figure is honest about the descent, not about that earlier choice of the centre.

Each configuration is run once on every trial (both 9D and 6D) and cached, so the folds share their evaluations.

Usage: python3 python/benchmarks/tune_cv.py [FOLDER] [--json cv.json] [--sweeps 2] [--jobs 2] [--cache FILE]
                                           [--start JSON]
"""

from __future__ import annotations

import argparse
import copy
import json
import multiprocessing
import pathlib
import sys
import time

import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
import broad  # noqa: E402  (the metric and the trial reader)

import liefuse  # noqa: E402

# Candidate values per option: the shipped default and its neighbours (factors of 2 for densities and times), and
# on/off for the heuristics beyond the thesis. A heuristic stays on only if the descent keeps it on.
GRID: dict[str, list] = {
    "gyro_noise_density": [2.5e-3, 5e-3, 1e-2],
    "gyro_bias_random_walk": [1e-5, 2e-5, 5e-5],
    "acc_direction_noise_density": [3.5e-3, 7e-3, 1.4e-2],
    "mag_direction_noise_density": [1.5e-2, 3e-2, 6e-2],
    "acc_lowpass_time_s": [None, 1.0, 2.0, 4.0],
    "acc_norm_gate": [0.1, 0.2, 0.4],
    "mag_norm_gate": [0.1, 0.2, 0.4],
    "mag_dip_gate_rad": [None, 0.09, 0.17, 0.35],
    "mag_new_field_time_s": [None, 10.0, 20.0, 40.0],
    "gyro_scale_noise": [None, 0.005, 0.01, 0.02],
    "update_rate_hz": [30.0, 60.0, 120.0],
    "rest_detection": [None, "default"],
    "faults": [None, "default"],
    "mag_time_std_s": [None, 0.01, 0.03],
    "hard_iron": [None, "default"],
}

TRIALS: list[dict] = []


def load_trials(folder: pathlib.Path) -> list[dict]:
    out = []
    for path in sorted(folder.glob("[0-9][0-9]_*.mat")):
        t = broad.load(path)
        t["name"] = path.stem
        t["t_ns"] = np.round(np.arange(len(t["gyr"])) * (1e9 / t["rate"])).astype(np.int64)
        out.append(t)
    return out


def options_of(choice: dict, defaults: dict) -> dict:
    """The filter options for a choice (a value of ``"default"`` is the shipped default sub-config)."""
    opts = {}
    for key, value in choice.items():
        opts[key] = copy.deepcopy(defaults[key]) if value == "default" else value
        if key == "hard_iron" and value == "default":
            opts[key] = {}
    return opts


def evaluate(args: tuple[str, dict]) -> tuple[str, list[tuple[float, float]]]:
    """Per trial (9D total RMSE, 6D inclination RMSE) of one configuration."""
    key, opts = args
    scores = []
    for t in TRIALS:
        q9 = liefuse.AttitudeFilter(**opts).update_batch(t["t_ns"], t["gyr"], t["acc"], t["mag"])
        q6 = liefuse.AttitudeFilter(**opts).update_batch(t["t_ns"], t["gyr"], t["acc"], None)
        e9 = broad.broad_errors(q9, t["quat"], t["movement"])["total"]
        e6 = broad.broad_errors(q6, t["quat"], t["movement"])["inclination"]
        scores.append((e9, e6))
    return key, scores


class Evaluator:
    def __init__(self, pool, defaults: dict):
        self.pool = pool
        self.defaults = defaults
        self.cache: dict[str, list[tuple[float, float]]] = {}

    def scores(self, choices: list[dict]) -> list[list[tuple[float, float]]]:
        keys = [json.dumps(c, sort_keys=True) for c in choices]
        todo = [(k, options_of(c, self.defaults)) for k, c in zip(keys, choices) if k not in self.cache]
        todo = list({k: (k, o) for k, o in todo}.values())
        if todo:
            for k, s in (self.pool.imap_unordered(evaluate, todo) if self.pool else map(evaluate, todo)):
                self.cache[k] = s
        return [self.cache[k] for k in keys]


def objective(scores: list[tuple[float, float]], trials: list[int]) -> float:
    return float(np.mean([scores[i][0] for i in trials]) + np.mean([scores[i][1] for i in trials]))


def descend(ev: Evaluator, start: dict, trials: list[int], sweeps: int) -> dict:
    current = dict(start)
    for _ in range(sweeps):
        changed = False
        for name, values in GRID.items():
            candidates = [dict(current, **{name: v}) for v in values]
            scored = ev.scores(candidates)
            best = min(range(len(values)), key=lambda i: (objective(scored[i], trials), values[i] != current[name]))
            if values[best] != current[name]:
                current[name] = values[best]
                changed = True
        if not changed:
            break
    return current


def init_worker(folder: str) -> None:
    TRIALS.extend(load_trials(pathlib.Path(folder)))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folder", nargs="?", type=pathlib.Path, default=broad.DEFAULT_FOLDER)
    ap.add_argument("--json", type=pathlib.Path, default=None)
    ap.add_argument("--sweeps", type=int, default=2)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--cache", type=pathlib.Path, default=None, help="evaluations kept between runs (JSON)")
    ap.add_argument("--start", type=json.loads, default={}, help="start values replacing the wheel's defaults")
    args = ap.parse_args()
    started = time.perf_counter()
    defaults = liefuse.AttitudeFilter.default_options()
    shipped = {k: ("default" if isinstance(defaults[k], dict) else defaults[k]) for k in GRID}
    shipped.update(args.start)
    for k, v in shipped.items():
        if v not in GRID[k]:
            raise SystemExit(f"the shipped default {k} = {v} is not among the candidates {GRID[k]}")
    init_worker(str(args.folder))
    names = [t["name"] for t in TRIALS]
    if not names:
        print(f"no BROAD trials (NN_*.mat) in {args.folder}", file=sys.stderr)
        return 2
    pool = multiprocessing.Pool(args.jobs, init_worker, (str(args.folder),)) if args.jobs > 1 else None
    ev = Evaluator(pool, defaults)
    if args.cache and args.cache.exists():
        ev.cache = {k: [tuple(s) for s in v] for k, v in json.loads(args.cache.read_text()).items()}
    everyone = list(range(len(names)))
    shipped_scores = ev.scores([shipped])[0]

    folds = []
    for held in everyone:
        rest = [i for i in everyone if i != held]
        chosen = descend(ev, shipped, rest, args.sweeps)
        s = ev.scores([chosen])[0][held]
        folds.append({"held_out": names[held], "chosen": chosen, "9d_total": s[0], "6d_inclination": s[1]})
        changed = {k: v for k, v in chosen.items() if v != shipped[k]}
        print(f"fold {names[held]:<44} out-of-fold 9D {s[0]:5.2f}° 6D {s[1]:4.2f}°  changed: {changed}", flush=True)
    fitted = descend(ev, shipped, everyone, args.sweeps)
    fitted_scores = ev.scores([fitted])[0]
    single = []
    print()
    for name, values in GRID.items():
        for value in values:
            if value == shipped[name]:
                continue
            pair = [shipped, dict(shipped, **{name: value})]
            scored = ev.scores(pair)
            out9, out6, picks = [], [], 0
            for held in everyone:
                rest = [i for i in everyone if i != held]
                pick = min((0, 1), key=lambda i: objective(scored[i], rest))
                picks += pick
                out9.append(scored[pick][held][0])
                out6.append(scored[pick][held][1])
            row = {"option": name, "value": value, "chosen_in_folds": picks,
                   "in_sample": [float(np.mean([s[0] for s in scored[1]])), float(np.mean([s[1] for s in scored[1]]))],
                   "out_of_fold": [float(np.mean(out9)), float(np.mean(out6))]}
            single.append(row)
            print(f"{name} = {value!s:<8}: in-sample 9D {row['in_sample'][0]:.3f}° 6D {row['in_sample'][1]:.3f}°; "
                  f"chosen over the start in {picks}/{len(everyone)} folds, out-of-fold of the choice "
                  f"9D {row['out_of_fold'][0]:.3f}° 6D {row['out_of_fold'][1]:.3f}°", flush=True)
    if args.cache:
        args.cache.write_text(json.dumps(ev.cache))

    def means(scores):
        return float(np.mean([s[0] for s in scores])), float(np.mean([s[1] for s in scores]))

    oof = (float(np.mean([f["9d_total"] for f in folds])), float(np.mean([f["6d_inclination"] for f in folds])))
    print()
    print(f"shipped defaults, in-sample:          9D {means(shipped_scores)[0]:.3f}°  6D inclination {means(shipped_scores)[1]:.3f}°")
    print(f"the descent on all trials, in-sample: 9D {means(fitted_scores)[0]:.3f}°  6D inclination {means(fitted_scores)[1]:.3f}°")
    print(f"the descent, out-of-fold (LOTO):      9D {oof[0]:.3f}°  6D inclination {oof[1]:.3f}°")
    print(f"fitted on all trials, changed from the shipped: {json.dumps({k: v for k, v in fitted.items() if v != shipped[k]})}")
    print(f"{len(ev.cache)} configurations evaluated in {time.perf_counter() - started:.0f} s")
    if args.json:
        args.json.write_text(json.dumps({
            "grid": GRID, "shipped": shipped, "fitted": fitted, "folds": folds,
            "shipped_in_sample": means(shipped_scores), "fitted_in_sample": means(fitted_scores),
            "out_of_fold": oof, "trials": names, "one_option_at_a_time": single,
        }, indent=1))
    if pool:
        pool.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
