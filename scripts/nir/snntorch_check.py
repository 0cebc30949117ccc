"""Runs a NIR graph written by `host-trainer export --format nir` in snnTorch and compares it with
the project's f32 path (docs/nir.md).

    snntorch_check.py FILE.nir REF.json [--min-exact FRACTION]

The graph goes through `nir.read` and `snntorch.import_nir.import_from_nir` as any user's would;
nothing of it is rebuilt here. It runs on the reference's encoder spikes (the project's f32
encoder), T calls of the imported module, and its output-population spike counts are compared
with the project's. torch's Linear sums in another order than the project's event-driven f32 path,
so a membrane that lands within rounding of the threshold can fire on one side and not the other;
the summary gives, for the observations that differ, how close the exact run (nircheck.run_graph,
bit-exact with the project) came to the threshold. The check fails if fewer than --min-exact of
the observations agree exactly, or if one differs although no neuron came within 1e-4 of its
threshold (then the difference is not rounding). A JSON summary goes to stdout.
"""

import argparse
import io
import json
import sys
import time
from contextlib import redirect_stdout

import nir
import numpy as np
import snntorch
import torch
from snntorch.import_nir import import_from_nir

import nircheck

# Rounding in float32 moves a sum by a few ulps of the currents (|I| ~ 1), far below this.
ROUNDING_MARGIN = 1e-4


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("file")
    p.add_argument("reference")
    p.add_argument("--min-exact", type=float, default=0.95)
    args = p.parse_args()
    torch.set_num_threads(1)

    net = nircheck.validate(nir.read(args.file), nir.serialization.read_version(args.file))
    obs, spikes, counts, actions = nircheck.load_reference(args.reference, net)
    exact_counts, margin = nircheck.run_graph(net, spikes)
    require_exact = np.array_equal(exact_counts, counts)

    # import_from_nir prints its progress; keep stdout for the JSON summary.
    with redirect_stdout(io.StringIO()):
        module = import_from_nir(nir.read(args.file))
    start = time.perf_counter()
    got = torch.zeros(counts.shape, dtype=torch.int64)
    x = torch.from_numpy(spikes)
    state = None
    with torch.no_grad():
        for t in range(net["timesteps"]):
            out, state = module(x[:, t], state)
            got += out.to(torch.int64)
    elapsed = time.perf_counter() - start
    got = got.numpy()

    exact = np.all(got == counts, axis=1)
    differing = np.flatnonzero(~exact)
    worst_margin = float(margin[differing].max()) if len(differing) else None
    half = np.float32(0.5) * np.abs(net["decoder"]["high"] - net["decoder"]["low"])
    act_err = np.abs(nircheck.decode(net, got) - actions) / half
    summary = {
        "file": args.file,
        "consumer": f"snntorch {snntorch.__version__} (torch {torch.__version__}), import_from_nir",
        "observations": int(len(obs)),
        "exact_observations": int(exact.sum()),
        "exact_fraction": float(exact.mean()),
        "count_differences_total": int(np.abs(got - counts).sum()),
        "count_difference_max": int(np.abs(got - counts).max()),
        "output_spikes": int(counts.sum()),
        "max_action_error_over_half_range": float(act_err.max()),
        "differing_max_threshold_margin": worst_margin,
        "all_observations_median_threshold_margin": float(np.median(margin)),
        "seconds": round(elapsed, 3),
    }
    failed = []
    if not require_exact:
        failed.append("nircheck's exact run does not reproduce the reference: fix that first")
    if exact.mean() < args.min_exact:
        failed.append(f"only {exact.mean():.3f} of the observations agree exactly")
    if worst_margin is not None and worst_margin > ROUNDING_MARGIN:
        failed.append(f"an observation differs with every membrane {worst_margin} from threshold")
    if counts.sum() == 0:
        failed.append("the output population never fires: the comparison proves nothing")
    summary["failed"] = failed
    print(json.dumps(summary, indent=1))
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
