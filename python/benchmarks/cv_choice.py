#!/usr/bin/env python3
"""Leave-one-trial-out over a choice between filter settings, from ``broad.py --json`` results (one file per
setting): for each held-out trial the setting with the lower mean on the other trials is chosen and scored on the
held-out one. Prints the in-sample mean of each setting and the out-of-fold mean of the choice (9D total and 6D
inclination separately).

Usage: python3 python/benchmarks/cv_choice.py NAME=results.json NAME=results.json ...
"""
import json
import sys


def main():
    runs = {}
    for arg in sys.argv[1:]:
        name, path = arg.split("=", 1)
        runs[name] = {t["trial"]: t for t in json.load(open(path))["trials"]}
    trials = sorted(next(iter(runs.values())))
    for metric, key in [("9D total", ("liefuse_9d", "total")), ("6D inclination", ("liefuse_6d", "inclination"))]:
        score = {n: {t: r[t][key[0]][key[1]] for t in trials} for n, r in runs.items()}
        for n in runs:
            print(f"{metric}: {n} in-sample mean {sum(score[n].values()) / len(trials):.3f}")
        out, chosen = [], []
        for held in trials:
            rest = [t for t in trials if t != held]
            best = min(runs, key=lambda n: sum(score[n][t] for t in rest))
            chosen.append(best)
            out.append(score[best][held])
        picks = {n: chosen.count(n) for n in runs}
        print(f"{metric}: out-of-fold mean of the choice {sum(out) / len(out):.3f} (chosen per fold: {picks})")


if __name__ == "__main__":
    main()
