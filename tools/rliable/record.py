"""Records rliable's aggregate statistics on fixed score matrices as JSON fixtures.

host-trainer/tests/stats_rliable.rs checks host-trainer's `stats` module against these numbers:
point estimates exactly, bootstrap intervals within Monte Carlo error (its own bootstrap uses
another RNG, so it cannot match rliable draw for draw).

Each fixture holds two methods' (runs x tasks) normalised scores X and Y, and for each
    iqm_x, iqm_y      metrics.aggregate_iqm and its StratifiedBootstrap interval,
    poi_x_over_y      metrics.probability_of_improvement(X, Y) and its
                      StratifiedIndependentBootstrap interval,
all from rliable.library.get_interval_estimates with its defaults (percentile method, runs
resampled within each task, no task bootstrap), REPS replications and a CONFIDENCE interval.

Usage: record.py [--out DIR]   (run it through run.sh, which provides the pinned venv)
"""

import argparse
import importlib.metadata
import json
import pathlib

import numpy as np
from rliable import library as rly
from rliable import metrics

REPS = 50_000  # rliable's default, and enough that the test's Monte Carlo tolerance is tight
CONFIDENCE = 0.95
# rliable's bootstrap classes draw their indices from NumPy's global RNG (np.random.choice), not
# from their random_state argument, so the global RNG is seeded before every estimate.
SEED = 0

# Values are typed in (two decimals) so the fixtures never depend on an RNG's version. Each case
# has ties between X and Y within a task (PoI counts them 1/2) and outliers (so the IQM is far from
# the plain mean, which the test uses as an estimator that must not match).
CASES = {
    "small_5x3": {
        "description": "5 runs x 3 tasks of similar scale, one outlier in X",
        "x": [
            [1.52, 2.90, 1.45],
            [1.14, 1.20, 1.55],
            [1.02, 1.19, 1.12],
            [0.94, 1.07, 1.45],
            [0.93, 1.17, 1.26],
        ],
        "y": [
            [0.96, 0.98, 1.10],
            [0.94, 1.00, 0.87],
            [1.13, 0.86, 1.26],
            [0.82, 1.28, 0.88],
            [0.87, 1.22, 0.95],
        ],
    },
    "medium_10x5": {
        "description": "10 runs x 5 tasks on different scales (0.2 to 3), outliers in X and Y",
        "x": [
            [0.22, 0.57, 0.86, 1.72, 2.55],
            [0.21, 0.47, 1.07, 1.86, 3.33],
            [0.23, 0.67, 0.87, 1.68, 7.50],
            [0.19, 0.54, 1.15, 1.86, 3.10],
            [0.25, 0.65, 1.26, 1.77, 2.94],
            [0.21, 0.44, 1.11, 1.19, 3.44],
            [0.17, 0.49, 0.76, 1.75, 3.09],
            [1.90, 0.51, 1.15, 1.57, 3.16],
            [0.18, 0.61, 1.18, 1.87, 2.80],
            [0.24, 0.56, 0.90, 1.32, 2.34],
        ],
        "y": [
            [0.23, 0.44, 0.76, 1.34, 3.15],
            [0.26, 0.39, 0.87, 1.56, 3.41],
            [0.17, 0.51, 1.17, 1.64, 2.81],
            [0.21, 0.51, 1.09, 1.82, 3.47],
            [0.17, 0.51, 1.05, -0.40, 2.87],
            [0.24, 0.50, 0.84, 1.61, 2.05],
            [0.22, 0.32, 1.07, 1.73, 3.51],
            [0.23, 0.63, 0.98, 1.54, 4.47],
            [0.24, 0.51, 0.97, 1.17, 3.14],
            [0.14, 0.50, 0.94, 1.80, 3.30],
        ],
    },
    "uneven_8x4_vs_6x4": {
        "description": "X has 8 runs and Y 6 runs on 4 tasks (PoI allows different run counts)",
        "x": [
            [1.15, 0.77, 0.32, 2.02],
            [1.09, 1.92, 0.30, 2.35],
            [0.68, 1.07, 0.24, 1.30],
            [0.78, 1.45, 0.45, 1.96],
            [0.52, 1.30, 0.18, 2.48],
            [0.72, 0.84, 1.60, 1.87],
            [1.14, 1.07, 0.41, 2.63],
            [0.79, 1.33, 0.35, 2.05],
        ],
        "y": [
            [0.91, 1.19, 0.28, 2.57],
            [0.99, 1.24, 0.33, 2.21],
            [1.00, 1.19, 0.29, 1.98],
            [1.15, 1.23, 0.36, 1.73],
            [0.83, 1.09, 0.32, 1.91],
            [0.87, 1.44, 0.35, 2.06],
        ],
    },
}


def estimate(scores, func):
    """Point estimate and [lower, upper] interval of func on scores, as rliable reports them."""
    np.random.seed(SEED)
    points, intervals = rly.get_interval_estimates(
        {"method": scores}, func, reps=REPS, confidence_interval_size=CONFIDENCE
    )
    interval = intervals["method"]  # shape (2, 1): lower bounds, then upper bounds
    return {
        "point": float(np.asarray(points["method"]).reshape(-1)[0]),
        "ci": [float(interval[0][0]), float(interval[1][0])],
    }


def iqm(scores):
    return np.array([metrics.aggregate_iqm(scores)])


def poi(scores_x, scores_y):
    return np.array([metrics.probability_of_improvement(scores_x, scores_y)])


def matrix_json(rows):
    """A matrix one run per line, so a fixture reads like the table it is."""
    return "[\n" + ",\n".join("    " + json.dumps(row) for row in rows) + "\n  ]"


def record(name, case):
    x = np.array(case["x"], dtype=np.float64)
    y = np.array(case["y"], dtype=np.float64)
    fields = {
        "description": json.dumps(case["description"]),
        "generator": json.dumps("tools/rliable/record.py"),
        "versions": json.dumps(
            {p: importlib.metadata.version(p) for p in ("rliable", "arch", "numpy", "scipy")},
            sort_keys=True,
        ),
        "reps": json.dumps(REPS),
        "confidence": json.dumps(CONFIDENCE),
        "numpy_seed": json.dumps(SEED),
        "x": matrix_json(case["x"]),
        "y": matrix_json(case["y"]),
        "iqm_x": json.dumps(estimate(x, iqm)),
        "iqm_y": json.dumps(estimate(y, iqm)),
        # A list of arrays makes rliable resample X and Y independently, each within its tasks.
        "poi_x_over_y": json.dumps(estimate([x, y], poi)),
    }
    body = ",\n".join(f"  {json.dumps(k)}: {v}" for k, v in fields.items())
    return "{\n" + body + "\n}\n"


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    root = pathlib.Path(__file__).resolve().parents[2]
    parser.add_argument(
        "--out",
        type=pathlib.Path,
        default=root / "host-trainer" / "tests" / "fixtures" / "rliable",
        help="folder for the <case>.json files",
    )
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    for name, case in CASES.items():
        path = args.out / f"{name}.json"
        path.write_text(record(name, case))
        print(f"rliable: wrote {path}")


if __name__ == "__main__":
    main()
